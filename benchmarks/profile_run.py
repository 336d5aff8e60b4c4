"""Where a run spends its time: the main job (or any algorithm) under cProfile, by phase.

The phases are cumulative times of the functions that run them (cProfile's ``cumtime``):
collection (the collector's batches) split into the mixing policy (and inside it the learner,
the teacher's steps and the rule) and the env's step (and inside it the camera), the
aggregation, the training phase, the evaluation and the checkpoint. What the collector spends
around the policy and the env is its own overhead (TorchRL's step bookkeeping).

    python benchmarks/profile_run.py                      # UPMS, camera, udem1, 3 x 512
    python benchmarks/profile_run.py --algorithm dagger --episodes 2
    python benchmarks/profile_run.py --table1 --algorithm dagger   # one pair of Table I
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from collections import defaultdict

import torch

from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.envs import LaneEvalMetrics, load_map, make_env, make_teacher
from torchrl_upms.envs.duckietown import EVAL_LAP_STEPS
from torchrl_upms.modules.models import make_camera_learner
from torchrl_upms.trainers.trainer import InteractiveTrainer

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--algorithm", default="upms")
parser.add_argument("--episodes", type=int, default=3)
parser.add_argument("--horizon", type=int, default=512)
parser.add_argument("--threads", type=int, default=None)
parser.add_argument("--top", type=int, default=0, help="also print the N heaviest functions")
parser.add_argument(
    "--table1",
    action="store_true",
    help="one (algorithm, seed) of benchmarks/table1.py: 10 episodes, the final learner "
    "evaluated alone for a full lap (EVAL_LAP_STEPS) from 4 starts",
)
args = parser.parse_args()
if args.table1:
    args.episodes = 10
eval_every, eval_horizon = (args.episodes, EVAL_LAP_STEPS) if args.table1 else (1, None)
keep_freed_memory()  # reuse freed activations (no page faults per step)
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
    eval_every=eval_every,
    eval_horizon=eval_horizon,
    checkpoint_dir=f"{out}/checkpoint",
    log_dir=f"{out}/logs",
    progress=False,
)
# Wall time per phase (wrappers), and cProfile inside the collection phase alone, so that the
# learner's and the env's time there is not mixed with the evaluation's calls of them.
wall_of: dict[str, float] = defaultdict(float)


def timed(name: str, fn):
    def wrapper(*args_, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args_, **kwargs)
        finally:
            wall_of[name] += time.perf_counter() - t

    return wrapper


profiler = cProfile.Profile()
episode = InteractiveCollector.episode


def profiled_episode(self, *args_, **kwargs):
    batches = episode(self, *args_, **kwargs)
    while True:
        t = time.perf_counter()
        profiler.enable()
        try:
            batch = next(batches)
        except StopIteration:
            return
        finally:
            profiler.disable()
            wall_of["collection"] += time.perf_counter() - t
        yield batch


InteractiveCollector.episode = profiled_episode
trainer.fit = timed("training phase (fit)", trainer.fit)
trainer.save_checkpoint = timed("checkpoint", trainer.save_checkpoint)
trainer.dataset.extend = timed("aggregation (dataset.extend)", trainer.dataset.extend)
evaluation = trainer.evaluation
trainer.evaluation = timed("evaluation", evaluation)
trainer.evaluation.due = evaluation.due
started = time.perf_counter()
trainer.train()
wall = time.perf_counter() - started
trainer.close()

stats = pstats.Stats(profiler)
cum: dict[tuple[str, str], float] = {}
for (filename, _, name), (_, _, _, cumtime, _) in stats.stats.items():
    key = (filename.split("site-packages/")[-1].split("torchrl_upms/")[-1], name)
    cum[key] = max(cum.get(key, 0.0), cumtime)


def inside(file_part: str, name: str) -> float:
    """cProfile's cumulative seconds of a function during collection (profiler clock)."""
    return max((t for (f, n), t in cum.items() if file_part in f and n == name), default=0.0)


steps = args.episodes * args.horizon
total_profiled = stats.total_tt
scale = wall_of["collection"] / total_profiled if total_profiled else 1.0  # to wall seconds
parts = [
    ("mixing policy forward", inside("mixing/base.py", "forward")),
    ("  learner (MC dropout, 25 samples)", inside("uncertainty.py", "forward")),
    ("  teacher uncertainty step", inside("modules/teachers.py", "uncertainty_step")),
    ("  teacher action step (asked rows)", inside("modules/teachers.py", "action_step")),
    ("  the rule (decide)", inside("mixing/upms.py", "decide") or inside("baselines.py", "decide")),
    ("env step (LaneFollowingEnv._step)", inside("envs/lane/env.py", "_step")),
    ("  camera render", inside("envs/lane/camera.py", "render")),
]
print(
    f"{args.algorithm}, camera, udem1, {args.episodes} x {args.horizon} steps, 1 robot, "
    f"{torch.get_num_threads()} threads: {wall:.1f} s wall"
)
print("| phase (wall) | s | % of the run | us per collected step |")
print("|---|---|---|---|")
for name in (
    "collection",
    "aggregation (dataset.extend)",
    "training phase (fit)",
    "evaluation",
    "checkpoint",
):
    seconds = wall_of[name]
    print(f"| {name} | {seconds:.2f} | {100 * seconds / wall:.0f}% | {1e6 * seconds / steps:.0f} |")
rest = wall - sum(wall_of.values())
print(f"| the rest (episode loop, tally, logging) | {rest:.2f} | {100 * rest / wall:.0f}% | |")
print("\nInside collection (cProfile, scaled to its wall time):\n")
print("| part | s | % of collection | us per step |")
print("|---|---|---|---|")
for label, seconds in parts:
    seconds *= scale
    share = 100 * seconds / wall_of["collection"]
    print(f"| {label} | {seconds:.2f} | {share:.0f}% | {1e6 * seconds / steps:.0f} |")
own = wall_of["collection"] - scale * (parts[0][1] + parts[5][1])
share = 100 * own / wall_of["collection"]
print(f"| TorchRL's collector around them | {own:.2f} | {share:.0f}% | {1e6 * own / steps:.0f} |")
if args.top:
    stats.sort_stats("tottime").print_stats(args.top)
