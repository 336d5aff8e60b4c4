"""Safe interactive imitation learning on gymnasium's CarRacing-v3, learner from pixels.

The teacher has privileged access to the track (pure pursuit on the centre line, speed from
the curvature ahead) and attends while the car is more than 2 units off the centre line,
heading more than 0.35 rad off it, or slower than 10 units/s, staying in control once it has
stepped in until the mixing rule hands back. The learner sees only the 96x96 frames, resized
with torch (64x64 by default), through a CNN with MC dropout. ``"out_of_bounds"`` marks the
step on which the car leaves the road. Prints, per algorithm, the expert queries, the steps
the teacher executed, the safety violations, and the learner's return alone on fixed tracks
beside the teacher's. Writes OUT/metrics.csv and each run's folder
OUT/checkpoints/<algorithm>-seed<seed>/ (config.json, learner.pt, metrics.csv). Needs the
``box2d`` extra.

    torchrl-upms train car-racing                             # UPMS, 10 episodes x 1000 steps
    torchrl-upms train car-racing --algorithm upms,dagger --episodes 5
    torchrl-upms train car-racing --teacher human            # drive it yourself
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path
from typing import cast

import torch

from torchrl_upms import keys
from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.cli.flag_types import ALGORITHMS, POSITIVE_FLOAT, POSITIVE_INT
from torchrl_upms.cli.flags import (
    add_flags,
    algorithms_flag,
    check_demonstration_flags,
    command_parser,
    require_positive,
    torchrl_messages,
)
from torchrl_upms.cli.run_checks import check_run_folders
from torchrl_upms.cli.run_folder import finish_run, run_folder, train_recipe
from torchrl_upms.cli.teaching import Teaching, add_recipe_flags, check_teacher_flags
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.collectors.local_ray import start_local_ray
from torchrl_upms.config import BackendConfig, TrainerConfig
from torchrl_upms.data.learner_io import LEARNER_FACTORIES
from torchrl_upms.data.recipes import build, recipe
from torchrl_upms.envs.car_racing import make_car_racing_env, make_car_racing_teacher
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.record.reports import write_metrics_csv
from torchrl_upms.trainers.algorithms import algorithm_names


def make_parser(prog: str | None = None, defaults: dict | None = None) -> argparse.ArgumentParser:
    """The recipe's parser (``defaults``: e.g. a human teacher's)."""
    parser = command_parser(prog, __doc__)
    parser.add_argument(
        "--algorithm",
        default="upms",
        type=ALGORITHMS,
        help=f"one of {algorithm_names()}, a comma-separated list, or 'all'",
    )
    parser.add_argument(
        "--image-size",
        type=POSITIVE_INT,
        nargs=2,
        default=(64, 64),
        metavar=("H", "W"),
        help="the size the learner sees",
    )
    parser.add_argument(
        "--eval-episodes", type=POSITIVE_INT, default=3, help="fixed evaluation tracks"
    )
    parser.add_argument("--lr", type=POSITIVE_FLOAT, default=1e-3, help="Adam's learning rate")
    parser.add_argument("--out", default="runs/car_racing", help="the output folder")
    add_flags(parser, TrainerConfig, skip=("checkpoint_dir", "log_dir"))  # the shared flags
    add_flags(parser, BackendConfig)
    parser.set_defaults(horizon=1000, epochs=5, batch_size=64)
    add_recipe_flags(parser, defaults, progress=True)  # --teacher, --demos, output
    return parser


def main(
    argv: list[str] | None = None, *, prog: str | None = None, defaults: dict | None = None
) -> None:
    """The recipe (``argv``: default ``sys.argv[1:]``; ``defaults``: e.g. a human teacher's)."""
    parser = make_parser(prog, defaults)
    args = parser.parse_args(argv)
    check_demonstration_flags(parser, args)
    require_positive(parser, args, "eval_episodes")
    check_teacher_flags(parser, args)
    # An unknown or empty name: exit 2, the known names listed.
    algorithms = algorithms_flag(parser, args.algorithm)
    check_run_folders(parser, args, algorithms, [args.seed])
    with torchrl_messages(args.verbose):
        run(args, algorithms, prog)


def run(args: argparse.Namespace, algorithms: list[str], prog: str | None) -> None:
    """Every algorithm's run of the parsed flags, then the summary and the outputs."""

    keep_freed_memory()  # reuse freed activations (no page faults per step)
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # Ray: a local cluster on loopback, one CPU per actor (multi-node: docs/guides/scaling.md).
    ray_options = start_local_ray(args.num_collectors) if args.backend == "ray" else None

    # ------------------------------------------------------------------------ envs
    image_size = tuple(args.image_size)
    steps = args.horizon
    env_spec = recipe(
        "torchrl_upms.envs.car_racing.make_car_racing_env",
        image_size=image_size,
        max_episode_steps=args.horizon,
    )
    env_factory = functools.partial(make_car_racing_env, image_size, max_episode_steps=args.horizon)
    eval_env = env_factory()
    eval_seeds = [100_000 + i for i in range(args.eval_episodes)]
    evaluation = {"env": env_spec, "horizon": steps, "seeds": eval_seeds, "metrics": None}

    def score(actor, action_key=keys.LEARNER_ACTION) -> dict[str, float]:
        """Mean return and leave-the-road events over the fixed evaluation tracks."""
        runs = [
            evaluate(actor, eval_env, horizon=steps, seed=seed, action_key=action_key)
            for seed in eval_seeds
        ]
        return {
            name: sum(cast(float, r[name]) for r in runs) / len(runs)  # horizon > 0: floats
            for name in ("eval_return", "eval_out_of_bounds")
        }

    teacher_score = score(
        make_car_racing_teacher(always=True, sticky=False), action_key=keys.TEACHER_ACTION
    )

    # ------------------------------------------------------------------------ runs
    teaching = Teaching(args, out)  # the script, a person, or a simulated person
    rows: list[dict] = []
    summary: list[tuple] = []
    started = time.time()
    for name in algorithms:
        torch.manual_seed(args.seed)
        learner_spec = recipe(
            "torchrl_upms.modules.models.make_camera_learner", camera_size=image_size, action_dim=3
        )
        learner = build(learner_spec, LEARNER_FACTORIES)
        env, teacher = env_factory, make_car_racing_teacher(sticky=True)
        if teaching.kind != "script":  # the env here: a person's view and pace, or its state
            env = env_factory()
            env.set_seed(args.seed)
            env, teacher = teaching.setup(
                env,
                teacher,
                CommandMapping.car_racing(),  # steer: left / right; up: gas; down: brake
                run=f"{name}-seed{args.seed}",
                seed=args.seed,
                horizon=args.horizon,
            )
        run_dir = run_folder(out, f"{name}-seed{args.seed}")  # checkpoint, config.json, ...
        trainer, run = train_recipe(
            env,  # a factory is made (and seeded with --seed) by the trainer, or by each worker
            teacher,
            learner,
            name,
            args,
            teaching=teaching,
            run_dir=run_dir,
            out=out,
            learner_spec=learner_spec,
            env_spec=env_spec,
            evaluation=evaluation,
            prog=prog,
            ray_options=ray_options,
            progress=args.progress,
        )
        learner_score = score(trainer.learner)
        run[-1].update(learner_score)
        finish_run(run_dir, run)  # the run's rows (learner.pt: the trainer's)
        rows += run
        queries = sum(r["interventions"] for r in run)
        executed = sum(r["teacher_steps"] for r in run)
        violations = sum(r["safety_violations"] for r in run)
        frames = sum(r["frames"] for r in run)
        summary.append((name, queries, executed, frames, violations, learner_score))
        print(
            f"{name:>16}: {queries:6d} expert queries, teacher executed {executed:6d} of "
            f"{frames} steps, {violations} safety violations; learner alone "
            f"{learner_score['eval_return']:7.1f} vs teacher {teacher_score['eval_return']:7.1f}"
        )
        if teaching.stopped:  # ESC: this run is saved; the next ones are not started
            break

    teaching.close()

    # ------------------------------------------------------------------------ outputs
    write_metrics_csv(rows, out / "metrics.csv")
    print(
        f"\nCarRacing-v3, {args.episodes} x {args.horizon} steps, frames {image_size} "
        f"({args.backend}); {len(eval_seeds)} fixed evaluation tracks; "
        f"{time.time() - started:.0f} s\n"
    )
    print(
        "| algorithm | expert queries | teacher steps | safety violations | learner return "
        "| learner off-road | teacher return | teacher off-road |"
    )
    print("|---|---|---|---|---|---|---|---|")
    t_ret, t_off = teacher_score["eval_return"], teacher_score["eval_out_of_bounds"]
    for name, queries, executed, frames, violations, s in summary:
        print(
            f"| {name} | {queries} | {executed} / {frames} | {violations} | "
            f"{s['eval_return']:.1f} | {s['eval_out_of_bounds']:.2f} | {t_ret:.1f} | {t_off:.2f} |"
        )
    print(f"\nwrote {out / 'metrics.csv'}")
    if args.backend == "ray":
        import ray

        ray.shutdown()


if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
