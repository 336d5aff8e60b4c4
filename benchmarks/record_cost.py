"""What the episode record costs the main job, and what exporting it costs.

1. The record's own time: one episode of the main job's batches (camera, udem1, 1 robot x
   512 steps, UPMS) is collected once, then written to a fresh record ``--reps`` times
   (``EpisodeRecord.append`` + ``commit``, the calls a run makes per episode); the median.
2. With ``--run-dir`` (a main job's checkpoint directory, e.g.
   ``runs/lane_following/checkpoints/upms-seed0``): its record's size on disk, and the time
   to export it to LeRobot v3.0 and to Minari, with the exports' sizes.

    python benchmarks/record_cost.py
    python benchmarks/record_cost.py --run-dir runs/lane_following/checkpoints/upms-seed0
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import torch

from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.contracts import draw_start_poses
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.modules.explorers import make_explorer
from torchrl_upms.modules.models import make_camera_learner
from torchrl_upms.record.episodes import EpisodeRecord
from torchrl_upms.trainers.algorithms import make_algorithm

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--reps", type=int, default=10)
parser.add_argument("--horizon", type=int, default=512)
parser.add_argument("--run-dir", default=None)
args = parser.parse_args()


def du(path: Path) -> str:
    done = subprocess.run(["du", "-sh", str(path)], capture_output=True, text=True)
    return done.stdout.split()[0]


torch.manual_seed(0)
env = make_env("lane", "udem1", num_envs=1, obs="camera", seed=0)
algorithm = make_algorithm("upms")
policy = algorithm.make_policy(
    make_teacher("lane", "udem1"),
    make_camera_learner(),
    make_explorer("uniform", env.action_spec),
    observation_spec=env.observation_spec_unbatched,
    action_spec=env.full_action_spec_unbatched[env.action_key],
)
collector = InteractiveCollector(env, policy, horizon=args.horizon)
batches = [b.clone() for b in collector.episode(1, draw_start_poses(env, 1235))]
collector.shutdown()
times = []
for _ in range(args.reps):
    with tempfile.TemporaryDirectory() as tmp:
        record = EpisodeRecord(tmp, 10 * args.horizon, label_rule=algorithm.labels)
        record.append(batches[0][..., :1], 0)  # the first write allocates the files
        record.rewind(0)
        start = time.perf_counter()
        for batch in batches:
            record.append(batch, 1)
        record.commit(1)
        times.append(time.perf_counter() - start)
print(
    f"record, one episode ({args.horizon} rows): median {statistics.median(times):.4f} s "
    f"over {args.reps} (min {min(times):.4f}, max {max(times):.4f})"
)

if args.run_dir:
    from torchrl_upms.data import export, load_record

    run = Path(args.run_dir)
    print(f"record: {len(load_record(run))} rows, {du(run / 'record')} on disk")
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in ("lerobot", "minari"):
            start = time.perf_counter()
            out = export(run, Path(tmp) / fmt, format=fmt)
            print(f"export {fmt}: {time.perf_counter() - start:.2f} s, {du(out)}")
