"""A recipe's ``--out``, checked before any work: no run is overwritten, nested or mixed.

:func:`check_run_folders` runs after a recipe's other flag checks, once its runs are known
(``OUT/checkpoints/<algorithm>-seed<seed>/``, :mod:`~torchrl_upms.cli.run_folder`), and exits
(``parser.error``: exit 2, nothing written) where

- ``--out`` is empty, a file, a run's folder or inside one (the new runs would nest in it);
- a run's folder already holds a run, unless ``--resume`` continues it or ``--replace`` says
  it is to be removed whole (record, checkpoint and all: nothing of the old run is mixed
  with the new one) and trained anew; both flags at once are refused;
- ``--resume`` changes a protocol setting the run was made with (its ``config.json``'s
  ``flags``): the flag, the run's value and the new one are named. How the run is shown or
  how long it goes on (:data:`NOT_PROTOCOL`: ``--episodes`` among them) may change.

Examples:
    >>> import argparse, tempfile
    >>> from pathlib import Path
    >>> parser = argparse.ArgumentParser(prog="train")
    >>> _ = parser.add_argument("--out")
    >>> add_run_flags(parser)
    >>> out = Path(tempfile.mkdtemp())
    >>> (out / "checkpoints" / "upms-seed0").mkdir(parents=True)
    >>> _ = (out / "checkpoints" / "upms-seed0" / "metrics.csv").write_text("episode\\n0\\n")
    >>> check_run_folders(parser, parser.parse_args(["--out", str(out)]), ["dagger"], [0])
    >>> check_run_folders(parser, parser.parse_args(["--out", str(out)]), ["upms"], [0])
    Traceback (most recent call last):
    ...
    SystemExit: 2
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from torchrl_upms.cli.run_folder import run_folder
from torchrl_upms.trainers.run_files import CONFIG_FILE

# The flags a resumed run may change: how it is shown, where and how fast it runs, how long
# it goes on; and those that pick the runs (each run folder is one algorithm and seed).
NOT_PROTOCOL = frozenset(
    {
        "resume",
        "replace",
        "out",
        "episodes",
        "threads",
        "verbose",
        "progress",
        "video",
        "algorithm",
        "algorithms",
        "seed",
        "seeds",
        "screenshot",
        "no_view",
    }
)


def add_run_flags(parser: argparse.ArgumentParser) -> None:
    """``--replace``: a run folder that already holds the run is removed whole first."""
    parser.add_argument(
        "--replace",
        action="store_true",
        help="remove a run folder that already holds the run (its record, checkpoint and "
        "learner too) and train it anew",
    )


def _json(value: Any) -> Any:
    return json.loads(json.dumps(value, default=repr))  # as config.json holds it


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_resume_flags(
    parser: argparse.ArgumentParser, args: argparse.Namespace, run_dir: Path
) -> None:
    """``parser.error`` where ``args`` changes a protocol flag of the run in ``run_dir``."""
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        return  # a run stopped before it started: nothing to compare
    try:
        saved = json.loads(path.read_text()).get("flags") or {}
    except (ValueError, AttributeError) as err:
        parser.error(f"--resume: {path} is not a run's config.json: {err}")
    for name, value in sorted(vars(args).items()):
        if name in NOT_PROTOCOL or name not in saved:
            continue
        if _json(value) != saved[name]:
            parser.error(
                f"--resume: {_flag(name)} {_json(value)!r} differs from the run's "
                f"{saved[name]!r} ({path}); a resumed run keeps the protocol it was made with "
                "(or train it anew with --replace)"
            )


def is_run_folder(folder: Path) -> bool:
    """Whether ``folder`` holds a run's ``config.json`` (its algorithm and trainer settings)."""
    try:
        settings = json.loads((folder / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(settings, dict) and {"algorithm", "trainer"} <= settings.keys()


def _run_folder_above(out: Path) -> Path | None:
    for folder in (out, *out.resolve().parents):
        if is_run_folder(folder):
            return folder
    return None


def check_run_folders(
    parser: argparse.ArgumentParser,
    args: argparse.Namespace,
    algorithms: Iterable[str],
    seeds: Iterable[int],
) -> None:
    """Exits (``parser.error``) on an ``--out`` that would overwrite, nest or mix runs (see
    the module's description); ``args`` has ``out``, ``replace`` and optionally ``resume``."""
    if not str(args.out).strip():
        parser.error("--out must name a folder, got ''")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} is a file, not a folder")
    above = _run_folder_above(out)
    if above is not None:
        where = "is" if above.resolve() == out.resolve() else "lies inside"
        parser.error(
            f"--out {out} {where} the run folder {above} (it holds {CONFIG_FILE}): the runs "
            "would nest in it; give the output folder, the one that holds checkpoints/"
        )
    resume = bool(getattr(args, "resume", False))
    if resume and args.replace:
        parser.error("--resume continues a run and --replace removes it: give one of them")
    for name in algorithms:
        for seed in seeds:
            run_dir = run_folder(out, f"{name}-seed{seed}")
            if not run_dir.exists() or (run_dir.is_dir() and not any(run_dir.iterdir())):
                continue
            if not run_dir.is_dir():
                parser.error(f"{run_dir} is a file, not a run folder")
            if resume:
                check_resume_flags(parser, args, run_dir)
            elif not args.replace:
                parser.error(
                    f"{run_dir} already holds the run {name}-seed{seed}: pass --resume to "
                    "continue it, or --replace to remove it whole and train it anew"
                )
