"""A gymnasium task as a training recipe: what a task names (its env and teacher factories, its
protocol's defaults) and the one runner every such recipe shares.

A :class:`GymTask` is data: the env factory (a module-level function, so process and Ray
workers can make it) and its keyword arguments, the teacher factory (called with the env's
unbatched action spec), the protocol's defaults and the summary it prints. :func:`run_task`
parses the recipe's flags, scores the teacher alone on the held-out evaluation seeds, trains
every algorithm asked for (a categorical learner on a discrete action spec, with the
``sampled`` explorer; an MLP with MC dropout and the Gaussian explorer on a continuous one),
scores each learner alone on the same seeds, and writes ``OUT/metrics.csv`` and each run's
folder ``OUT/checkpoints/<algorithm>-seed<seed>/`` (``config.json``, ``learner.pt``,
``metrics.csv``; ``torchrl-upms eval`` and ``inspect`` read it).

The scores are the env's own episodes (:mod:`~torchrl_upms.collectors.episode_returns`): each
of the ``--eval-envs`` robots starts from its seed (``100000 + i``) and runs
``--eval-horizon`` steps; ``eval_episode_return`` is the mean return of the episodes that ended
in them, ``eval_success_rate`` their share that ended well (landed, balanced), and the
episodes still running at the horizon are counted apart.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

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
from torchrl_upms.cli.teaching import Teaching, add_recipe_flags
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.collectors.local_ray import start_local_ray
from torchrl_upms.config import BackendConfig, TrainerConfig
from torchrl_upms.data.learner_io import LEARNER_FACTORIES
from torchrl_upms.data.recipes import build, recipe
from torchrl_upms.modules.discrete_actions import DiscreteActions
from torchrl_upms.record.reports import write_metrics_csv
from torchrl_upms.trainers.algorithms import algorithm_names

EVAL_SEED = 100_000  # the held-out evaluation starts, far from the training seeds


@dataclasses.dataclass(frozen=True)
class GymTask:
    """A gymnasium task's recipe (see the module docstring).

    Attributes:
        name: the recipe's name (``torchrl-upms train NAME``).
        doc: the recipe's ``--help`` text.
        env_factory: the dotted name of the env factory (it takes ``num_envs`` and ``env_kwargs``).
        teacher_factory: ``teacher_factory(action_spec, sticky=..., always=...)``.
        defaults: the protocol's defaults (``episodes``, ``horizon``, ``eval_horizon``...).
        env_flags: the env's own flags: ``(flag, dest, kwargs for add_argument)`` whose value goes
            to the env factory under ``dest``.
        hidden: the learner's hidden layers.
    """

    name: str
    doc: str
    env_factory: str
    teacher_factory: Callable[..., Any]
    defaults: dict = dataclasses.field(default_factory=dict)
    env_flags: tuple = ()
    hidden: tuple[int, ...] = (64, 64)

    def make_env(self, **kwargs) -> Any:
        """The env from :attr:`env_factory` with ``kwargs``."""
        module, _, attr = self.env_factory.rpartition(".")
        return getattr(importlib.import_module(module), attr)(**kwargs)


def make_parser(task: GymTask, prog: str | None, defaults: dict | None) -> argparse.ArgumentParser:
    """The recipe's parser: the algorithms, envs, learner, output, the shared config flags."""
    parser = command_parser(prog, task.doc)
    parser.add_argument(
        "--algorithm",
        default="upms",
        type=ALGORITHMS,
        help=f"one of {algorithm_names()}, a comma-separated list, or 'all'",
    )
    parser.add_argument("--num-envs", type=POSITIVE_INT, default=1, help="envs per collector")
    parser.add_argument("--eval-envs", type=POSITIVE_INT, default=10, help="held-out seeds")
    parser.add_argument("--lr", type=POSITIVE_FLOAT, default=1e-3, help="Adam's learning rate")
    parser.add_argument("--out", default=f"runs/{task.name}", help="the output folder")
    for flag, dest, options in task.env_flags:
        parser.add_argument(flag, dest=dest, **options)
    add_flags(parser, TrainerConfig, skip=("checkpoint_dir", "log_dir"))
    add_flags(parser, BackendConfig)
    parser.set_defaults(**task.defaults)
    add_recipe_flags(parser, defaults, progress=False)
    return parser


def main(
    task: GymTask,
    argv: list[str] | None = None,
    *,
    prog: str | None = None,
    defaults: dict | None = None,
) -> None:
    """The recipe of ``task`` (``argv``: default ``sys.argv[1:]``)."""
    parser = make_parser(task, prog, defaults)
    args = parser.parse_args(argv)
    check_demonstration_flags(parser, args)
    require_positive(parser, args, "num_envs", "eval_envs")
    if args.teacher != "script":  # no input mapping for these tasks' actions yet
        parser.error(
            f"--teacher {args.teacher}: the {task.name} recipe has a scripted teacher only"
        )
    algorithms = algorithms_flag(parser, args.algorithm)
    check_run_folders(parser, args, algorithms, [args.seed])
    with torchrl_messages(args.verbose):
        run_task(task, args, algorithms, prog)


def entry_points(task: GymTask) -> tuple[Callable[..., argparse.ArgumentParser], Callable]:
    """A task's recipe module's ``make_parser(prog, defaults)`` (the command caches it) and
    ``main(argv, *, prog, defaults)``."""

    def make_task_parser(prog: str | None = None, defaults: dict | None = None):
        """The recipe's parser (``defaults``: flag values that replace the recipe's)."""
        return make_parser(task, prog, defaults)

    def task_main(
        argv: list[str] | None = None, *, prog: str | None = None, defaults: dict | None = None
    ) -> None:
        """The recipe (``argv``: default ``sys.argv[1:]``)."""
        main(task, argv, prog=prog, defaults=defaults)

    return make_task_parser, task_main


def run_task(task: GymTask, args: argparse.Namespace, algorithms: list[str], prog) -> list[dict]:
    """Every algorithm's run of the parsed flags, then the summary and the outputs; the rows."""
    keep_freed_memory()
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ray_options = start_local_ray(args.num_collectors) if args.backend == "ray" else None
    env_kwargs = {dest: getattr(args, dest) for _, dest, _ in task.env_flags}
    env_spec = recipe(task.env_factory, num_envs=args.num_envs, **env_kwargs)
    env_factory = functools.partial(task.make_env, **env_spec["kwargs"])
    eval_horizon = args.eval_horizon or args.horizon
    evaluation = {  # how a saved learner is scored (torchrl-upms eval)
        "env": recipe(task.env_factory, num_envs=args.eval_envs, **env_kwargs),
        "horizon": eval_horizon,
        "seeds": [EVAL_SEED],
        "metrics": None,
    }
    probe = task.make_env(num_envs=1, **env_kwargs)  # the specs
    spec = probe.action_spec_unbatched
    discrete = DiscreteActions.from_spec(spec)
    obs_dim = int(probe.observation_spec_unbatched[keys.OBSERVATION].shape[-1])
    probe.close()

    def score(actor, action_key=keys.LEARNER_ACTION) -> dict:
        # A fresh env each time: Box2D keeps one world per env across resets, and its contact
        # order carries over, so a reused env would not replay the same episodes.
        env = task.make_env(num_envs=args.eval_envs, **env_kwargs)
        try:
            return evaluate(actor, env, horizon=eval_horizon, seed=EVAL_SEED, action_key=action_key)
        finally:
            env.close()

    teacher_score = score(task.teacher_factory(spec, always=True), keys.TEACHER_ACTION)
    teaching = Teaching(args, out)
    rows: list[dict] = []
    summary: list[tuple] = []
    started = time.time()
    for name in algorithms:
        torch.manual_seed(args.seed)
        learner_spec = recipe(
            "torchrl_upms.modules.models.make_state_learner",
            obs_dim=obs_dim,
            hidden=list(task.hidden),
            action_spec=None if discrete is None else discrete.to_json(),
            action_dim=None if discrete is not None else int(spec.shape[-1]),
        )
        learner = build(learner_spec, LEARNER_FACTORIES)
        # sticky: once in control the teacher keeps it until the rule hands back (as Pendulum's)
        teacher = task.teacher_factory(spec, sticky=True)
        run_dir = run_folder(out, f"{name}-seed{args.seed}")
        trainer, run = train_recipe(
            env_factory,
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
            explorer="gaussian" if discrete is None else "sampled",
        )
        scores = score(trainer.learner)
        run[-1].update(scores)
        finish_run(run_dir, run)
        rows += run
        queries = sum(r["interventions"] for r in run)
        crashes = sum(r["safety_violations"] or 0 for r in run)
        summary.append((name, queries, crashes, scores))
        print(
            f"{name:>18}: {queries:6d} expert queries, {crashes:3d} training crashes; learner "
            f"alone {_text(scores['eval_episode_return'])} per episode "
            f"(success {_text(scores['eval_success_rate'])}) vs teacher "
            f"{_text(teacher_score['eval_episode_return'])}"
        )
    teaching.close()
    write_metrics_csv(rows, out / "metrics.csv")
    print(
        f"\n{task.name}, {args.episodes} x {args.horizon} steps x {args.num_envs} envs; the env's "
        f"own episodes on {args.eval_envs} held-out seeds, {eval_horizon} steps each; "
        f"{time.time() - started:.0f} s\n"
    )
    print("| algorithm | expert queries | training crashes | learner return | learner success |")
    print("|---|---|---|---|---|")
    for name, queries, crashes, s in summary:
        row = f"| {name} | {queries} | {crashes} | {_text(s['eval_episode_return'])} "
        print(row + f"| {_text(s['eval_success_rate'])} |")
    teacher_text = _text(teacher_score["eval_episode_return"])
    print(f"| teacher alone | | | {teacher_text} | {_text(teacher_score['eval_success_rate'])} |")
    print(f"\nwrote {out / 'metrics.csv'}")
    if args.backend == "ray":
        import ray

        ray.shutdown()
    return rows


def _text(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}"
