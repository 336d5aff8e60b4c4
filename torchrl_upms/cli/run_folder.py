"""A training recipe's run folder: ``OUT/checkpoints/<algorithm>-seed<seed>/``.

It holds the run's checkpoint, its ``config.json`` (written once, when the run starts: the run
spec, the flags, the versions and the commit), and when the run ends its final ``learner.pt``
and its own ``metrics.csv`` (one row per episode). ``torchrl-upms eval`` and ``inspect`` read
it. :func:`train_run` runs a built trainer there.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any

from torchrl_upms._utils.locks import FolderLockedError, hold_lock
from torchrl_upms.record.record_checksums import RecordDamagedError
from torchrl_upms.record.reports import write_metrics_csv
from torchrl_upms.trainers.checkpoint import CorruptCheckpointError
from torchrl_upms.trainers.run_files import RunMismatchError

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


def train_run(
    run_dir: Path, built: Any, teaching: Any, *, replace: bool = False, resume: bool = False
) -> list[dict]:
    """Runs a built trainer (:func:`~torchrl_upms.data.run_builder.build_trainer`) as a recipe
    does: under the run folder's lock, the old run removed whole first with ``replace``, the
    teaching session attached (a person's ESC stops the run; training shows in the view), the
    trainer, the session and the envs made for the run closed whatever happens; the run's
    rows. A run refused before it starts (another writer holds the folder; a resumed checkpoint
    or record of another run, or damaged) exits with status 2, the file named, the folder as it
    was."""
    try:
        with hold_lock(run_dir, f"The run folder {run_dir}"):
            if replace and run_dir.is_dir():
                shutil.rmtree(run_dir)  # the old run whole: nothing of it mixes with this one
            elif not resume and run_dir.is_dir() and any(run_dir.iterdir()):
                raise RunExistsError(  # written by another command since the flags' check
                    f"{run_dir} already holds a run: pass --resume to continue it, or "
                    "--replace to remove it whole and train it anew"
                )
            teaching.attach(built.trainer)
            return built.trainer.train(resume=resume)
    except REFUSED as err:
        print(f"{Path(sys.argv[0]).name}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    finally:
        built.close()
        teaching.finish_run()


def finish_run(run_dir: Path, rows: list[dict]) -> None:
    """Writes the run's ``metrics.csv`` (the trainer wrote its final ``learner.pt``)."""
    write_metrics_csv(rows, run_dir / "metrics.csv")
