"""The paper's Table I: every algorithm x seeds, on the built-in env or the real simulator.

The paper's protocol by default: udem1, 10 episodes x 512 steps, one robot, camera 60x80,
episode 0 the teacher's alone, the same start poses for every algorithm. Resumable: each
(algorithm, seed) writes OUT/runs/NAME-seedS/metrics.csv when it finishes (a finished pair is
skipped on the next call) and checkpoints after every episode (an unfinished pair resumes).
The final learner is evaluated alone for a full lap of udem1 on the simulator
(``EVAL_LAP_STEPS`` = 1536 steps) from 4 held-out starts. Writes OUT/metrics.csv,
OUT/table.md (mean +- std across seeds) and OUT/fig3.png.

    python benchmarks/table1.py --env lane --seeds 3
    python benchmarks/table1.py --env lane --seeds 3 --jobs 2    # two runs at once, 1 thread each
    python benchmarks/table1.py --env duckietown --seeds 3      # the duckietown extra
    python benchmarks/table1.py --env duckietown --teacher simulated-human   # a late teacher

With ``--jobs N`` the runs go to N spawned processes with ``--threads`` torch threads each
(default: cores / N). A seed's counts depend on the thread count (the float rounding of the
training's convolutions), not on the jobs: ``--jobs 2`` gives the counts of ``--jobs 1
--threads 1``. Run on the whole protocol, it prints the wall time against the 15-minute goal.

``--teacher simulated-human`` gives the scripted teacher a person's flaws
(:class:`~torchrl_upms.human.HumanFlaws`: ``--reaction-delay``, ``--motor-delay``,
``--action-noise``, ``--lapses-per-minute``, ``--lapse-duration``).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import torch
from tqdm.auto import tqdm

from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.cli.flags import add_flags, from_flags
from torchrl_upms.envs import LaneEvalMetrics, load_map
from torchrl_upms.envs.duckietown import EVAL_LAP_STEPS
from torchrl_upms.envs.make import make_env, make_teacher
from torchrl_upms.human import HumanFlaws, SimulatedHuman, env_frame_rate
from torchrl_upms.modules.models import make_camera_learner
from torchrl_upms.record.fig3 import plot_fig3
from torchrl_upms.record.reports import (
    read_metrics_csv,
    summarize,
    summary_markdown,
    write_metrics_csv,
)
from torchrl_upms.trainers.algorithms import TABLE_ORDER, parse_algorithms
from torchrl_upms.trainers.trainer import InteractiveTrainer

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--env", default="lane", choices=["lane", "duckietown"])
parser.add_argument("--map", default="udem1")
parser.add_argument(
    "--algorithms",
    default="table",
    help="comma-separated names, 'table' (the ten of Table I) or 'all'",
)
parser.add_argument("--seeds", type=int, default=3)
parser.add_argument("--episodes", type=int, default=10)
parser.add_argument("--horizon", type=int, default=512)
parser.add_argument("--epochs", type=int, default=10)
parser.add_argument(
    "--eval-envs",
    type=int,
    default=4,
    help="robots in the final evaluation, from held-out starts",
)
parser.add_argument(
    "--eval-horizon",
    type=int,
    default=EVAL_LAP_STEPS,
    help="steps of the final evaluation (default: a full lap of udem1 on the simulator)",
)
parser.add_argument(
    "--jobs",
    type=int,
    default=1,
    help="(algorithm, seed) runs at once, each in its own process",
)
parser.add_argument(
    "--threads",
    type=int,
    default=None,
    help="torch threads per run (default: all cores / jobs); the counts of a seed depend on "
    "it (float rounding), not on --jobs",
)
parser.add_argument("--teacher", default="script", choices=["script", "simulated-human"])
add_flags(parser, HumanFlaws)
parser.add_argument("--out", default=None, help="default: runs/table1_ENV")
GOAL_MINUTES = 15.0  # the speed goal for the lane protocol (10 algorithms x 3 seeds)


def run_pair(args: argparse.Namespace, name: str, seed: int) -> float:
    """Trains one (algorithm, seed) and writes its metrics.csv; returns the wall seconds."""
    keep_freed_memory()  # reuse freed activations (no page faults per step)
    torch.set_num_threads(args.threads)
    run_dir = Path(args.out) / "runs" / f"{name}-seed{seed}"
    started = time.time()
    torch.manual_seed(seed)
    env = make_env(args.env, args.map, seed=seed)
    teacher = make_teacher(args.env, args.map)
    if args.teacher == "simulated-human":
        teacher = SimulatedHuman.from_flaws(
            teacher,
            from_flags(HumanFlaws, args),
            frame_rate=env_frame_rate(env),
            action_spec=env.action_spec,
            seed=seed,
        )
        env.append_transform(teacher.make_tensordict_primer())
    trainer = InteractiveTrainer(
        env,
        teacher,
        make_camera_learner(),
        name,
        episodes=args.episodes,
        horizon=args.horizon,
        epochs=args.epochs,
        seed=seed,
        eval_env=make_env(args.env, args.map, num_envs=args.eval_envs, seed=seed + 10_000),
        eval_every=args.episodes,
        eval_horizon=args.eval_horizon,
        eval_metrics=LaneEvalMetrics(load_map(args.map)),  # laps and lane error
        checkpoint_dir=run_dir / "checkpoint",
        log_dir=run_dir / "logs",
        progress=False,
    )
    try:
        rows = trainer.train(resume=True)
    finally:
        trainer.close()
    write_metrics_csv(rows, run_dir / "metrics.csv")
    return time.time() - started


def main() -> None:
    args = parser.parse_args()
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    args.threads = args.threads or max(1, (os.cpu_count() or 1) // args.jobs)
    args.out = args.out or f"runs/table1_{args.env}"
    from_flags(HumanFlaws, args)  # bad flaw flags fail here, before any run
    if args.algorithms == "table":
        names = list(TABLE_ORDER)
    else:
        names = parse_algorithms(args.algorithms)  # fails early on a typo, listing the names
    if args.algorithms == "all":  # in Table I's order, then any others
        names = [n for n in TABLE_ORDER if n in names] + [n for n in names if n not in TABLE_ORDER]
    out = Path(args.out)
    pairs = [(name, seed) for name in names for seed in range(args.seeds)]
    todo = [p for p in pairs if not (out / "runs" / f"{p[0]}-seed{p[1]}" / "metrics.csv").exists()]
    started = time.time()
    progress = tqdm(total=len(todo), desc=f"Table I on {args.env}")
    if args.jobs == 1:
        for name, seed in todo:
            tqdm.write(f"{name} seed {seed}: {run_pair(args, name, seed):.0f} s")
            progress.update()
    else:  # spawned workers: each its own torch threads, RNG and allocator
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(args.jobs, mp_context=context) as pool:
            futures = {pool.submit(run_pair, args, *p): p for p in todo}
            for future in as_completed(futures):
                name, seed = futures[future]
                tqdm.write(f"{name} seed {seed}: {future.result():.0f} s")
                progress.update()
    progress.close()
    wall = time.time() - started

    rows = read_metrics_csv(*sorted((out / "runs").glob("*/metrics.csv")))
    rows = [r for r in rows if r["algorithm"] in names and int(r["seed"]) < args.seeds]
    write_metrics_csv(rows, out / "metrics.csv")
    table = summary_markdown(summarize(rows, names), seeds=args.seeds)
    (out / "table.md").write_text(table + "\n")
    plot_fig3(rows, out / "fig3.png")
    print(table)
    print(f"\nwrote {out / 'metrics.csv'}, {out / 'table.md'} and {out / 'fig3.png'}")
    print(
        f"\n{len(todo)} runs in {wall / 60:.1f} min wall ({args.jobs} jobs x {args.threads} "
        f"threads, {os.cpu_count()} cores)"
    )
    protocol = (
        args.env == "lane"
        and set(names) >= set(TABLE_ORDER)
        and args.seeds >= 3
        and (args.episodes, args.horizon, args.epochs) == (10, 512, 10)
    )
    if protocol and len(todo) == len(pairs):  # a whole protocol timed in this call
        met = "met" if wall / 60 <= GOAL_MINUTES else "not met"
        goal = f"Table I on LaneFollowingEnv <= {GOAL_MINUTES:.0f} min"
        print(f"goal: {goal}: {wall / 60:.1f} min, {met}")


if __name__ == "__main__":
    main()
