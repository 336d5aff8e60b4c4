"""Every part on a GPU: env, teacher, explorer, learner, mixing policy, collector, dataset.

Skipped where no CUDA device is present; on one, nothing may come back on the CPU.
"""

import tempfile

import pytest
import torch

from torchrl_upms import RationalMixPolicy, keys
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.envs import LaneFollowingEnv, PurePursuitTeacher, with_teacher_state
from torchrl_upms.modules.explorers import make_explorer
from torchrl_upms.modules.models import make_camera_learner, make_state_learner
from torchrl_upms.trainers.trainer import InteractiveTrainer

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
CUDA = torch.device("cuda")


def cuda_env(obs: str, num_envs: int = 4):
    return with_teacher_state(
        LaneFollowingEnv("udem1", num_envs=num_envs, obs=obs, seed=0, device=CUDA)
    )


def learner_for(obs: str):
    learner = make_camera_learner() if obs == "camera" else make_state_learner(7)
    return learner.to(CUDA)


def assert_on_cuda(td) -> None:
    off = [k for k, v in td.items(True, True) if v.device.type != "cuda"]
    assert not off, f"on the CPU: {off}"


class TestOnCuda:
    @pytest.mark.parametrize("obs", ["state", "camera"])
    def test_env_steps_on_the_device(self, obs):
        env = cuda_env(obs)
        assert_on_cuda(env.rollout(5))

    @pytest.mark.parametrize("obs", ["state", "camera"])
    def test_collected_batches_stay_on_the_device(self, obs):
        env = cuda_env(obs)
        policy = RationalMixPolicy(
            PurePursuitTeacher(env.base_env.map),
            learner_for(obs),
            explorer=make_explorer("uniform", env.action_spec),
            explore_weight="confidence",
        )
        collector = InteractiveCollector(env, policy, horizon=16)
        try:
            for episode in range(2):
                for batch in collector.episode(episode):
                    assert_on_cuda(batch)
                    assert batch.get(keys.MIX_SOURCE).shape == (4, 16, 1)
        finally:
            collector.shutdown()

    def test_trainer_trains_on_the_device(self):
        env = cuda_env("camera", num_envs=2)
        learner = learner_for("camera")
        trainer = InteractiveTrainer(
            env,
            PurePursuitTeacher(env.base_env.map),
            learner,
            "upms",
            episodes=2,
            horizon=16,
            epochs=1,
            log_dir=tempfile.mkdtemp(),
            progress=False,
        )
        try:
            rows = trainer.train()
            batch = next(trainer.dataset.epochs(1, batch_size=8))
            assert_on_cuda(batch)
            assert rows[-1]["dataset_size"] > 0 and rows[-1]["loss"] is not None
        finally:
            trainer.close()
