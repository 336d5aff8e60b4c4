"""Safe interactive imitation learning on gymnasium's Pendulum-v1 (UPMS beyond lane following).

A scripted teacher (energy swing-up, then a PD law that catches and holds the pole upright)
attends only while the pole is far from upright (|theta| > 0.4 rad) or moving fast
(|theta'| > 1.5 rad/s), and stays in control once it has stepped in until the mixing rule
hands back (sticky). An MLP learner with MC dropout shares control with it; the chosen
algorithm decides who acts and what is aggregated; the learner trains after every episode.
Prints, per algorithm, the expert queries, the steps the teacher executed, and the learner's
return alone on fixed evaluation seeds beside the teacher's on the same seeds. Writes
OUT/metrics.csv and each run's folder OUT/checkpoints/<algorithm>-seed<seed>/ (config.json,
learner.pt, metrics.csv).

    torchrl-upms train pendulum                               # UPMS, 10 episodes x 200 steps
    torchrl-upms train pendulum --algorithm all --episodes 5
    torchrl-upms train pendulum --backend process --num-collectors 2
    torchrl-upms train pendulum --teacher human --num-envs 1 # swing it up yourself
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path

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
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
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
    parser.add_argument("--num-envs", type=POSITIVE_INT, default=4, help="pendulums per collector")
    parser.add_argument("--eval-envs", type=POSITIVE_INT, default=8, help="fixed evaluation seeds")
    parser.add_argument("--lr", type=POSITIVE_FLOAT, default=1e-3, help="Adam's learning rate")
    parser.add_argument("--out", default="runs/pendulum", help="the output folder")
    add_flags(parser, TrainerConfig, skip=("checkpoint_dir", "log_dir"))  # the shared flags
    add_flags(parser, BackendConfig)
    parser.set_defaults(horizon=200, batch_size=64)
    add_recipe_flags(parser, defaults, progress=False)  # --teacher, --demos, output
    return parser


def main(
    argv: list[str] | None = None, *, prog: str | None = None, defaults: dict | None = None
) -> None:
    """The recipe (``argv``: default ``sys.argv[1:]``; ``defaults``: e.g. a human teacher's)."""
    parser = make_parser(prog, defaults)
    args = parser.parse_args(argv)
    check_demonstration_flags(parser, args)
    require_positive(parser, args, "num_envs", "eval_envs")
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
    # A factory from an importable module: process and Ray workers make their own envs with it.
    env_spec = recipe("torchrl_upms.envs.pendulum.make_pendulum_env", num_envs=args.num_envs)
    env_factory = functools.partial(make_pendulum_env, **env_spec["kwargs"])
    eval_env = make_pendulum_env(num_envs=args.eval_envs)
    eval_seed = 100_000  # fixed starts, far from the training seeds
    evaluation = {  # how a saved learner is scored (torchrl-upms eval)
        "env": recipe("torchrl_upms.envs.pendulum.make_pendulum_env", num_envs=args.eval_envs),
        "horizon": args.horizon,
        "seeds": [eval_seed],
        "metrics": None,
    }

    # The teacher alone on the evaluation seeds: the score the learner is measured against.
    teacher_score = evaluate(
        make_pendulum_teacher(),
        eval_env,
        horizon=args.horizon,
        seed=eval_seed,
        action_key=keys.TEACHER_ACTION,
    )["eval_return"]

    # ------------------------------------------------------------------------ runs
    teaching = Teaching(args, out)  # the script, a person, or a simulated person
    rows: list[dict] = []
    summary: list[tuple[str, int, int, int, float | None]] = []
    started = time.time()
    for name in algorithms:
        torch.manual_seed(args.seed)
        learner_spec = recipe(
            "torchrl_upms.modules.models.make_state_learner",
            obs_dim=3,
            action_dim=1,
            hidden=(128, 128),
        )
        learner = build(learner_spec, LEARNER_FACTORIES)
        env, teacher = env_factory, make_pendulum_teacher(sticky=True)
        if teaching.kind != "script":  # the env here: a person's view and pace, or its state
            human = args.teacher == "human"  # one pendulum, drawn for the view
            drawn = {"render_mode": "rgb_array"} if human else {}
            env = make_pendulum_env(num_envs=1 if human else args.num_envs, **drawn)
            env.set_seed(args.seed)
            env, teacher = teaching.setup(
                env,
                teacher,
                CommandMapping.for_box(env.action_spec),  # right: positive torque
                run=f"{name}-seed{args.seed}",
                seed=args.seed,
                horizon=args.horizon,
            )
        run_dir = run_folder(out, f"{name}-seed{args.seed}")  # checkpoint, config.json, ...
        # Adam (recipe_trainer): the paper's AdaGrad at 1e-3 is for the lane CNN; this MLP fits
        # the torque law (swing-up and catch, with a switch between them) far better with Adam.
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
        )
        learner_score = evaluate(trainer.learner, eval_env, horizon=args.horizon, seed=eval_seed)[
            "eval_return"
        ]
        run[-1]["eval_return"] = learner_score
        finish_run(run_dir, run)  # the run's rows (learner.pt: the trainer's)
        rows += run
        queries = sum(r["interventions"] for r in run)
        executed = sum(r["teacher_steps"] for r in run)
        frames = sum(r["frames"] for r in run)
        summary.append((name, queries, executed, frames, learner_score))
        print(
            f"{name:>16}: {queries:5d} expert queries, teacher executed {executed:5d} of "
            f"{frames} steps; learner alone {learner_score:8.1f} vs teacher {teacher_score:8.1f}"
        )
        if teaching.stopped:  # ESC: this run is saved; the next ones are not started
            break

    teaching.close()

    # ------------------------------------------------------------------------ outputs
    write_metrics_csv(rows, out / "metrics.csv")
    print(
        f"\nPendulum-v1, {args.episodes} x {args.horizon} steps x {args.num_envs} envs "
        f"({args.backend}); return on {args.eval_envs} fixed seeds; {time.time() - started:.0f} s\n"
    )
    print("| algorithm | expert queries | teacher steps | learner return | teacher return |")
    print("|---|---|---|---|---|")
    for name, queries, executed, frames, score in summary:
        print(f"| {name} | {queries} | {executed} / {frames} | {score:.1f} | {teacher_score:.1f} |")
    print(f"\nwrote {out / 'metrics.csv'}")
    if args.backend == "ray":
        import ray

        ray.shutdown()


if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
