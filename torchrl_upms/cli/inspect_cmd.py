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
import csv
from pathlib import Path

from torchrl_upms.cli import inspect_trajectory
from torchrl_upms.cli.flag_types import EXISTING_PATH
from torchrl_upms.cli.flags import command_parser
from torchrl_upms.data.record import load_record, record_dir
from torchrl_upms.data.run_check import check_run
from torchrl_upms.trainers.checkpoint import CorruptCheckpointError
from torchrl_upms.trainers.run_files import read_run_config, read_run_spec

# (metrics.csv column, table header); the steps of who drove first.
COLUMNS = (
    ("episode", "episode"),
    ("steps", "steps"),
    ("teacher_steps", "teacher"),
    ("learner_steps", "learner"),
    ("explorer_steps", "explorer"),
    ("interventions", "interventions"),
    ("safety_violations", "violations"),
    ("penalties", "penalties"),
    ("dataset_size", "aggregated"),
    ("eval_return", "eval return"),
)
DROVE = ("teacher_steps", "learner_steps", "explorer_steps")
TOTALS = (
    "steps",
    "teacher_steps",
    "learner_steps",
    "explorer_steps",
    "interventions",
    "safety_violations",
    "penalties",
)


def read_rows(run_dir: Path) -> list[dict]:
    """The run's episodes (its ``metrics.csv``); a missing file is named."""
    path = run_dir / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"No metrics.csv in {run_dir}: the run did not finish ({path}).")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:  # every step was driven by one of them
        row["steps"] = str(sum(int(row[name]) for name in DROVE))
    return rows


def cell(value: str | None, name: str) -> str:
    """A table cell: ``n/a`` where the env has no such signal, floats rounded."""
    if value in (None, ""):
        return "n/a"
    return f"{float(value):.1f}" if name == "eval_return" else value


def table(rows: list[dict]) -> str:
    """The episodes as a Markdown table, with a totals row."""
    lines = ["| " + " | ".join(h for _, h in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cell(r.get(c), c) for c, _ in COLUMNS) + " |" for r in rows]
    totals = []
    for name, _ in COLUMNS:
        values: list = [r.get(name) for r in rows]
        known = name in TOTALS and all(v not in (None, "") for v in values)
        totals.append(str(sum(int(v) for v in values)) if known else "")
    totals[0] = "total"
    return "\n".join([*lines, "| " + " | ".join(totals) + " |"])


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
    print(table(rows))
