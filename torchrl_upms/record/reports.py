"""The reports of a run's metrics rows (one per algorithm, seed and episode, as the trainer
tallies them: :class:`~torchrl_upms.trainers.tally.EpisodeTally`): the Table-I-style summary
(mean +- std across seeds), its Markdown, the console's per-episode table, the metrics CSV, a
run's episodes with their totals (:func:`run_table`), one trajectory's counts
(:func:`trajectory_table`) and a table of several runs' totals in the columns a recipe declares
(:func:`totals_table`). The paper's Fig. 3 is
:func:`~torchrl_upms.record.fig3.plot_fig3`.

Examples:
    >>> columns = [Column("queries", lambda t: str(t["queries"])),
    ...            Column("return", lambda t: score_text(t.get("return")))]
    >>> print(totals_table(columns, [("upms", {"queries": 3, "return": 12.345}),
    ...                              ("dagger", {"queries": 9})]))
    | algorithm | queries | return |
    |---|---|---|
    | upms | 3 | 12.3 |
    | dagger | 9 | n/a |
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import torch


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return mean, std


SUMMARY_COLUMNS = (
    ("penalties", "penalties / episode", "mean_per_episode"),
    ("safety_violations", "safety violations", "total"),
    ("interventions", "interventions", "total"),
    ("eval_out_of_bounds", "eval out-of-bounds", "last"),
    ("eval_laps", "eval laps", "last"),
    ("eval_mean_abs_dist", "eval mean abs dist (m)", "last"),
)


def summarize(rows: Iterable[dict], algorithms: Sequence[str] | None = None) -> dict:
    """Table-I-style numbers: per (algorithm, seed) run, then mean and std across seeds.

    Each row is one episode of one run: ``algorithm``, ``seed``, ``episode``, ``num_envs`` and
    the metrics. Counts are divided by ``num_envs`` (per robot, comparable with the paper).
    Penalties are the mean per episode, safety violations and interventions the run's
    totals, and ``eval_*`` columns the last episode's value.

    Returns:
        ``{algorithm: {column: (mean, std) or None}}``.
    """
    runs: dict[tuple[str, int], list[dict]] = {}
    for row in rows:
        runs.setdefault((row["algorithm"], int(row["seed"])), []).append(row)
    per_alg: dict[str, dict[str, list[float]]] = {}
    for (alg, _), episodes in runs.items():
        episodes = sorted(episodes, key=lambda r: int(r["episode"]))
        robots = float(episodes[0].get("num_envs", 1) or 1)
        cols = per_alg.setdefault(alg, {})
        for name, _, how in SUMMARY_COLUMNS:
            values: list[Any] = [r.get(name) for r in episodes]
            if how == "last":
                values = [v for v in values if v not in (None, "")][-1:]
            if not values or any(v in (None, "") for v in values):
                cols.setdefault(name, []).append(math.nan)
                continue
            values = [float(v) for v in values]
            if how == "total":
                value = sum(values) / robots
            elif how == "mean_per_episode":
                value = sum(values) / len(values) / robots
            else:
                value = values[0]
            cols.setdefault(name, []).append(value)
    order = list(algorithms) if algorithms else list(per_alg)
    out: dict[str, dict[str, Any]] = {}
    for alg in order:
        if alg not in per_alg:
            continue
        out[alg] = {}
        for name, _, _ in SUMMARY_COLUMNS:
            values = per_alg[alg].get(name, [])
            if not values or any(math.isnan(v) for v in values):
                out[alg][name] = None
            else:
                out[alg][name] = _mean_std(values)
    return out


def summary_markdown(summary: dict, seeds: int | None = None) -> str:
    """A markdown table of :func:`summarize`'s output (``mean +- std`` across seeds)."""
    header = ["algorithm"] + [title for _, title, _ in SUMMARY_COLUMNS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for alg, cols in summary.items():
        cells = [alg]
        for name, _, _ in SUMMARY_COLUMNS:
            value = cols.get(name)
            if value is None:
                cells.append("n/a")
            else:
                mean, std = value
                digits = 3 if name == "eval_mean_abs_dist" else 2 if abs(mean) < 100 else 0
                cells.append(f"{mean:.{digits}f} +- {std:.{digits}f}")
        lines.append("| " + " | ".join(cells) + " |")
    if seeds:
        lines.append(f"\nmean +- std across {seeds} seeds; counts per robot.")
    return "\n".join(lines)


def per_episode_table(metrics: dict, episode: int, header: bool = False) -> str:
    """One aligned line of the per-episode table the examples print."""
    cols = [
        "episode",
        "interventions",
        "safety_violations",
        "penalties",
        "explorer_steps",
        "rows_added",
        "loss",
        "eval_out_of_bounds",
        "eval_laps",
    ]
    widths = [7, 13, 17, 9, 14, 10, 9, 18, 9]
    if header:
        return "  ".join(c.rjust(w) for c, w in zip(cols, widths, strict=True))
    values = {"episode": episode, **metrics}
    cells = []
    for c, w in zip(cols, widths, strict=True):
        v = values.get(c)
        if v is None:
            text = "n/a"
        elif isinstance(v, float):
            text = f"{v:.4g}"
        elif isinstance(v, torch.Tensor):
            text = f"{v.item():.4g}"
        else:
            text = str(v)
        cells.append(text.rjust(w))
    return "  ".join(cells)


# The CSV's schema, spelled out (a tally metric added is not a silent format change): every
# episode metric of the tally but ``frames``, then the dataset, the loss and the evaluation.
CSV_COLUMNS = (
    "algorithm",
    "seed",
    "episode",
    "num_envs",
    "interventions",
    "safety_violations",
    "penalties",
    "teacher_steps",
    "learner_steps",
    "explorer_steps",
    "reward",
    "dataset_size",
    "loss",
    "eval_out_of_bounds",
    "eval_penalties",
    "eval_laps",
    "eval_mean_abs_dist",
    "eval_return",
)


EXTRA_PREFIXES = ("fleet_", "test_", "conformal_")  # written after CSV_COLUMNS where rows have them
# The env's own episodes within a training episode and an evaluation (the tally's and
# evaluate()'s): written after CSV_COLUMNS where any row's env ended an episode (an env that
# never ends one, as the lane env, has only cut episodes whose return is "reward").
EPISODE_COLUMNS = (
    "episodes",
    "episode_return",
    "cut_episodes",
    "cut_return",
    "success_rate",
    "eval_episodes",
    "eval_episode_return",
    "eval_cut_episodes",
    "eval_cut_return",
    "eval_success_rate",
)


def ended_episodes(rows: list[dict]) -> bool:
    """Whether any row's env ended an episode of its own (training or evaluation): the rows
    then carry :data:`EPISODE_COLUMNS`."""
    return any((r.get("episodes") or 0) + (r.get("eval_episodes") or 0) > 0 for r in rows)


def write_metrics_csv(rows: Iterable[dict], path: str | Path) -> Path:
    """Writes one row per (algorithm, seed, episode) with :data:`CSV_COLUMNS`, then the env's
    own episodes (:data:`EPISODE_COLUMNS`, where any row's env ended one), then a fleet
    run's metrics (``fleet_*``, :mod:`~torchrl_upms.fleet.metrics`), a protocol's test scores
    (``test_*``, e.g. MetaDrive's test maps) and a calibrated interval's coverage
    (``conformal_*``, :mod:`~torchrl_upms.mixing.quantile_tracking`) where the rows have them.

    Examples:
        >>> import csv, tempfile
        >>> path = Path(tempfile.mkdtemp()) / "metrics.csv"
        >>> _ = write_metrics_csv([{"episode": 0, "fleet_rohe": 0.5}], path)
        >>> header = next(csv.reader(path.open()))
        >>> header[0], header[-1], "fleet_rohe" in CSV_COLUMNS
        ('algorithm', 'fleet_rohe', False)
    """
    import csv

    rows = list(rows)
    extra = [
        k for k in dict.fromkeys(k for r in rows for k in r) if str(k).startswith(EXTRA_PREFIXES)
    ]
    episodes = list(EPISODE_COLUMNS) if ended_episodes(rows) else []
    path = Path(path)
    with open(path, "w", newline="") as f:
        fields = [*CSV_COLUMNS, *episodes, *extra]
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return path


def read_metrics_csv(*paths: str | Path) -> list[dict]:
    """Rows of one or more ``metrics.csv`` files (as written by the examples), merged."""
    import csv

    rows: list[dict] = []
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                rows.append({k: (None if v == "" else v) for k, v in row.items()})
    return rows


@dataclasses.dataclass(frozen=True)
class Column:
    """One column of a table of runs' totals (:func:`totals_table`): its header and a run's
    cell, from the run's totals."""

    header: str
    cell: Callable[[dict[str, Any]], str]


def markdown_row(cells: Sequence[str]) -> str:
    """A Markdown table row (an empty cell as ``| |``)."""
    return "|" + "|".join(f" {cell} " if cell else " " for cell in cells) + "|"


def score_text(value: float | None) -> str:
    """A score as a summary prints it: ``n/a`` where none, three decimals below 10, else one."""
    return "n/a" if value is None else f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}"


def totals_table(columns: Sequence[Column], runs: Iterable[tuple[str, dict]]) -> str:
    """A Markdown table with a row per ``(name, totals)`` of ``runs``, the name first, then
    each column's cell."""
    lines = [markdown_row(["algorithm", *(c.header for c in columns)])]
    lines.append("|" + "---|" * (1 + len(columns)))
    lines += [markdown_row([name, *(c.cell(t) for c in columns)]) for name, t in runs]
    return "\n".join(lines)


# An episode's or a trajectory's counts, (field, header): who drove, what was asked, what
# went wrong.
COUNT_COLUMNS = (
    ("teacher_steps", "teacher"),
    ("learner_steps", "learner"),
    ("explorer_steps", "explorer"),
    ("interventions", "interventions"),
    ("safety_violations", "violations"),
    ("penalties", "penalties"),
)
# A run's episode table (metrics.csv columns), and one trajectory's (its summary's fields).
RUN_COLUMNS = (
    ("episode", "episode"),
    ("steps", "steps"),
    *COUNT_COLUMNS,
    ("dataset_size", "aggregated"),
    ("eval_return", "eval return"),
)
TRAJECTORY_COLUMNS = (("steps", "steps"), *COUNT_COLUMNS, ("reward", "reward"))
DROVE = ("teacher_steps", "learner_steps", "explorer_steps")  # every step, one of them
RUN_TOTALS = ("steps", *DROVE, "interventions", "safety_violations", "penalties")


def run_table(rows: Sequence[dict]) -> str:
    """A run's episodes (its ``metrics.csv`` rows, :func:`read_metrics_csv`) as a Markdown
    table: who drove each step, the interventions, violations and penalties, the aggregated
    set and the evaluation's return, ``n/a`` where the env has no such signal; a totals row.

    Examples:
        >>> rows = [{"episode": "0", "teacher_steps": "3", "learner_steps": "5",
        ...          "explorer_steps": "0", "interventions": "3", "safety_violations": None,
        ...          "penalties": "0", "dataset_size": "8", "eval_return": "1.25"}]
        >>> print(run_table(rows).splitlines()[2])
        | 0 | 8 | 3 | 5 | 0 | 3 | n/a | 0 | 8 | 1.2 |
    """
    rows = [{**r, "steps": str(sum(int(r[name]) for name in DROVE))} for r in rows]

    def cell(value: Any, name: str) -> str:
        if value in (None, ""):
            return "n/a"
        return f"{float(value):.1f}" if name == "eval_return" else str(value)

    lines = ["| " + " | ".join(h for _, h in RUN_COLUMNS) + " |", "|" + "---|" * len(RUN_COLUMNS)]
    lines += ["| " + " | ".join(cell(r.get(c), c) for c, _ in RUN_COLUMNS) + " |" for r in rows]
    totals = []
    for name, _ in RUN_COLUMNS:
        values: list[Any] = [r.get(name) for r in rows]
        known = name in RUN_TOTALS and all(v not in (None, "") for v in values)
        totals.append(str(sum(int(v) for v in values)) if known else "")
    totals[0] = "total"
    return "\n".join([*lines, "| " + " | ".join(totals) + " |"])


def trajectory_table(summary: dict[str, Any]) -> str:
    """One trajectory's counts (its
    :func:`~torchrl_upms.data.record.trajectory_summary`) as a one-row Markdown table,
    ``n/a`` for a signal the env does not have, floats to two decimals.

    Examples:
        >>> print(trajectory_table({"steps": 3, "teacher_steps": 1, "learner_steps": 2,
        ...     "explorer_steps": 0, "interventions": 2, "safety_violations": None,
        ...     "penalties": 0, "reward": 1.5}).splitlines()[2])
        | 3 | 1 | 2 | 0 | 2 | n/a | 0 | 1.50 |
    """

    def cell(value: Any) -> str:
        if value is None:
            return "n/a"
        return f"{value:.2f}" if isinstance(value, float) else str(value)

    return "\n".join(
        [
            "| " + " | ".join(h for _, h in TRAJECTORY_COLUMNS) + " |",
            "|" + "---|" * len(TRAJECTORY_COLUMNS),
            "| " + " | ".join(cell(summary[c]) for c, _ in TRAJECTORY_COLUMNS) + " |",
        ]
    )
