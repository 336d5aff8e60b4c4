"""How long the command takes to answer ``--help``, ``--version`` and an argument error.

Each case runs ``python -m torchrl_upms.cli.main ARGS`` in a fresh process, from an empty
temporary folder, with ``PYTHONPATH`` set to a checkout (so two commits can be compared side by
side with one venv), ``--repeats`` times, the checkouts interleaved run by run; the table gives
each checkout's median wall time in seconds, its exit status, and the ratio of the first
checkout's median to the last's. The command's parser cache (``TORCHRL_UPMS_CACHE``) is a fresh
temporary folder per checkout, filled by one unmeasured run of each case first (what every
command after the first one finds); the first, cold run of ``train lane --horizon abc`` is
reported on its own line.

    python benchmarks/cli_latency.py                                 # this checkout
    git worktree add /tmp/before <commit>
    python benchmarks/cli_latency.py --checkout /tmp/before --checkout .   # before | after

Results: ``benchmarks/RESULTS.md`` ("The command's answer time").
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = (
    ("--version",),
    ("--help",),
    ("fly",),
    ("train", "lane", "--horizon", "abc"),
    ("train", "lane", "--help"),
    ("train", "pendulum", "--episodes", "0"),
    ("teach", "--horizon", "abc"),
    ("eval", "--help"),
    ("export", "--run", ".", "--out", "x", "--format", "csv"),
)
COLD = ("train", "lane", "--horizon", "abc")


def once(checkout: Path, args: tuple[str, ...], cache: Path, cwd: Path) -> tuple[float, int]:
    """One run of the command: ``(wall seconds, exit status)``."""
    env = {**os.environ, "PYTHONPATH": str(checkout), "TORCHRL_UPMS_CACHE": str(cache)}
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "torchrl_upms.cli.main", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        timeout=300,
    )
    return time.perf_counter() - started, done.returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--checkout",
        action="append",
        type=Path,
        help="a checkout to run (repeat it to compare; default: this one)",
    )
    parser.add_argument("--repeats", type=int, default=5, help="runs per case and checkout")
    args = parser.parse_args()
    checkouts = [p.resolve() for p in args.checkout or [Path(__file__).resolve().parents[1]]]
    work = Path(tempfile.mkdtemp(prefix="cli_latency_"))
    caches = {c: work / f"cache{i}" for i, c in enumerate(checkouts)}
    cold = {c: once(c, COLD, caches[c], work) for c in checkouts}  # the first run: no cache
    for case in CASES:  # fill each cache once (unmeasured)
        for c in checkouts:
            once(c, case, caches[c], work)
    times: dict[tuple, dict[Path, list[float]]] = {
        case: {c: [] for c in checkouts} for case in CASES
    }
    codes: dict[tuple, dict[Path, int]] = {case: {} for case in CASES}
    for _ in range(args.repeats):
        for case in CASES:
            for c in checkouts:
                seconds, code = once(c, case, caches[c], work)
                times[case][c].append(seconds)
                codes[case][c] = code
    names = [str(c) for c in checkouts]
    print(f"{sys.executable}, median of {args.repeats} runs (s), exit status in brackets\n")
    header = "| torchrl-upms ... | " + " | ".join(names)
    header += " | ratio |" if len(checkouts) > 1 else " |"
    print(header)
    print("|---" * (len(checkouts) + 1 + (len(checkouts) > 1)) + "|")
    for case in CASES:
        medians = [statistics.median(times[case][c]) for c in checkouts]
        cells = [f"{m:.2f} [{codes[case][c]}]" for m, c in zip(medians, checkouts, strict=True)]
        ratio = f" | {medians[0] / medians[-1]:.0f}x" if len(checkouts) > 1 else ""
        print(f"| `{' '.join(case)}` | " + " | ".join(cells) + ratio + " |")
    first = " | ".join(f"{cold[c][0]:.2f} [{cold[c][1]}]" for c in checkouts)
    print(
        f"| `{' '.join(COLD)}`, first run (no cache) | {first}"
        + (" | |" if len(checkouts) > 1 else " |")
    )


if __name__ == "__main__":
    main()
