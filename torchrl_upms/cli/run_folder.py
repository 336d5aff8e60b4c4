"""A training recipe's run folder: ``OUT/checkpoints/<algorithm>-seed<seed>/``.

It holds the run's checkpoint (where the recipe keeps one), its ``config.json`` (written when
the run starts: every setting, the algorithm, the learner, env and evaluation recipes, the
flags, the versions and the commit), and when the run ends its final ``learner.pt`` and its
own ``metrics.csv`` (one row per episode). ``torchrl-upms eval`` and ``inspect`` read it.
:func:`recipe_trainer` builds the trainer of a gym recipe's run (Pendulum, CarRacing, MetaDrive)
from its flags; :func:`train_recipe` builds and runs it.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import EnvBase

from torchrl_upms._utils.locks import FolderLockedError, hold_lock
from torchrl_upms.cli.flags import demonstrations_from_flags, from_flags
from torchrl_upms.config import BackendConfig, TrainerConfig
from torchrl_upms.record.record_checksums import RecordDamagedError
from torchrl_upms.record.reports import write_metrics_csv
from torchrl_upms.trainers.checkpoint import CorruptCheckpointError
from torchrl_upms.trainers.run_files import CONFIG_FILE, RunMismatchError, run_config
from torchrl_upms.trainers.trainer import InteractiveTrainer

RUNS = "checkpoints"  # OUT/checkpoints/<run>/
# A run refused before it starts: exit 2, the message naming the file.


class RunExistsError(FileExistsError):
    """The run folder holds a run, and neither ``--resume`` nor ``--replace`` was given."""


REFUSED = (
    FolderLockedError,
    RunMismatchError,
    RecordDamagedError,
    CorruptCheckpointError,
    RunExistsError,
)


def run_folder(out: str | Path, run: str) -> Path:
    """The folder of the run named ``run`` (``<algorithm>-seed<seed>``) under ``out``."""
    return Path(out) / RUNS / run


def recipe_trainer(
    env: Any,
    teacher: Any,
    learner: Any,
    algorithm: str,
    args: argparse.Namespace,
    *,
    teaching: Any,
    run_dir: Path,
    out: str | Path,
    prog: str | None = None,
    ray_options: Mapping[str, Any] | None = None,
    progress: bool = False,
    explorer: str = "gaussian",
) -> InteractiveTrainer:
    """The trainer of a gym recipe's run, from the recipe's flags.

    Adam at ``--lr`` on the learner, the ``explorer`` (Gaussian by default; a discrete
    action's: ``"sampled"``), the teaching session's backend (a
    person's or a simulated person's session runs in this process) or else the
    :class:`~torchrl_upms.config.BackendConfig` flags (``ray_options``: the local cluster's),
    the :class:`~torchrl_upms.config.TrainerConfig` flags with the checkpoint and the episode
    record in ``run_dir`` and the logs in ``OUT/logs``, and the ``--demos`` rows.

    Args:
        env: the env, or a factory the trainer (or each worker) makes and seeds with ``--seed``.
        teacher: the teacher.
        learner: the learner (its parameters: the optimizer's).
        algorithm: the algorithm's name.
        args: the parsed flags (``lr``, the config flags, the backend flags, ``demos``).
        teaching: the recipe's :class:`~torchrl_upms.cli.teaching.Teaching`.
        run_dir: the run's folder (:func:`run_folder`).
        out: the output folder.
        prog: the program's name in a ``--demos`` error.
        ray_options: the Ray backend's options (None: none).
        progress: whether the trainer shows a progress bar.
        explorer: the explorer's name (:data:`~torchrl_upms.modules.explorers.EXPLORERS`).

    Examples:
        >>> import argparse, tempfile
        >>> from torchrl_upms.cli.flags import add_demonstration_flags, add_flags
        >>> from torchrl_upms.cli.teaching import Teaching, add_teacher_flags
        >>> from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> parser = argparse.ArgumentParser()
        >>> _ = parser.add_argument("--lr", type=float, default=1e-3)
        >>> add_flags(parser, TrainerConfig, skip=("checkpoint_dir", "log_dir"))
        >>> add_flags(parser, BackendConfig)
        >>> add_teacher_flags(parser)
        >>> add_demonstration_flags(parser)
        >>> args = parser.parse_args(["--episodes", "1", "--horizon", "8"])
        >>> out = Path(tempfile.mkdtemp())
        >>> learner = make_state_learner(obs_dim=3, action_dim=1, hidden=(8,))
        >>> run_dir = run_folder(out, "upms-seed0")
        >>> trainer = recipe_trainer(
        ...     make_pendulum_env, make_pendulum_teacher(sticky=True), learner, "upms", args,
        ...     teaching=Teaching(args, out), run_dir=run_dir, out=out,
        ... )
        >>> trainer.algorithm.name, trainer.config.checkpoint_dir == str(run_dir)
        ('upms', True)
        >>> type(trainer.optimizer).__name__, trainer.optimizer.param_groups[0]["lr"]
        ('Adam', 0.001)
        >>> trainer.close()
    """
    return InteractiveTrainer(
        env,
        teacher,
        learner,
        algorithm,
        optimizer=torch.optim.Adam(learner.parameters(), lr=args.lr),
        explorer=explorer,
        backend=teaching.backend() or from_flags(BackendConfig, args, options=ray_options),
        config=from_flags(
            TrainerConfig,
            args,
            checkpoint_dir=str(run_dir),  # the checkpoint and the episode record
            log_dir=str(Path(out) / "logs"),
            progress=progress,
        ),
        demonstrations=demonstrations_from_flags(args, learner, env, prog),
    )


def start_run(
    run_dir: Path,
    trainer: Any,
    args: argparse.Namespace,
    *,
    learner: Mapping[str, Any],
    env: Mapping[str, Any],
    evaluation: Mapping[str, Any],
) -> Path:
    """Gives the trainer the run's ``config.json`` settings (its own, the recipes, the flags):
    :meth:`~torchrl_upms.trainers.trainer.InteractiveTrainer.train` writes them once a resume
    is checked; the file's path."""
    trainer.run_settings = run_config(
        algorithm=trainer.algorithm,
        config=trainer.config,
        backend=trainer.backend,
        learner=learner,
        env=env,
        evaluation=evaluation,
        flags=vars(args),
        command=[Path(sys.argv[0]).name, *sys.argv[1:]],
    )
    return Path(run_dir) / CONFIG_FILE


def train_run(
    run_dir: Path,
    trainer: Any,
    teaching: Any,
    args: argparse.Namespace,
    *,
    learner: Mapping[str, Any],
    env: Mapping[str, Any],
    evaluation: Mapping[str, Any],
    resume: bool = False,
    made: Sequence[EnvBase] = (),
) -> list[dict]:
    """Runs ``trainer`` as a recipe does: under the run folder's lock, the old run removed whole
    first with ``--replace``, ``config.json``'s settings given (:func:`start_run`), the
    teaching session attached (a person's ESC stops the run; training shows in the view), the
    trainer, the session and the envs ``made`` for this run (instances the trainer does not
    close) closed whatever happens; the run's rows. A run refused before it starts (another
    writer holds the folder; a resumed checkpoint or record of another run, or damaged) exits
    with status 2, the file named, the folder as it was."""
    try:
        with hold_lock(run_dir, f"The run folder {run_dir}"):
            if getattr(args, "replace", False) and run_dir.is_dir():
                shutil.rmtree(run_dir)  # the old run whole: nothing of it mixes with this one
            elif not resume and run_dir.is_dir() and any(run_dir.iterdir()):
                raise RunExistsError(  # written by another command since the flags' check
                    f"{run_dir} already holds a run: pass --resume to continue it, or "
                    "--replace to remove it whole and train it anew"
                )
            start_run(run_dir, trainer, args, learner=learner, env=env, evaluation=evaluation)
            teaching.attach(trainer)
            return trainer.train(resume=resume)
    except REFUSED as err:
        print(f"{Path(sys.argv[0]).name}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    finally:
        trainer.close()
        teaching.finish_run()
        for instance in made:
            if not instance.is_closed:
                instance.close()


def train_recipe(
    env: Any,
    teacher: Any,
    learner: Any,
    algorithm: str,
    args: argparse.Namespace,
    *,
    teaching: Any,
    run_dir: Path,
    out: str | Path,
    learner_spec: Mapping[str, Any],
    env_spec: Mapping[str, Any],
    evaluation: Mapping[str, Any],
    prog: str | None = None,
    ray_options: Mapping[str, Any] | None = None,
    progress: bool = False,
    explorer: str = "gaussian",
) -> tuple[InteractiveTrainer, list[dict]]:
    """One run of a gym recipe: its trainer (:func:`recipe_trainer`) run by :func:`train_run`.

    An env passed as an instance (the one a teaching session made for a person's view and
    pace) is closed when the run ends, whatever happens: the next run makes its own, and some
    simulators allow one engine a process. A factory's envs are the trainer's to close.

    Args:
        env: the env instance, or a factory the trainer (or each worker) makes.
        teacher: the teacher.
        learner: the learner.
        algorithm: the algorithm's name.
        args: the parsed flags (:func:`recipe_trainer`'s).
        teaching: the recipe's :class:`~torchrl_upms.cli.teaching.Teaching`.
        run_dir: the run's folder (:func:`run_folder`).
        out: the output folder.
        learner_spec: the learner's recipe (``config.json``).
        env_spec: the env's recipe (``config.json``).
        evaluation: how the run's learner is scored (``config.json``).
        prog: the program's name in a ``--demos`` error.
        ray_options: the Ray backend's options (None: none).
        progress: whether the trainer shows a progress bar.
        explorer: the explorer's name.

    Returns:
        The trainer (closed; its learner trained) and the run's rows, one per episode.
    """
    trainer = recipe_trainer(
        env,
        teacher,
        learner,
        algorithm,
        args,
        teaching=teaching,
        run_dir=run_dir,
        out=out,
        prog=prog,
        ray_options=ray_options,
        progress=progress,
        explorer=explorer,
    )
    rows = train_run(
        run_dir,
        trainer,
        teaching,
        args,
        learner=learner_spec,
        env=env_spec,
        evaluation=evaluation,
        made=[env] if isinstance(env, EnvBase) else [],
    )
    return trainer, rows


def finish_run(run_dir: Path, rows: list[dict]) -> None:
    """Writes the run's ``metrics.csv`` (the trainer wrote its final ``learner.pt``)."""
    write_metrics_csv(rows, run_dir / "metrics.csv")
