"""The MetaDrive protocol table: rules x seeds at the papers' budget, beside the expert's ceiling.

Every (rule, seed) is one run of ``torchrl-upms train metadrive`` (train on the 50 train maps
with MetaDrive's expert as the EGPO-gated teacher, then the learner alone on the 50 unseen test
maps) in a process of its own, into ``OUT/<rule>-seed<seed>/``; a run whose
``test_maps.json`` exists is not run again, so a stopped sweep resumes where it stopped. The
expert alone on the same test maps (the ceiling) is driven once, into ``OUT/expert.json``.
Prints the table (mean and std over seeds: takeover steps; expert labels, the teacher's
queries, i.e. the ``interventions`` of the run's ``metrics.csv`` summed over its episodes, more
than its takeover steps where a rule also labels states its learner drives; takeover rate,
training safety cost, test success rate, test episodic cost, route completion, env steps,
wall time), writes ``OUT/table.md`` and ``OUT/frontier.png`` (training cost against takeover
steps, and against expert labels in a second panel, one point a run, the test success beside
it), and ``OUT/endings.md``: how the learner's test episodes end (arrived, out of road, or at
the horizon after hitting an object, after hitting a vehicle, or with no crash), and how many
of its arrivals are on the maps where the expert itself arrives, for the runs that stored
their maps one by one. Needs the ``metadrive`` extra.

    python benchmarks/metadrive_table.py --rules hg-dagger,upms,upms-ne --seeds 0 1 2
    python benchmarks/metadrive_table.py --rules dagger --seeds 0 --episodes 2 --horizon 100 \\
        --test-maps 5 --out runs/metadrive_short
    python benchmarks/metadrive_table.py --rules hg-dagger,upms --table-only   # the stored runs
    python benchmarks/metadrive_table.py --rules hg-dagger@haco,upms-ne --seeds 0 1 2
    python benchmarks/metadrive_table.py --rules hg-dagger@haco,upms-ne \\
        --static-traffic-object false --out benchmarks/metadrive_pushable
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

# A rule run under its reference's protocol: RULE@VARIANT runs RULE with these recipe flags,
# into OUT/RULE@VARIANT-seedS/. "haco": HG-DAgger as HACO's train_hg_dagger.py runs it
# (haco/run_baselines/train_hg_dagger.py lines 19-27, 54-64, 94-100 and 118-126 at 16aa2b3),
# inside the protocol's 30k env steps: a warm start of 6 teacher-only episodes (18k steps; HACO
# warm-starts on 30k of its 50k), then 4 rounds of one episode (3k steps; HACO's 5k), a new
# 5-net ensemble of 256 x 256 ReLU MLPs fitted from scratch after the warm start and after
# every round, on every aggregated row, minibatches of 256. Where it differs: Adam at 1e-3 for
# 50 epochs, not SGD at 5e-4 for 1000 (1000 epochs cost about 90 min a run on this machine;
# benchmarks/metadrive_refit.py compares the two fits on a stored run's data).
VARIANTS: dict[str, tuple[str, ...]] = {
    "": (),
    "haco": (
        "--learner",
        "ensemble",
        "--teacher-episodes",
        "6",
        "--fit-every",
        "1",
        "--refit",
        "scratch",
        "--epochs",
        "50",
        "--batch-size",
        "256",
    ),
}

COLUMNS = (  # (name in the table, key in a run's totals, format)
    ("takeover steps", "takeover_steps", "{:.0f}"),
    ("expert labels", "expert_labels", "{:.0f}"),
    ("takeover rate", "takeover_rate", "{:.3f}"),
    ("training cost", "training_cost", "{:.1f}"),
    ("test success", "test_success_rate", "{:.3f}"),
    ("test cost", "test_episodic_cost", "{:.1f}"),
    ("route completion", "test_route_completion", "{:.3f}"),
    ("env steps", "frames", "{:.0f}"),
    ("train wall (s)", "train_wall_s", "{:.0f}"),
)


HIT_OBJECT = "horizon, hit an object"
ENDINGS = (  # how a test episode ends: the first that holds (drive_maps rows)
    ("arrived", lambda row: row["success"]),
    ("out of road", lambda row: row["out_of_road"] > 0),
    (HIT_OBJECT, lambda row: row["crash_object"] > 0),
    ("horizon, hit a vehicle", lambda row: row["crash_vehicle"] > 0),
    ("horizon, no crash", lambda row: True),
)


def ending(row: dict) -> str:
    """How one test episode ended. Crashes do not end a ``SafeMetaDriveEnv`` episode, so an
    episode that neither arrives nor leaves the road runs to the horizon."""
    return next(name for name, holds in ENDINGS if holds(row))


def run_one(rule: str, seed: int, args: argparse.Namespace) -> dict | None:
    """One (rule, seed) run's stored file (``runs``: its totals; ``maps``: its test episodes,
    in runs made since 2026-12-17), or None: not stored, and ``--table-only``."""
    out = Path(args.out) / f"{rule}-seed{seed}"
    result = out / "test_maps.json"
    algorithm, _, variant = rule.partition("@")
    if not result.exists() and args.table_only:
        return None
    if not result.exists():
        command = [
            sys.executable,
            "-m",
            "torchrl_upms.cli.main",
            "train",
            "metadrive",
            "--algorithm",
            algorithm,
            "--seed",
            str(seed),
            "--out",
            str(out),
            "--episodes",
            str(args.episodes),
            "--horizon",
            str(args.horizon),
            "--num-envs",
            str(args.num_envs),
            "--test-maps",
            str(args.test_maps),
            "--eval-workers",
            str(args.eval_workers),
            "--no-expert-test",
            "--static-traffic-object",
            args.static_traffic_object,
            "--out-of-road",
            args.out_of_road,
            "--replace",  # a run stopped before its test maps: trained anew
            *VARIANTS[variant],
        ]
        started = time.time()
        subprocess.run(command, check=True)
        print(f"{rule} seed {seed}: {time.time() - started:.0f} s", flush=True)
    return json.loads(result.read_text())


def expert_labels(metrics: Path) -> int:
    """A run's expert labels: the ``interventions`` of its ``metrics.csv``, summed over the
    training episodes (the test row, if any, leaves the column empty).

    Args:
        metrics: the run's ``metrics.csv``.

    Returns:
        The number of states the teacher labelled in training.
    """
    with metrics.open(newline="") as handle:
        return sum(
            int(float(row["interventions"]))
            for row in csv.DictReader(handle)
            if row.get("interventions")
        )


def expert_ceiling(args: argparse.Namespace) -> dict:
    """The expert alone on the test maps (stored in ``OUT/expert.json``: ``summary`` and
    ``maps``)."""
    path = Path(args.out) / "expert.json"
    if not path.exists():
        from torchrl_upms.envs.metadrive_eval import evaluate_on_maps, summarize
        from torchrl_upms.envs.metadrive_expert import make_metadrive_teacher

        rows = evaluate_on_maps(
            make_metadrive_teacher(always=True),
            num_maps=args.test_maps,
            workers=args.eval_workers,
            action_key=("teacher", "action"),
            env_config=dict(
                static_traffic_object=args.static_traffic_object == "true",
                out_of_road=args.out_of_road,
            ),
        )
        score = {f"test_{k}": v for k, v in summarize(rows).items()}
        path.write_text(json.dumps({"summary": score, "maps": rows}, indent=1) + "\n")
    return json.loads(path.read_text())


def cell(values: list[float], fmt: str) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return fmt.format(values[0])
    return f"{fmt.format(np.mean(values))} +- {fmt.format(np.std(values))}"


def table(runs: dict[str, list[dict]], expert: dict) -> str:
    head = "| rule | seeds | " + " | ".join(name for name, _, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for rule, results in runs.items():
        cells = [cell([r[key] for r in results if key in r], fmt) for _, key, fmt in COLUMNS]
        lines.append(f"| {rule} | {len(results)} | " + " | ".join(cells) + " |")
    cells = [cell([expert[key]] if key in expert else [], fmt) for _, key, fmt in COLUMNS]
    lines.append("| expert alone (ceiling) | - | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def endings_table(maps: dict[str, list[list[dict]]], expert: list[dict]) -> str:
    """Per rule, the mean count over its seeds of each ending, where its arrivals are, and
    how many of its runs to the horizon after hitting an object are on the maps where the
    expert's own episode ends so."""
    arrives = {row["map"] for row in expert if row["success"]}
    names = [name for name, _ in ENDINGS]
    expert_hit = {row["map"] for row in expert if ending(row) == HIT_OBJECT}
    head = ["rule", "seeds", "maps", *names]
    head += [f"arrived where the expert arrives (of {len(arrives)})", "arrived where it does not"]
    head += [f"{HIT_OBJECT} where the expert does too (of {len(expert_hit)})"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def counts(runs: list[list[dict]]) -> list[str]:
        per_run = []
        for rows in runs:
            ends = [ending(row) for row in rows]
            here = {row["map"] for row in rows if row["success"]}
            stuck = {row["map"] for row, end in zip(rows, ends, strict=True) if end == HIT_OBJECT}
            where = [len(here & arrives), len(here - arrives), len(stuck & expert_hit)]
            per_run.append([ends.count(name) for name in names] + where)
        sizes = sorted({len(rows) for rows in runs})
        fmt = "{:.1f}" if len(runs) > 1 else "{:.0f}"
        columns = [cell(list(column), fmt) for column in zip(*per_run, strict=True)]
        span = f"{sizes[0]}" if len(sizes) == 1 else f"{sizes[0]}-{sizes[-1]}"
        return [span, *columns]

    for rule, runs in maps.items():
        lines.append(f"| {rule} | {len(runs)} | " + " | ".join(counts(runs)) + " |")
    lines.append("| expert alone (ceiling) | - | " + " | ".join(counts([expert])) + " |")
    return "\n".join(lines)


def plot(runs: dict[str, list[dict]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(14.0, 5.0), sharey=True)
    colors = plt.get_cmap("tab20").colors  # 20 rules, 20 colours; the markers cycle too
    panels = (
        ("takeover_steps", "takeover steps (teacher executed)"),
        ("expert_labels", "expert labels (teacher queried)"),
    )
    for ax, (key, xlabel) in zip(axes, panels, strict=True):
        for index, (rule, results) in enumerate(runs.items()):
            shown = [r for r in results if key in r]
            x = [r[key] for r in shown]
            y = [r["training_cost"] for r in shown]
            ax.scatter(
                x, y, label=rule, color=colors[index % len(colors)], marker="osD^v"[index % 5]
            )
            for r in shown:
                ax.annotate(
                    f"{r.get('test_success_rate', float('nan')):.2f}",
                    (r[key], r["training_cost"]),
                    fontsize=7,
                )
        ax.set_xlabel(xlabel)
    axes[0].set_ylabel("training safety cost")
    fig.suptitle("SafeMetaDriveEnv: one point a run (label: test success)")
    axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside, not over
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--rules", default="hg-dagger,upms", help="comma-separated rules")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds")
    parser.add_argument("--episodes", type=int, default=10, help="episodes a run")
    parser.add_argument("--horizon", type=int, default=750, help="steps per env and episode")
    parser.add_argument("--num-envs", type=int, default=4, help="MetaDrive worker processes")
    parser.add_argument("--test-maps", type=int, default=50, help="unseen test maps")
    parser.add_argument("--eval-workers", type=int, default=2, help="test-map processes")
    parser.add_argument("--out", default="benchmarks/metadrive", help="the output folder")
    parser.add_argument(
        "--static-traffic-object",
        choices=("true", "false"),
        default="true",
        help="the recipe's flag: false for pushable objects (MetaDrive 0.2.x, HACO's and EGPO's)",
    )
    parser.add_argument(
        "--out-of-road", choices=("protocol", "route"), default="protocol", help="the recipe's flag"
    )
    parser.add_argument(
        "--table-only", action="store_true", help="the table of the stored runs; run nothing"
    )
    args = parser.parse_args()
    for rule in args.rules.split(","):
        variant = rule.partition("@")[2]
        if "@" in rule and variant not in VARIANTS:
            parser.error(f"--rules: {rule!r} names no variant; known: {sorted(VARIANTS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rules = [r for r in args.rules.split(",") if r]
    expert = expert_ceiling(args)
    runs: dict[str, list[dict]] = {}
    maps: dict[str, list[list[dict]]] = {}
    for seed in args.seeds:  # seed-major: every rule has a seed before any has two
        for rule in rules:
            result = run_one(rule, seed, args)
            if result is not None:
                totals = dict(result["runs"][rule.partition("@")[0]])
                metrics = Path(args.out) / f"{rule}-seed{seed}" / "metrics.csv"
                if metrics.exists():
                    totals["expert_labels"] = expert_labels(metrics)
                runs.setdefault(rule, []).append(totals)
                if "maps" in result:
                    maps.setdefault(rule, []).append(result["maps"][rule.partition("@")[0]])
    text = table(runs, expert["summary"])
    (out / "table.md").write_text(text + "\n")
    plot(runs, out / "frontier.png")
    ends = endings_table(maps, expert["maps"])
    (out / "endings.md").write_text(ends + "\n")
    print(text, ends, sep="\n\n")
    print(f"\nwrote {out / 'table.md'}, {out / 'endings.md'} and {out / 'frontier.png'}")


if __name__ == "__main__":
    main()
