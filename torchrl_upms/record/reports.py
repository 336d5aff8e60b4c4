"""The paper's safety metrics per episode, a Table-I-style summary, and Fig. 3.

* interventions: steps where the teacher was queried (gave its action);
* safety violations: out-of-bounds events (``("next", "out_of_bounds")``);
* penalties: steps with ``("next", "penalty")`` (opposite lane or wrong direction).

An env that does not write ``"penalty"`` or ``"out_of_bounds"`` gets ``None`` for those
metrics (unavailable, not zero).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys

EPISODE_METRICS = (
    "interventions",
    "safety_violations",
    "penalties",
    "teacher_steps",
    "learner_steps",
    "explorer_steps",
    "reward",
    "frames",
)


class EpisodeTally:
    """Accumulates the per-episode metrics over the batches of one episode.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> tally = EpisodeTally()
        >>> tally.add(TensorDict({
        ...     ("teacher", "queried"): torch.tensor([[True], [False]]),
        ...     ("mix", "source"): torch.tensor([[0], [1]]),
        ...     ("next", "reward"): torch.ones(2, 1),
        ... }, [2]))
        >>> result = tally.result()
        >>> result["interventions"], result["penalties"]
        (1, None)
    """

    def __init__(self) -> None:
        self.totals: dict[str, float | int | None] = {name: 0 for name in EPISODE_METRICS}
        self.totals["reward"] = 0.0
        self._available = {"safety_violations": True, "penalties": True}

    @classmethod
    def over(cls, batches: Iterable[TensorDictBase]) -> dict[str, float | int | None]:
        """The metrics of an episode's ``batches`` (e.g. ``collector.episode(i)``)."""
        tally = cls()
        for batch in batches:
            tally.add(batch)
        return tally.result()

    def add(self, batch: TensorDictBase) -> None:
        present = set(batch.keys(True, True))
        t = self.totals
        t["frames"] += batch.numel()
        t["interventions"] += int(batch.get(keys.TEACHER_QUERIED).sum())
        source = batch.get(keys.MIX_SOURCE)
        t["teacher_steps"] += int((source == keys.SOURCE_TEACHER).sum())
        t["learner_steps"] += int((source == keys.SOURCE_LEARNER).sum())
        t["explorer_steps"] += int((source == keys.SOURCE_EXPLORER).sum())
        reward = keys.next_key(keys.REWARD)
        if reward in present:
            t["reward"] += float(batch.get(reward).sum())
        for name, key in (("safety_violations", keys.OUT_OF_BOUNDS), ("penalties", keys.PENALTY)):
            nkey = keys.next_key(key)
            if nkey in present and self._available[name]:
                t[name] += int(batch.get(nkey).sum())
            else:
                self._available[name] = False

    def result(self) -> dict[str, float | int | None]:
        out = dict(self.totals)
        for name, ok in self._available.items():
            if not ok:
                out[name] = None
        return out


def log_row(logger, row: dict, step: int) -> None:
    """Logs every numeric value of a metrics ``row`` to a torchrl ``Logger`` at ``step``."""
    for name, value in row.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            logger.log_scalar(name, float(value), step=step)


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
            values = [r.get(name) for r in episodes]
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
    out = {}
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


def plot_fig3(rows: Iterable[dict], path: str | Path) -> Path:
    """The paper's Fig. 3: out-of-bounds, penalties and interventions per episode.

    One line per algorithm (mean across seeds, per robot), three panels, saved as a PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series: dict[str, dict[int, dict[str, list[float]]]] = {}
    for row in rows:
        robots = float(row.get("num_envs", 1) or 1)
        by_ep = series.setdefault(row["algorithm"], {}).setdefault(int(row["episode"]), {})
        for name in ("safety_violations", "penalties", "interventions"):
            value = row.get(name)
            if value not in (None, ""):
                by_ep.setdefault(name, []).append(float(value) / robots)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    titles = {
        "safety_violations": "out-of-bounds",
        "penalties": "penalties",
        "interventions": "interventions",
    }
    for ax, (name, title) in zip(axes, titles.items(), strict=True):
        for alg, by_ep in series.items():
            eps = sorted(e for e in by_ep if name in by_ep[e])
            if eps:
                ax.plot(
                    eps,
                    [sum(by_ep[e][name]) / len(by_ep[e][name]) for e in eps],
                    marker="o",
                    label=alg,
                )
        ax.set_title(f"{title} per episode")
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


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


CSV_COLUMNS = (
    "algorithm",
    "seed",
    "episode",
    "num_envs",
    *EPISODE_METRICS[:-1],
    "dataset_size",
    "loss",
    "eval_out_of_bounds",
    "eval_penalties",
    "eval_laps",
    "eval_mean_abs_dist",
    "eval_return",
)


def write_metrics_csv(rows: Iterable[dict], path: str | Path) -> Path:
    """Writes one row per (algorithm, seed, episode) with :data:`CSV_COLUMNS`."""
    import csv

    path = Path(path)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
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
