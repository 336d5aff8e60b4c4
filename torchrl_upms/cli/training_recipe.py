"""A training recipe: a function from its flags to a run spec per (algorithm, seed), the one
runner every recipe shares, and the summary the recipe prints.

A :class:`TrainingRecipe` says what is particular to an env: its own flags and their checks,
:meth:`~TrainingRecipe.spec` (the :class:`~torchrl_upms.run_spec.RunSpec` of one run,
the parts every recipe shares from :meth:`~TrainingRecipe.common`), how a learner is scored
once its run ends and the lines it prints. :func:`main` parses the flags (the shared ones: the
algorithms, ``--out``, the :class:`~torchrl_upms.config.TrainerConfig` and
:class:`~torchrl_upms.config.BackendConfig` fields, who teaches, ``--demos``, ``--replace``),
checks every value and combination (exit 2, the flag named, nothing written), then runs each
spec: built by :func:`~torchrl_upms.data.run_builder.build_trainer`, trained in its run folder
``OUT/checkpoints/<algorithm>-seed<seed>/``
(:meth:`~torchrl_upms.data.run_builder.BuiltRun.train_in_folder`; a run refused before it
starts exits 2, the file named), scored, its ``metrics.csv`` written; then the recipe's summary
and ``OUT/metrics.csv``.

Examples:
    >>> from torchrl_upms.cli.recipes.pendulum import RECIPE
    >>> parser = make_parser(RECIPE, "train pendulum", None)
    >>> args = parser.parse_args(["--episodes", "2", "--algorithm", "dagger"])
    >>> spec = RECIPE.spec(args, "dagger", 0, Path("runs/pendulum"))
    >>> spec.name, spec.trainer.episodes, spec.optimizer.name, spec.env.kwargs["num_envs"]
    ('dagger-seed0', 2, 'adam', 4)
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path
from typing import Any

import torch

from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.cli.flag_types import ALGORITHMS, POSITIVE_FLOAT
from torchrl_upms.cli.flags import (
    add_flags,
    algorithms_flag,
    check_demonstration_flags,
    command_parser,
    from_flags,
    torchrl_messages,
)
from torchrl_upms.cli.run_checks import check_run_folders
from torchrl_upms.cli.teacher_flags import add_recipe_flags, check_teacher_flags, teacher_spec
from torchrl_upms.config import BackendConfig, TrainerConfig
from torchrl_upms.human.teaching import Teaching
from torchrl_upms.record.reports import Column, totals_table, write_metrics_csv
from torchrl_upms.run_spec import (
    AlgorithmSpec,
    DemonstrationsSpec,
    OptimizerSpec,
    Recipe,
    RunSpec,
)
from torchrl_upms.trainers.run_files import run_folder


class TrainingRecipe:
    """What a recipe adds to the shared runner (the module's docstring); a subclass sets the
    attributes and overrides :meth:`spec` and, where it has them, the other hooks.

    Attributes:
        name: the recipe's name (``torchrl-upms train NAME``; ``--out`` is ``runs/NAME``).
        doc: its ``--help`` text (its module's docstring).
        defaults: the protocol's defaults (flag values, e.g. ``{"horizon": 200}``).
        backend_flags: whether it takes ``--backend`` and ``--num-collectors``.
        progress: whether it shows a progress bar (``--no-progress``).
        lr: its ``--lr`` default (Adam's learning rate); None: no flag, the paper's AdaGrad.
        out: its ``--out`` default (None: ``runs/NAME``).
        explorers: the env's own explorers beside the generic ones
            (:func:`~torchrl_upms.modules.explorers.make_explorer`'s ``registry``).
        columns: its summary table's columns after the algorithm's.
    """

    name = ""
    doc = ""
    defaults: dict[str, Any] = {}
    backend_flags = True
    progress = False
    lr: float | None = 1e-3
    out: str | None = None
    explorers: dict | None = None  # an env's own explorers, by name (the lane's)
    columns: tuple[Column, ...] = ()

    # ------------------------------------------------------------------ flags
    def add_flags(self, parser: argparse.ArgumentParser) -> None:
        """The recipe's own flags (before the shared ones)."""

    def check(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
        """The recipe's checks of its flags (``parser.error``), after the shared ones."""
        check_teacher_flags(parser, args)

    def seeds(self, args: argparse.Namespace) -> list[int]:
        """The seeds of the runs (one: ``--seed``)."""
        return [args.seed]

    # ------------------------------------------------------------------ specs
    def spec(self, args: argparse.Namespace, algorithm: str, seed: int, out: Path) -> RunSpec:
        """The spec of the run of ``algorithm`` with ``seed``."""
        raise NotImplementedError

    def common(
        self,
        args: argparse.Namespace,
        algorithm: str,
        seed: int,
        out: Path,
        **parts: Any,
    ) -> RunSpec:
        """A spec with the parts every recipe reads from the shared flags (the protocol with
        the run's folder and ``OUT/logs``, the backend, Adam at ``--lr``, the demonstrations)
        and the recipe's ``parts`` (``env``, ``learner``, ``teacher``, ...)."""
        config = from_flags(
            TrainerConfig,
            args,
            seed=seed,
            checkpoint_dir=str(run_folder(out, f"{algorithm}-seed{seed}")),
            log_dir=str(out / "logs"),
            progress=bool(getattr(args, "progress", False)),
        )
        if parts["teacher"].kind == "human":  # one env step a batch: ESC ends it there
            backend = BackendConfig(max_frames_per_batch=1)
        elif self.backend_flags:
            backend = from_flags(BackendConfig, args, options=self.ray_options)
        else:
            backend = BackendConfig()
        demos = None
        if args.demos is not None:
            demos = DemonstrationsSpec(args.demos, args.demos_label, args.demos_episodes)
        optimizer = OptimizerSpec("adam", args.lr) if self.lr is not None else OptimizerSpec()
        return RunSpec(
            algorithm=AlgorithmSpec(algorithm),
            trainer=config,
            backend=backend,
            optimizer=optimizer,
            demonstrations=demos,
            **parts,
        )

    def teacher(self, args: argparse.Namespace, script: Recipe, **person: Any):
        """The spec's teacher from the ``--teacher`` flags
        (:func:`~torchrl_upms.cli.teacher_flags.teacher_spec`)."""
        return teacher_spec(args, script, **person)

    # ------------------------------------------------------------------ the runs
    ray_options: dict | None = None

    def begin(self, args: argparse.Namespace, out: Path) -> None:
        """Before the runs (e.g. the teacher alone scored); starts a local Ray cluster for
        ``--backend ray``."""
        if getattr(args, "backend", "direct") == "ray":
            from torchrl_upms.collectors.local_ray import start_local_ray

            self.ray_options = start_local_ray(args.num_collectors)  # loopback, a CPU an actor

    def make_teaching(self, args: argparse.Namespace, out: Path) -> Teaching:
        """The teaching session of every run (one device and window for all of them)."""
        return Teaching(out)

    def started(self, args: argparse.Namespace, built: Any) -> None:
        """A run's trainer is built, before it trains (e.g. a per-episode table's hook)."""

    def score(self, args: argparse.Namespace, spec: RunSpec, learner: Any) -> dict[str, Any]:
        """The learner alone once its run ends (added to the run's last row)."""
        return {}

    def totals(self, args: argparse.Namespace, rows: list[dict], scores: dict) -> dict:
        """A run's numbers for its line and its row of the summary: the expert queries, the
        steps the teacher executed, the frames, the safety violations and the scores."""
        return {
            "queries": sum(r["interventions"] for r in rows),
            "teacher_steps": sum(r["teacher_steps"] for r in rows),
            "frames": sum(r["frames"] for r in rows),
            "violations": sum(r["safety_violations"] or 0 for r in rows),
            **scores,
        }

    def line(self, args: argparse.Namespace, name: str, totals: dict) -> str | None:
        """The line printed once a run is scored (None: none)."""
        return None

    def report(self, args: argparse.Namespace, built: Any, rows: list[dict], scores) -> None:
        """One run, once it is scored: its totals kept for the summary, its line printed."""
        name = built.spec.algorithm.name
        totals = self.totals(args, rows, scores)
        self.summary = [*getattr(self, "summary", []), (name, totals)]
        line = self.line(args, name, totals)
        if line is not None:
            print(line)

    def caption(self, args: argparse.Namespace, seconds: float) -> str:
        """The summary's first line (the protocol, the evaluation, the time)."""
        return f"{self.name}; {seconds:.0f} s"

    def extra_rows(self, args: argparse.Namespace) -> list[tuple[str, dict]]:
        """Rows after the runs' (e.g. the teacher alone), each a name and its totals."""
        return []

    def written(self, out: Path) -> str:
        """What the recipe wrote, for the last line."""
        return str(out / "metrics.csv")

    def finish(self, args: argparse.Namespace, out: Path, rows: list[dict], seconds: float):
        """After every run: ``OUT/metrics.csv`` and the summary table (:attr:`columns`)."""
        write_metrics_csv(rows, out / "metrics.csv")
        print(f"\n{self.caption(args, seconds)}\n")
        runs = [*getattr(self, "summary", []), *self.extra_rows(args)]
        print(totals_table(self.columns, runs))
        print(f"\nwrote {self.written(out)}")

    def end(self, args: argparse.Namespace) -> None:
        """Last of all: the local Ray cluster stopped."""
        if self.ray_options is not None:
            import ray

            ray.shutdown()
            self.ray_options = None


def make_parser(
    recipe: TrainingRecipe, prog: str | None, defaults: dict | None
) -> argparse.ArgumentParser:
    """The recipe's parser: the algorithms, its own flags, ``--lr``, ``--out``, the shared
    config flags, who teaches, the demonstrations and the output's (``defaults``: flag values
    that replace the recipe's, e.g. a human teacher's)."""
    parser = command_parser(prog, recipe.doc)
    from torchrl_upms.trainers.algorithms import algorithm_names

    parser.add_argument(
        "--algorithm",
        default="upms",
        type=ALGORITHMS,
        help=f"one of {algorithm_names()}, a comma-separated list, or 'all'",
    )
    recipe.add_flags(parser)
    if recipe.lr is not None:
        parser.add_argument(
            "--lr", type=POSITIVE_FLOAT, default=recipe.lr, help="Adam's learning rate"
        )
    out = recipe.out or f"runs/{recipe.name.replace('-', '_')}"
    parser.add_argument("--out", default=out, help="the output folder")
    add_flags(parser, TrainerConfig, skip=("checkpoint_dir", "log_dir"))  # the shared flags
    if recipe.backend_flags:
        add_flags(parser, BackendConfig)
    else:  # the envs run here (or in their own processes): this process steps them
        parser.set_defaults(**vars(BackendConfig()))
    parser.set_defaults(**recipe.defaults)
    add_recipe_flags(parser, defaults, progress=recipe.progress)  # --teacher, --demos, output
    return parser


def parse_args(
    recipe: TrainingRecipe,
    argv: list[str] | None = None,
    *,
    prog: str | None = None,
    defaults: dict | None = None,
) -> argparse.Namespace:
    """The recipe's flags (``argv``: default ``sys.argv[1:]``), every value and combination
    checked (exit 2, the flag named) before any work, the last check every run's spec made from
    them (its nodes' checks, the constructors' and configs'); ``args.algorithms`` the runs'
    rules."""
    parser = make_parser(recipe, prog, defaults)
    args = parser.parse_args(argv)
    check_demonstration_flags(parser, args)
    recipe.check(parser, args)
    args.algorithms = algorithms_flag(parser, args.algorithm)  # unknown or empty: exit 2
    specs = []
    for name in args.algorithms:
        for seed in recipe.seeds(args):
            try:
                specs.append(recipe.spec(args, name, seed, Path(args.out)))
            except (TypeError, ValueError) as err:  # a combination the spec refuses
                parser.error(f"the run {name}-seed{seed}: {err}")
    check_run_folders(parser, args, specs)  # none overwritten, nested, mixed or changed
    return args


def main(
    recipe: TrainingRecipe,
    argv: list[str] | None = None,
    *,
    prog: str | None = None,
    defaults: dict | None = None,
) -> list[dict]:
    """The recipe (``argv``: default ``sys.argv[1:]``): every flag checked
    (:func:`parse_args`), then every run; the rows of all of them."""
    recipe = copy.copy(recipe)  # this command's state (begin() sets it) on its own copy
    args = parse_args(recipe, argv, prog=prog, defaults=defaults)
    with torchrl_messages(args.verbose):
        return run(recipe, args, prog)


def run(recipe: TrainingRecipe, args: argparse.Namespace, prog: str | None) -> list[dict]:
    """Every (algorithm, seed) run of the parsed flags, then the summary; the rows."""
    from torchrl_upms.data.run_builder import REFUSED, build_trainer
    from torchrl_upms.trainers.demonstration_checks import DemonstrationsError

    keep_freed_memory()  # reuse freed activations (no page faults per step)
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    recipe.begin(args, out)
    teaching = recipe.make_teaching(args, out)
    command = [Path(sys.argv[0]).name, *sys.argv[1:]]
    rows: list[dict] = []
    started = time.time()
    for name in args.algorithms:
        for seed in recipe.seeds(args):
            spec = recipe.spec(args, name, seed, out)
            try:
                built = build_trainer(
                    spec,
                    teaching=teaching,
                    explorers=recipe.explorers,
                    flags=vars(args),
                    command=command,
                )
            except DemonstrationsError as err:  # the source does not fit: one line, exit 2
                where = prog or Path(sys.argv[0]).name
                sys.stderr.write(f"{where}: error: --demos {args.demos}: {err}\n")
                raise SystemExit(2) from None
            recipe.started(args, built)
            replace = bool(getattr(args, "replace", False))
            resume = bool(getattr(args, "resume", False))
            try:
                run_rows = built.train_in_folder(teaching, replace=replace, resume=resume)
            except REFUSED as err:  # refused before it started, the folder as it was
                print(f"{Path(sys.argv[0]).name}: error: {err}", file=sys.stderr)
                raise SystemExit(2) from None
            scores = recipe.score(args, spec, built.trainer.learner)
            run_rows[-1].update(scores)
            # the run's rows (learner.pt: the trainer's)
            write_metrics_csv(run_rows, Path(str(spec.trainer.checkpoint_dir)) / "metrics.csv")
            rows += run_rows
            recipe.report(args, built, run_rows, scores)
            if teaching.stopped:  # ESC: this run is saved; the next ones are not started
                break
        if teaching.stopped:
            break
    teaching.close()
    recipe.finish(args, out, rows, time.time() - started)
    recipe.end(args)
    return rows


def entry_points(recipe: TrainingRecipe):
    """A recipe module's ``make_parser(prog, defaults)`` (the command caches it) and
    ``main(argv, *, prog, defaults)``."""

    def recipe_parser(prog: str | None = None, defaults: dict | None = None):
        """The recipe's parser (``defaults``: flag values that replace the recipe's)."""
        return make_parser(recipe, prog, defaults)

    def recipe_main(
        argv: list[str] | None = None, *, prog: str | None = None, defaults: dict | None = None
    ) -> None:
        """The recipe (``argv``: default ``sys.argv[1:]``)."""
        main(recipe, argv, prog=prog, defaults=defaults)

    return recipe_parser, recipe_main
