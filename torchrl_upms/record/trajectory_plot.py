"""One recorded trajectory drawn: who acted, the uncertainties, the teacher probability, the
violations and the path.

A trajectory is one env's steps of one protocol episode, a TensorDict ``[T]`` as
:meth:`~torchrl_upms.data.record.Record.trajectory` gives it. :func:`plot_trajectory` draws it
with matplotlib's object API (no ``pyplot``, no backend switch); a key the trajectory lacks
leaves its panel empty, marked "not recorded". Its camera frames:
:mod:`~torchrl_upms.record.trajectory_video`.

Examples:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms import keys
    >>> t = TensorDict({
    ...     keys.MIX_SOURCE: torch.tensor([[0], [0], [1], [2], [1]]),
    ...     keys.TEACHER_UNCERTAINTY: torch.tensor([[0.0], [0.1], [float("inf")], [0.2], [0.0]]),
    ...     keys.LEARNER_UNCERTAINTY: torch.full((5, 1), 0.05),
    ...     keys.MIX_P_TEACHER: torch.tensor([[1.0], [0.8], [0.1], [0.0], [0.2]]),
    ...     ("next", "out_of_bounds"): torch.tensor([[False]] * 4 + [[True]]),
    ...     ("robot", "pose"): torch.rand(5, 3),
    ... }, [5])
    >>> path = plot_trajectory(t, tempfile.mkdtemp() + "/t.png", position_key=("robot", "pose"))
    >>> path.read_bytes()[:8] == b"\\x89PNG\\r\\n\\x1a\\n"
    True
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase

from torchrl_upms import keys

# Who acted: MIX_SOURCE value -> (name, colour).
SOURCES = {
    keys.SOURCE_TEACHER: ("teacher", "tab:blue"),
    keys.SOURCE_LEARNER: ("learner", "tab:green"),
    keys.SOURCE_EXPLORER: ("explorer", "tab:orange"),
}
VIOLATION = keys.next_key(keys.OUT_OF_BOUNDS)
PENALTY = keys.next_key(keys.PENALTY)


def _values(trajectory: TensorDictBase, key: NestedKey) -> torch.Tensor | None:
    """``key`` as a float ``[T]`` (its first column), or None where it is not recorded."""
    if key not in trajectory.keys(True, True):
        return None
    value = trajectory.get(key)
    return value.reshape(value.shape[0], -1)[:, 0].float()


def source_runs(source: torch.Tensor) -> list[tuple[int, int, int]]:
    """The runs of equal ``source`` values: ``(first step, length, source)`` each.

    Examples:
        >>> source_runs(torch.tensor([0, 0, 1, 1, 1, 2, 0]))
        [(0, 2, 0), (2, 3, 1), (5, 1, 2), (6, 1, 0)]
    """
    source = source.reshape(-1)
    if source.numel() == 0:
        return []
    starts = [0, *((source[1:] != source[:-1]).nonzero().reshape(-1) + 1).tolist()]
    ends = [*starts[1:], source.numel()]
    return [(s, e - s, int(source[s])) for s, e in zip(starts, ends, strict=True)]


def _not_recorded(ax, what: str) -> None:
    ax.text(
        0.5,
        0.5,
        f"{what}: not recorded",
        ha="center",
        va="center",
        transform=ax.transAxes,
        color="grey",
    )


def _who_acted(ax, trajectory: TensorDictBase, steps: torch.Tensor) -> None:
    from matplotlib.patches import Patch

    source = _values(trajectory, keys.MIX_SOURCE)
    if source is None:
        _not_recorded(ax, "who acted")
    else:
        for code, (name, colour) in SOURCES.items():
            bars = [
                (float(steps[s]) - 0.5, n) for s, n, c in source_runs(source.long()) if c == code
            ]
            ax.broken_barh(bars, (0, 1), facecolors=colour, label=name)
        handles = [Patch(color=c, label=n) for n, c in SOURCES.values()]
        ax.legend(handles=handles, loc="upper left", ncols=3, fontsize=8)
    penalty = _values(trajectory, PENALTY)
    if penalty is not None and penalty.any():
        hit = steps[penalty.bool()]
        ax.plot(hit, [1.1] * len(hit), "v", color="tab:purple", label="penalty")
    ax.set_ylim(0, 1.4)
    ax.set_yticks([])
    ax.set_title("who acted")


def _uncertainties(ax, trajectory: TensorDictBase, steps: torch.Tensor) -> None:
    drawn = False
    for key, label, colour in (
        (keys.TEACHER_UNCERTAINTY, "U_T", "tab:blue"),
        (keys.LEARNER_UNCERTAINTY, "U_L", "tab:green"),
    ):
        value = _values(trajectory, key)
        if value is None:
            continue
        drawn = True
        finite = value.isfinite()
        ax.plot(steps, torch.where(finite, value, torch.nan), color=colour, label=label)
        if not finite.all():  # inf: not attending, marked on the top edge
            ax.plot(
                steps[~finite],
                [1.0] * int((~finite).sum()),
                "^",
                color=colour,
                transform=ax.get_xaxis_transform(),
                clip_on=False,
                label=f"{label} = inf",
            )
    if not drawn:
        _not_recorded(ax, "uncertainties")
    else:
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.legend(loc="best", fontsize=8)
    ax.set_title("uncertainties")


def _p_teacher(ax, trajectory: TensorDictBase, steps: torch.Tensor) -> None:
    value = _values(trajectory, keys.MIX_P_TEACHER)
    if value is None:
        _not_recorded(ax, "teacher probability")
    else:
        ax.step(steps, value, where="mid", color="tab:blue")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("teacher probability")
    ax.set_xlabel("step")


def _path(ax, trajectory: TensorDictBase, position_key: NestedKey) -> None:
    where = trajectory.get(position_key)[:, :2].float()
    following = keys.next_key(position_key)
    if following in trajectory.keys(True, True):  # the position after the last step
        where = torch.cat([where, trajectory.get(following)[-1:, :2].float()])
    ax.plot(where[:, 0], where[:, 1], color="lightgrey", zorder=1)
    source = _values(trajectory, keys.MIX_SOURCE)
    if source is None:
        ax.scatter(where[:-1, 0], where[:-1, 1], s=12, color="black", zorder=2)
    else:
        acted = where[: len(source)]  # the position each step started from
        for code, (name, colour) in SOURCES.items():
            mine = source == code
            if mine.any():
                ax.scatter(acted[mine, 0], acted[mine, 1], s=12, color=colour, label=name, zorder=2)
        ax.legend(fontsize=8)
    ax.plot(where[:1, 0], where[:1, 1], "k*", markersize=10)  # the start
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("path, coloured by who drove")


def check_trajectory(trajectory: TensorDictBase) -> None:
    """Raises ``ValueError`` unless ``trajectory`` is a TensorDict ``[T]`` with ``T >= 1``."""
    if trajectory.ndim != 1 or trajectory.shape[0] == 0:
        raise ValueError(
            f"A trajectory must be a non-empty TensorDict [T], got batch size "
            f"{tuple(trajectory.shape)}."
        )


def plot_trajectory(
    trajectory: TensorDictBase,
    path: str | Path,
    *,
    position_key: NestedKey | None = None,
    title: str | None = None,
) -> Path:
    """Draws ``trajectory`` per step and saves it to ``path`` (its suffix picks the format).

    Panels: who acted (the mix source as coloured bands: teacher, learner, explorer; penalty
    steps marked), ``U_T`` and ``U_L`` (``inf``: the teacher not attending, marked on the top
    edge), the teacher probability; out-of-bounds steps are red lines across them. With
    ``position_key`` (a ``[T, >= 2]`` pose, e.g. the lane env's ``("robot", "pose")``), the
    path too, its points coloured by who drove.

    Raises:
        ValueError: ``trajectory`` is not ``[T]`` with ``T >= 1``.
        KeyError: ``position_key`` is given but not in ``trajectory``.
    """
    from matplotlib.figure import Figure

    check_trajectory(trajectory)
    if position_key is not None and position_key not in trajectory.keys(True, True):
        raise KeyError(f"position_key {position_key!r} is not in the trajectory.")
    steps = _values(trajectory, keys.RECORD_STEP)
    steps = torch.arange(trajectory.shape[0]).float() if steps is None else steps
    layout: list[Any] = [["who"], ["u"], ["p"]]
    if position_key is not None:
        layout = [[row[0], "path"] for row in layout]
    fig = Figure(figsize=(13 if position_key is not None else 9, 7))
    axes = fig.subplot_mosaic(layout, width_ratios=[2, 1] if position_key is not None else None)
    for name in ("u", "p"):
        axes[name].sharex(axes["who"])
    _who_acted(axes["who"], trajectory, steps)
    _uncertainties(axes["u"], trajectory, steps)
    _p_teacher(axes["p"], trajectory, steps)
    violation = _values(trajectory, VIOLATION)
    if violation is not None:
        for step in steps[violation.bool()].tolist():
            for name in ("who", "u", "p"):
                axes[name].axvline(step, color="red", linewidth=1.5, alpha=0.8)
    for name in ("who", "u", "p"):
        axes[name].grid(alpha=0.3)
    if position_key is not None:
        _path(axes["path"], trajectory, position_key)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)  # the Agg canvas: no GUI backend, none switched
    return path
