"""The main job's wall time by torch threads, alone and beside one busy process.

Runs the main job (``examples/lane_following.py``: UPMS, camera, udem1) for ``--episodes``
episodes in a fresh process for each ``--threads`` value (``0``: the flag left out of the
command line, i.e. the command's default; ``all``: one thread per core), once with the machine
otherwise idle and once beside a process that keeps one core busy (a pure-Python loop, as a
second job or a user's editor would), each ``--repeats`` times, the cases interleaved. Prints
each case's median wall time, its ratio to the same threads alone, and the ratio of each
threads value to one thread. What a shared machine costs is the "beside" column's ratio.

    python benchmarks/threads.py                       # the default, 1 and all threads
    python benchmarks/threads.py --threads 1 2 --episodes 2 --repeats 3

Results: ``benchmarks/results/speed.md`` ("Threads").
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

ROOT = Path(__file__).resolve().parents[1]
BUSY = "while True: pass"


def main_job(threads: str, episodes: int, out: Path) -> float:
    """One main job's wall time (seconds) with ``threads`` (``"0"``: the flag left out)."""
    command = [sys.executable, str(ROOT / "examples" / "lane_following.py")]
    command += ["--episodes", str(episodes), "--out", str(out), "--replace", "--no-progress"]
    if threads == "all":
        command += ["--threads", str(os.cpu_count() or 1)]
    elif threads != "0":
        command += ["--threads", threads]
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, cwd=out.parent)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", nargs="+", default=["0", "1", "all"], help="values")
    parser.add_argument("--episodes", type=int, default=2, help="episodes of the main job")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each case")
    args = parser.parse_args()
    times: dict[tuple[str, bool], list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for threads in args.threads:
                for beside in (False, True):
                    busy = subprocess.Popen([sys.executable, "-c", BUSY]) if beside else None
                    try:
                        wall = main_job(threads, args.episodes, Path(tmp) / "out")
                    finally:
                        if busy is not None:
                            busy.kill()
                            busy.wait()
                    times.setdefault((threads, beside), []).append(wall)
                    print(f"threads {threads}, busy process {beside}: {wall:.1f} s", flush=True)
    median = {case: statistics.median(walls) for case, walls in times.items()}
    one = "1" if ("1", False) in median else args.threads[0]
    print(f"\n{os.cpu_count()} cores, {args.episodes} episodes, median of {args.repeats}\n")
    print("| threads | alone (s) | beside a busy process (s) | beside / alone | alone / 1's |")
    print("|---|---|---|---|---|")
    for threads in args.threads:
        alone, beside = median[(threads, False)], median[(threads, True)]
        name = {"0": "default (no flag)", "all": f"all ({os.cpu_count()})"}.get(threads, threads)
        ratio = alone / median[(one, False)]
        print(f"| {name} | {alone:.1f} | {beside:.1f} | {beside / alone:.2f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
