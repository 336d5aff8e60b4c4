"""``torchrl-upms export``: a run's episode record as a LeRobot v3.0 or a Minari dataset
(:func:`torchrl_upms.data.export`; the ``data`` extra).

    torchrl-upms export --run runs/lane_following/checkpoints/upms-seed0 --out lr --format lerobot
    torchrl-upms export --run RUN --out minari --format minari --dataset-id lane/upms-v0

The target is written beside ``--out`` and renamed into place at the end (a failed export
leaves it as it was); a non-empty ``--out`` is replaced only with ``--overwrite``, and only
when it is a previous export (it carries the export's marker file): never the run, a record or
a folder of runs. An ``--out`` that is the run, lies inside it or holds it is refused; the
record is checked whole first (its checksums, its run id, its counts against the run's).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_upms._utils.locks import FolderLockedError
from torchrl_upms.cli.flag_types import EXISTING_PATH, POSITIVE_FLOAT
from torchrl_upms.cli.flags import command_parser
from torchrl_upms.data import FORMATS, export, load_record
from torchrl_upms.data.export_minari import default_dataset_id
from torchrl_upms.data.record import Record
from torchrl_upms.data.run_check import check_run
from torchrl_upms.data.target import check_target
from torchrl_upms.trainers.checkpoint import CorruptCheckpointError

# The flags of one format only: flag -> (its argument name, the format).
FORMAT_FLAGS = {
    "--fps": ("fps", "lerobot"),
    "--task": ("task", "lerobot"),
    "--dataset-id": ("dataset_id", "minari"),
}


def make_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's parser."""
    parser = command_parser(
        prog, __doc__, "Export a run's episode record (every collected step) as a dataset."
    )
    parser.add_argument(
        "--run",
        required=True,
        type=EXISTING_PATH,
        help="the run's folder (with record/) or its record directory",
    )
    parser.add_argument(
        "--out",
        required=True,
        help="the dataset's directory (LeRobot: the dataset root; Minari: the datasets root, "
        "MINARI_DATASETS_PATH for loading)",
    )
    parser.add_argument("--format", required=True, choices=FORMATS, help="the dataset format")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace a previous export at --out"
    )
    parser.add_argument(
        "--fps",
        type=POSITIVE_FLOAT,
        default=None,
        help="lerobot: the frame rate; None: the record's, else 30",
    )
    parser.add_argument(
        "--task", default=None, help="lerobot: the task string; None: '<algorithm> run'"
    )
    parser.add_argument(
        "--dataset-id",
        default=None,
        help="minari: the dataset id; None: torchrl_upms/<algorithm>/seed<seed>-v0",
    )
    return parser


def parse_args(
    argv: list[str] | None, prog: str | None
) -> tuple[argparse.Namespace, argparse.ArgumentParser]:
    parser = make_parser(prog)
    return parser.parse_args(argv), parser


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict:
    """The format's options from the flags; ``parser.error`` (exit 2, the flag named) for a
    flag of the other format, or an ``--out`` that is a file or not empty without
    ``--overwrite`` (``--fps``: its flag type checks it)."""
    options = {}
    for flag, (name, fmt) in FORMAT_FLAGS.items():
        value = getattr(args, name)
        if value is None:
            continue
        if fmt != args.format:
            parser.error(f"{flag} applies to --format {fmt} only, not {args.format}")
        options[name] = value
    out = Path(args.out)
    if not args.out.strip():
        parser.error("--out must name a directory, got ''")
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} is a file, not a directory")
    if out.is_dir() and any(out.iterdir()) and not args.overwrite:
        parser.error(f"--out {out} is not empty; pass --overwrite to replace it")
    return options


def check_source(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Record:
    """The record of ``--run``, checked whole (its checksums; in a run's folder its run id and
    counts), and ``--out`` checked against it (never the run, inside it or holding it;
    ``--overwrite`` replaces only a previous export): ``parser.error`` (exit 2, the file or
    flag named, nothing written) otherwise."""
    try:  # no record, a damaged one, or another run's: exit 2, the file named
        record = load_record(args.run)
        check_run(record)
    except (FileNotFoundError, ValueError, CorruptCheckpointError) as err:
        parser.error(f"--run {args.run}: {err}")
    source = record.path.parent if record.path.name == "record" else record.path
    try:
        check_target(args.out, overwrite=args.overwrite, source=source)
    except (FileExistsError, ValueError) as err:
        parser.error(f"--out {args.out}: {err}")
    return record


def main(argv: list[str] | None = None, *, prog: str | None = None) -> None:
    args, parser = parse_args(argv, prog)
    options = check_args(parser, args)
    record = check_source(parser, args)
    episodes = len(record.trajectory_indices())
    try:
        out = export(args.run, args.out, format=args.format, overwrite=args.overwrite, **options)
    except ImportError as err:
        parser.exit(
            1,
            f"{parser.prog}: error: export needs the data extra (pyarrow, "
            f"datasets, minari[hdf5], huggingface_hub): {err}\n",
        )
    except (FileNotFoundError, FileExistsError, ValueError, FolderLockedError) as err:
        parser.error(str(err))
    print(
        f"wrote {out} ({args.format}): {len(record)} frames, {episodes} episodes "
        f"(one per trajectory) from {record.path}"
    )
    if args.format == "minari":
        dataset_id = args.dataset_id or default_dataset_id(record)
        print(
            f"load it with MINARI_DATASETS_PATH={Path(out).resolve()}: "
            f"minari.load_dataset({dataset_id!r})"
        )
