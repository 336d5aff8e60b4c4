"""Safe interactive imitation learning for lane following (the UPMS paper's experiment).

A privileged pure-pursuit teacher (gated: it steps in when the robot drifts more than 4 cm
from the lane centre) and a learner with MC dropout share control of the robot; the chosen
algorithm decides who acts at every step, what is aggregated, and the learner trains on the
aggregated data after every episode. Prints a per-episode table and a Table-I-style summary;
writes OUT/metrics.csv and OUT/fig3.png.

    python examples/lane_following.py                         # UPMS, camera, udem1, 10 x 512
    python examples/lane_following.py --algorithm all --obs state --episodes 5
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from torchrl.envs import TransformedEnv
from tqdm.auto import tqdm

from torchrl_upms import teacher_state_primer
from torchrl_upms.algorithms import algorithm_names, make_algorithm, parse_algorithms
from torchrl_upms.envs.lane_following import STATE_DIM
from torchrl_upms.envs.make import make_env, make_teacher
from torchrl_upms.metrics import (
    per_episode_table,
    plot_fig3,
    summarize,
    summary_markdown,
    write_metrics_csv,
)
from torchrl_upms.models import make_camera_learner, make_state_learner
from torchrl_upms.training import InteractiveTrainer

# ---------------------------------------------------------------------------- flags
parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument(
    "--algorithm",
    default="upms",
    help=f"one of {algorithm_names()}, a comma-separated list, or 'all'",
)
parser.add_argument("--env", default="lane", choices=["lane", "duckietown"])
parser.add_argument("--map", default="udem1", help="loop_empty, udem1 or a map YAML path")
parser.add_argument("--obs", default="camera", choices=["camera", "state"])
parser.add_argument("--episodes", type=int, default=10)
parser.add_argument("--horizon", type=int, default=512)
parser.add_argument("--seed", type=int, default=0, help="first seed")
parser.add_argument("--seeds", type=int, default=1, help="number of seeds (seed, seed+1, ...)")
parser.add_argument("--num-envs", type=int, default=1, help="robots driven in parallel")
parser.add_argument("--eval-envs", type=int, default=4, help="robots in each evaluation")
parser.add_argument("--eval-every", type=int, default=1, help="evaluate every N episodes")
parser.add_argument("--threads", type=int, default=None, help="torch threads (default: all)")
parser.add_argument("--epochs", type=int, default=10)
parser.add_argument("--batch-size", type=int, default=32)
parser.add_argument(
    "--mc",
    default="head",
    choices=["head", "full"],
    help="CNN MC dropout in the dense head only (fast) or the whole net",
)
parser.add_argument("--explorer", default="uniform", choices=["uniform", "gaussian", "authors"])
parser.add_argument("--start-pose-seed", type=int, default=1234)
parser.add_argument("--out", default="runs/lane_following")
parser.add_argument("--resume", action="store_true", help="continue from OUT's checkpoints")
args = parser.parse_args()

algorithms = parse_algorithms(args.algorithm)  # fails early, listing the names, on a typo
if args.threads:
    torch.set_num_threads(args.threads)
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)


# ---------------------------------------------------------------------------- envs
def make_learner():
    if args.obs == "camera":
        return make_camera_learner(mc=args.mc)
    return make_state_learner(STATE_DIM)


# ---------------------------------------------------------------------------- runs
rows: list[dict] = []
started = time.time()
for name in algorithms:
    for seed in range(args.seed, args.seed + args.seeds):
        print(f"\n== {name}, seed {seed}: {make_algorithm(name).description}")
        print(per_episode_table({}, 0, header=True))
        torch.manual_seed(seed)
        env = TransformedEnv(
            make_env(args.env, args.map, num_envs=args.num_envs, obs=args.obs, seed=seed),
            teacher_state_primer(),
        )
        eval_env = make_env(
            args.env, args.map, num_envs=args.eval_envs, obs=args.obs, seed=seed + 10_000
        )
        trainer = InteractiveTrainer(
            env,
            make_teacher(args.env, args.map),
            make_learner(),
            name,
            episodes=args.episodes,
            horizon=args.horizon,
            epochs=args.epochs,
            batch_size=args.batch_size,
            explorer=args.explorer,
            seed=seed,
            start_pose_seed=args.start_pose_seed,
            eval_env=eval_env,
            eval_every=args.eval_every,
            checkpoint_dir=out / "checkpoints" / f"{name}-seed{seed}",
            log_dir=out / "logs",
            on_episode=lambda row: tqdm.write(per_episode_table(row, row["episode"])),
        )
        try:
            rows += trainer.train(resume=args.resume)
        finally:
            trainer.close()

# ---------------------------------------------------------------------------- outputs
write_metrics_csv(rows, out / "metrics.csv")
plot_fig3(rows, out / "fig3.png")
print(
    f"\nTable I style ({args.env}, {args.map}, {args.obs}, {args.episodes} x {args.horizon}; "
    f"{time.time() - started:.0f} s):\n"
)
print(summary_markdown(summarize(rows, algorithms), seeds=args.seeds))
print(f"\nwrote {out / 'metrics.csv'} and {out / 'fig3.png'}")
