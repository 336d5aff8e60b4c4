"""Where a run spends its time: the main job (or any algorithm) under cProfile, by phase.

The phases are cumulative times of the functions that run them (cProfile's ``cumtime``):
collection (the collector's batches) split into the mixing policy (and inside it the learner,
the teacher's steps and the rule) and the env's step (and inside it the camera), the
aggregation, the training phase, the evaluation and the checkpoint. What the collector spends
around the policy and the env is its own overhead (TorchRL's step bookkeeping).

    python benchmarks/profile_run.py                      # UPMS, camera, udem1, 3 x 512
    python benchmarks/profile_run.py --algorithm dagger --episodes 2
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time

import torch

from torchrl_upms.envs import LaneEvalMetrics, load_map, make_env, make_teacher
from torchrl_upms.models import make_camera_learner
from torchrl_upms.training import InteractiveTrainer

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--algorithm", default="upms")
parser.add_argument("--episodes", type=int, default=3)
parser.add_argument("--horizon", type=int, default=512)
parser.add_argument("--threads", type=int, default=None)
parser.add_argument("--top", type=int, default=0, help="also print the N heaviest functions")
args = parser.parse_args()
if args.threads:
    torch.set_num_threads(args.threads)

torch.manual_seed(0)
out = tempfile.mkdtemp()
trainer = InteractiveTrainer(
    make_env("lane", "udem1", num_envs=1, obs="camera", seed=0),
    make_teacher("lane", "udem1"),
    make_camera_learner(),
    args.algorithm,
    episodes=args.episodes,
    horizon=args.horizon,
    seed=0,
    eval_env=make_env("lane", "udem1", num_envs=4, obs="camera", seed=10_000),
    eval_metrics=LaneEvalMetrics(load_map("udem1")),
    checkpoint_dir=f"{out}/checkpoint",
    log_dir=f"{out}/logs",
    progress=False,
)
profiler = cProfile.Profile()
started = time.perf_counter()
profiler.enable()
trainer.train()
profiler.disable()
wall = time.perf_counter() - started
trainer.close()

stats = pstats.Stats(profiler)
cum: dict[tuple[str, str], float] = {}
for (filename, _, name), (_, _, _, cumtime, _) in stats.stats.items():
    key = (filename.split("site-packages/")[-1].split("torchrl_upms/")[-1], name)
    cum[key] = max(cum.get(key, 0.0), cumtime)


def phase(file_part: str, name: str) -> float:
    return max((t for (f, n), t in cum.items() if file_part in f and n == name), default=0.0)


steps = args.episodes * args.horizon
phases = [
    ("collection (collector batches)", phase("collectors.py", "episode")),
    ("  mixing policy forward", phase("mixing/base.py", "forward")),
    ("    learner (MC dropout, 25 samples)", phase("uncertainty.py", "forward")),
    ("    teacher uncertainty step", phase("teachers.py", "uncertainty_step")),
    ("    teacher action step (asked rows)", phase("teachers.py", "action_step")),
    ("    the rule (decide)", phase("mixing/upms.py", "decide") or phase("baselines.py", "decide")),
    ("  env step (LaneFollowingEnv._step)", phase("envs/lane_following.py", "_step")),
    ("    camera render", phase("envs/camera.py", "render")),
    ("aggregation (dataset.extend)", phase("aggregation.py", "extend")),
    ("training phase (fit)", phase("training.py", "fit")),
    ("evaluation", phase("evaluation.py", "__call__")),
    ("checkpoint", phase("checkpoint.py", "save")),
]
policy, env_step = phases[1][1], phases[6][1]
print(
    f"{args.algorithm}, camera, udem1, {args.episodes} x {args.horizon} steps, 1 robot, "
    f"{torch.get_num_threads()} threads; {wall:.1f} s under cProfile"
)
print("| phase | s | % of the run | us per collected step |")
print("|---|---|---|---|")
for label, seconds in phases:
    print(
        f"| {label} | {seconds:.2f} | {100 * seconds / wall:.0f}% | {1e6 * seconds / steps:.0f} |"
    )
overhead = phases[0][1] - policy - env_step
print(
    f"| collector's own handling (collection - policy - env) | {overhead:.2f} | "
    f"{100 * overhead / wall:.0f}% | {1e6 * overhead / steps:.0f} |"
)
if args.top:
    stats.sort_stats("tottime").print_stats(args.top)
