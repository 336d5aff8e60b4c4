"""``torchrl-upms inspect``: a run's episodes, from its folder's ``config.json`` and
``metrics.csv``: who drove (teacher, learner, explorer steps), the interventions (steps the
teacher was asked), the safety violations and penalties, and the learner's evaluation.
With ``--trajectory N``, one trajectory of the run's episode record instead, drawn with
``--plot`` and its camera frames written with ``--video``
(:mod:`~torchrl_upms.cli.inspect_trajectory`).

    torchrl-upms inspect --run runs/lane_following/checkpoints/upms-seed0
    torchrl-upms inspect --run RUN --trajectory 3 --plot t3.png --video t3.mp4
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_upms.cli import inspect_trajectory
from torchrl_upms.cli.flag_types import EXISTING_PATH
from torchrl_upms.cli.flags import command_parser
from torchrl_upms.data.record import load_record, record_dir
from torchrl_upms.data.run_check import check_run
from torchrl_upms.record.reports import read_metrics_csv, run_table
from torchrl_upms.trainers.checkpoint import CorruptCheckpointError
from torchrl_upms.trainers.run_files import read_run_config, read_run_spec


def read_rows(run_dir: Path) -> list[dict]:
    """The run's episodes (its ``metrics.csv``); a missing file is named."""
    path = run_dir / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"No metrics.csv in {run_dir}: the run did not finish ({path}).")
    return read_metrics_csv(path)


def check_record(parser: argparse.ArgumentParser, run_dir: Path) -> None:
    """A run's record, where it has one, checked whole (its checksums, its run id, its counts
    against the run's own): ``parser.error`` (exit 2, the file named) otherwise."""
    if not (record_dir(run_dir) / "meta.json").is_file():
        return  # no record: the table needs none, --trajectory names the missing file
    try:
        check_run(load_record(run_dir))
    except (FileNotFoundError, ValueError, CorruptCheckpointError) as err:
        parser.error(f"--run {run_dir}: {err}")


def make_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's parser."""
    parser = command_parser(
        prog, __doc__, "A run's episodes, or one trajectory: who drove, interventions, violations."
    )
    parser.add_argument(
        "--run",
        required=True,
        type=EXISTING_PATH,
        help="the run's folder (config.json, metrics.csv, record/)",
    )
    inspect_trajectory.add_flags(parser)
    return parser


def main(argv: list[str] | None = None, *, prog: str | None = None) -> None:
    parser = make_parser(prog)
    args = parser.parse_args(argv)
    inspect_trajectory.check_flags(parser, args)
    check_record(parser, Path(args.run))
    if args.trajectory is not None:
        inspect_trajectory.main(parser, args)
        return
    run_dir = Path(args.run)
    try:  # not a run's folder: exit 2, the missing file named
        spec, rows = read_run_spec(run_dir), read_rows(run_dir)
        settings = read_run_config(run_dir)  # the spec, and how the run was made
    except (FileNotFoundError, ValueError) as err:
        parser.error(str(err))
    trainer, env = spec.trainer, spec.env
    description = settings["algorithm"].get("description", "")
    print(f"{run_dir}: {spec.algorithm.name} ({description}), seed {trainer.seed}")
    if env is not None:
        print(f"env {env.factory.rpartition('.')[2]}({env.kwargs})")
    else:
        print("env ?({})")
    print(f"{len(rows)} of {trainer.episodes} episodes x {trainer.horizon} steps")
    print(f"torchrl_upms {settings['versions']['torchrl_upms']}, commit {settings['git_commit']}\n")
    print(run_table(rows))
