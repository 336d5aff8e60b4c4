"""``torchrl-upms inspect --trajectory N``: one trajectory of a run's episode record.

A trajectory is one env's steps of one protocol episode, split after done steps, numbered as
:meth:`~torchrl_upms.data.record.Record.trajectory_indices` orders them (by episode, env,
step). Printed: where it comes from (env, episode, steps, the learner version that acted) and
its counts, tallied as ``metrics.csv`` tallies an episode (who drove, interventions, safety
violations, penalties, reward); ``--plot`` draws it and ``--video`` writes its camera frames
(:mod:`~torchrl_upms.record.trajectory_plot`, :mod:`~torchrl_upms.record.trajectory_video`).

    torchrl-upms inspect --run RUN --trajectory 0 --plot t0.png --video t0.mp4
"""

from __future__ import annotations

import argparse
from typing import Any

from torchrl_upms import keys
from torchrl_upms.cli.flag_types import ANY_INT, suffix_type
from torchrl_upms.data.record import load_record, trajectory_summary
from torchrl_upms.envs.lane.keys import ROBOT_POSE
from torchrl_upms.record.reports import trajectory_table
from torchrl_upms.record.trajectory_video import VIDEO_SUFFIXES

PLOT_SUFFIXES = (".png", ".pdf", ".svg")
# Positions a path is drawn from, where the record has them (the lane envs' robot pose).
POSITION_KEYS = (ROBOT_POSE,)


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The trajectory's flags of ``inspect``."""
    parser.add_argument(
        "--trajectory",
        type=ANY_INT,
        default=None,
        metavar="N",
        help="print trajectory N of the run's episode record (0: the first) instead of the "
        "episode table",
    )
    parser.add_argument(
        "--plot",
        default=None,
        metavar="FILE.png",
        type=suffix_type(PLOT_SUFFIXES),
        help="with --trajectory: draw it (who acted, U_T and U_L, the teacher probability, "
        "violations, the path) to this image",
    )
    parser.add_argument(
        "--video",
        default=None,
        metavar="FILE.mp4|.gif",
        type=suffix_type(VIDEO_SUFFIXES),
        help="with --trajectory: write its camera frames (a run with pixels) to this video",
    )


def check_flags(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` (exit 2, the flag named) for a file flag without ``--trajectory``
    (a suffix: the flag's type checks it)."""
    for flag, value in (("--plot", args.plot), ("--video", args.video)):
        if value is not None and args.trajectory is None:
            parser.error(f"{flag} needs --trajectory N (which trajectory to draw)")


def origin(s: dict[str, Any]) -> str:
    """Where a trajectory comes from (its
    :func:`~torchrl_upms.data.record.trajectory_summary`), as one line."""
    last = None if s["first_step"] is None else s["first_step"] + s["steps"] - 1
    ended = {True: "done", False: "at the episode's end", None: "n/a"}[s["done"]]
    return (
        f"env {s['env']}, episode {s['episode']}, steps {s['first_step']}..{last} "
        f"({s['steps']} steps, ended {ended}), learner version {s['learner_version']}"
    )


def main(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Prints trajectory ``args.trajectory`` of the record at ``args.run``; draws and writes
    it as ``--plot`` and ``--video`` ask (a bad index, no record, no pixels: exit 2)."""
    try:
        record = load_record(args.run)
    except (FileNotFoundError, ValueError) as err:
        parser.error(str(err))
    parts = record.trajectory_indices()
    n = args.trajectory
    if not 0 <= n < len(parts):
        held = f"0..{len(parts) - 1}" if parts else "none"
        parser.error(
            f"--trajectory {n} is out of range: the record at {record.path} holds "
            f"{len(parts)} trajectories ({held})"
        )
    pixels = (keys.PIXELS,) if isinstance(keys.PIXELS, str) else tuple(keys.PIXELS)
    if args.video is not None and pixels not in record.observation_keys:
        parser.error(
            f"--video {args.video}: the record at {record.path} has no camera frames "
            f"({keys.PIXELS!r}); it was a run without pixels"
        )
    trajectory = record.trajectory(parts[n])
    s = trajectory_summary(trajectory)
    meta = record.meta
    name = f"{meta.get('algorithm', '?')}, seed {meta.get('seed', '?')}"
    print(f"{record.path}: {name}; trajectory {n} of {len(parts)}")
    print(origin(s) + "\n")
    print(trajectory_table(s))
    title = f"{name}: trajectory {n} (env {s['env']}, episode {s['episode']})"
    if args.plot is not None:
        from torchrl_upms.record.trajectory_plot import plot_trajectory

        have = trajectory.keys(True, True)
        position = next((k for k in POSITION_KEYS if k in have), None)
        try:
            plot_trajectory(trajectory, args.plot, position_key=position, title=title)
        except ImportError as err:
            parser.exit(1, f"{parser.prog}: --plot needs matplotlib (the examples extra): {err}\n")
        print(f"\nwrote {args.plot}")
    if args.video is not None:
        from torchrl_upms.record.trajectory_video import write_trajectory_video

        fps = float(meta.get("fps") or 30.0)
        try:
            write_trajectory_video(trajectory, args.video, fps=fps)
        except ImportError as err:
            parser.exit(1, f"{parser.prog}: --video needs the video extra: {err}\n")
        except (KeyError, ValueError) as err:
            parser.error(f"--video {args.video}: {err}")
        frames = len(trajectory) + int(keys.next_key(keys.PIXELS) in trajectory.keys(True, True))
        print(f"wrote {args.video} ({frames} frames at {fps:g} fps)")
