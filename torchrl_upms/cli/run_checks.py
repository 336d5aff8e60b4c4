"""A recipe's ``--out``, checked before any work: no run is overwritten, nested or mixed.

:func:`check_run_folders` runs after a recipe's other flag checks, once its runs are known
(``OUT/checkpoints/<algorithm>-seed<seed>/``: :func:`~torchrl_upms.trainers.run_files.run_folder`),
and exits (``parser.error``: exit 2, nothing written) where

- ``--out`` is empty, a file, a run's folder or inside one (the new runs would nest in it);
- a run's folder already holds a run, unless ``--resume`` continues it or ``--replace`` says
  it is to be removed whole (record, checkpoint and all: nothing of the old run is mixed
  with the new one) and trained anew; both flags at once are refused;
- ``--resume`` changes the protocol the run was made with: the run's new spec is compared with
  its ``config.json`` as the trainer compares them
  (:func:`~torchrl_upms.run_spec.protocol_differences`; how the run is shown, how long it goes
  on and where its envs run may change), here before any env is made; each changed field is
  named with the run's value and the new one.

Examples:
    >>> import argparse, tempfile
    >>> from pathlib import Path
    >>> from torchrl_upms.config import TrainerConfig
    >>> from torchrl_upms.run_spec import AlgorithmSpec, RunSpec
    >>> parser = argparse.ArgumentParser(prog="train")
    >>> _ = parser.add_argument("--out")
    >>> add_run_flags(parser)
    >>> out = Path(tempfile.mkdtemp())
    >>> (out / "checkpoints" / "upms-seed0").mkdir(parents=True)
    >>> _ = (out / "checkpoints" / "upms-seed0" / "metrics.csv").write_text("episode\\n0\\n")
    >>> def run(name):
    ...     folder = str(out / "checkpoints" / f"{name}-seed0")
    ...     return RunSpec(AlgorithmSpec(name), trainer=TrainerConfig(checkpoint_dir=folder))
    >>> check_run_folders(parser, parser.parse_args(["--out", str(out)]), [run("dagger")])
    >>> check_run_folders(parser, parser.parse_args(["--out", str(out)]), [run("upms")])
    Traceback (most recent call last):
    ...
    SystemExit: 2
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from pathlib import Path

from torchrl_upms.run_spec import RunSpec, protocol_differences
from torchrl_upms.trainers.run_files import CONFIG_FILE, read_run_config, run_folder_above


def add_run_flags(parser: argparse.ArgumentParser) -> None:
    """``--replace``: a run folder that already holds the run is removed whole first."""
    parser.add_argument(
        "--replace",
        action="store_true",
        help="remove a run folder that already holds the run (its record, checkpoint and "
        "learner too) and train it anew",
    )


def check_resume(parser: argparse.ArgumentParser, spec: RunSpec, run_dir: Path) -> None:
    """``parser.error`` where the run ``spec`` changes the protocol of the run in ``run_dir``
    (its ``config.json``), each changed field named."""
    if not (run_dir / CONFIG_FILE).is_file():
        return  # a run stopped before it started: nothing to compare
    try:
        changed = protocol_differences(read_run_config(run_dir), spec.to_json())
    except (ValueError, TypeError, AttributeError) as err:
        parser.error(f"--resume: {run_dir / CONFIG_FILE} is not a run's config.json: {err}")
    if changed:
        parser.error(
            f"--resume: {'; '.join(changed)} ({run_dir / CONFIG_FILE}): a resumed run keeps the "
            "protocol it was made with (or train it anew with --replace)"
        )


def check_run_folders(
    parser: argparse.ArgumentParser, args: argparse.Namespace, specs: Iterable[RunSpec]
) -> None:
    """Exits (``parser.error``) on an ``--out`` that would overwrite, nest or mix runs (see
    the module's description); ``args`` has ``out``, ``replace`` and optionally ``resume``,
    ``specs`` are the runs (each trained in its ``trainer.checkpoint_dir``)."""
    if not str(args.out).strip():
        parser.error("--out must name a folder, got ''")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} is a file, not a folder")
    above = run_folder_above(out)
    if above is not None:
        where = "is" if above.resolve() == out.resolve() else "lies inside"
        parser.error(
            f"--out {out} {where} the run folder {above} (it holds {CONFIG_FILE}): the runs "
            "would nest in it; give the output folder, the one that holds checkpoints/"
        )
    resume = bool(getattr(args, "resume", False))
    if resume and args.replace:
        parser.error("--resume continues a run and --replace removes it: give one of them")
    for spec in specs:
        run_dir = Path(str(spec.trainer.checkpoint_dir))
        if not run_dir.exists() or (run_dir.is_dir() and not any(run_dir.iterdir())):
            continue
        if not run_dir.is_dir():
            parser.error(f"{run_dir} is a file, not a run folder")
        if resume:
            check_resume(parser, spec, run_dir)
        elif not args.replace:
            parser.error(
                f"{run_dir} already holds the run {spec.name}: pass --resume to continue it, "
                "or --replace to remove it whole and train it anew"
            )
