"""``export(run_dir, out, format=...)``: a run's episode record in a format the field reads.

``"lerobot"``: a LeRobotDataset v3.0 directory (:mod:`torchrl_upms.data.export_lerobot`);
``"minari"``: a Minari dataset (:mod:`torchrl_upms.data.export_minari`). Both need the
``data`` extra (``pyarrow``, ``datasets``, ``minari[hdf5]``, ``huggingface_hub``).

Examples:
    >>> export("no-such-run", "out", format="csv")
    Traceback (most recent call last):
    ...
    ValueError: Unknown export format 'csv'; the formats are ('lerobot', 'minari').
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torchrl_upms.data.record import load_record
from torchrl_upms.data.run_check import check_run
from torchrl_upms.data.target import exporting
from torchrl_upms.trainers.run_files import RUN_ID

FORMATS = ("lerobot", "minari")


def export(
    run_dir: str | Path,
    out: str | Path,
    format: str = "lerobot",
    overwrite: bool = False,
    **options: Any,
) -> Path:
    """Exports the episode record of ``run_dir`` (a run's checkpoint directory, or its
    ``record`` directory) to ``out``; returns ``out``.

    Args:
        run_dir: where the run wrote its checkpoints (``<checkpoint_dir>``).
        out: the target directory: LeRobot's dataset root; for Minari a datasets root (set
            ``MINARI_DATASETS_PATH`` to it for loading) holding the dataset
            ``options["dataset_id"]`` (default ``"torchrl_upms/<algorithm>/seed<seed>-v0"``;
            see :mod:`torchrl_upms.data.export_minari`).
        format: ``"lerobot"`` or ``"minari"``.
        overwrite: replace a non-empty ``out`` (refused otherwise).
        **options: the format's own: ``fps`` and ``task`` for LeRobot, ``dataset_id`` for
            Minari.

    Written beside ``out`` and renamed into place at the end: a failed or killed export
    leaves ``out`` as it was. Before anything is written the record is checked: its
    checksums, and in a run's folder its run id and its counts against the run's own
    (:mod:`~torchrl_upms.data.run_check`); ``out`` may be neither the run, nor inside it, nor
    hold it, and ``overwrite`` replaces only a previous export (:mod:`~torchrl_upms.data.target`).

    Raises:
        ValueError: an unknown format; a damaged record, or another run's (the file named,
            :class:`~torchrl_upms.trainers.run_files.RunMismatchError`); ``out`` is or
            holds the source, or lies inside it.
        FileNotFoundError: no record at ``run_dir`` (the missing file named).
        FileExistsError: ``out`` is not empty and ``overwrite`` is False, or is not a
            previous export.
        FolderLockedError: another export to ``out`` is being written.
    """
    if format not in FORMATS:
        raise ValueError(f"Unknown export format {format!r}; the formats are {FORMATS}.")
    record = load_record(run_dir)  # every committed row against its checksum
    check_run(record)  # the run's record: its id, and its counts, episode by episode
    source = record.path.parent if record.path.name == "record" else record.path
    out = Path(out)
    marker = {"format": format, RUN_ID: record.meta.get(RUN_ID), "frames": len(record)}
    with exporting(out, overwrite=overwrite, source=source, marker=marker) as tmp:
        if format == "lerobot":
            from torchrl_upms.data.export_lerobot import write_lerobot

            written = write_lerobot(record, tmp, **options)
        else:
            from torchrl_upms.data.export_minari import write_minari

            written = write_minari(record, tmp, **options)
        if written != len(record):  # before the dataset is published
            raise RuntimeError(
                f"The {format} export of {record.path} wrote {written} frames, the record "
                f"holds {len(record)}: not published."
            )
    return out
