"""Per-call cost of each new rule's policy beside UPMS-NE (one robot, camera, 2 threads).

python benchmarks/rule_cost.py
"""

import time

import torch

from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.modules.models import make_camera_learner
from torchrl_upms.trainers.algorithms import make_algorithm

torch.set_num_threads(2)
env = make_env("lane", "udem1", num_envs=1, obs="camera", seed=0)
td = env.reset()
for name in ["upms-ne", "upms-cal", "safe-dagger", "lazy-dagger", "thrifty-dagger", "upms-ne"]:
    torch.manual_seed(0)
    policy = make_algorithm(name).make_policy(
        make_teacher("lane", "udem1"),
        make_camera_learner(),
        None,
        observation_spec=env.observation_spec_unbatched,
        action_spec=env.full_action_spec_unbatched["action"],
    )
    policy.set_episode(1, 512)
    with torch.no_grad():
        for _ in range(20):
            policy(td.clone())
        t = time.perf_counter()
        for _ in range(300):
            policy(td.clone())
    print(f"{name:>15}: {(time.perf_counter() - t) / 300 * 1e6:7.0f} us per policy call")
