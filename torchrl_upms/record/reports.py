"""The reports of a run's metrics rows (one per algorithm, seed and episode, as the trainer
tallies them: :class:`~torchrl_upms.trainers.tally.EpisodeTally`): the Table-I-style summary
(mean +- std across seeds), its Markdown, the console's per-episode table and the metrics CSV.
The paper's Fig. 3 is :func:`~torchrl_upms.record.fig3.plot_fig3`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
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
