"""Demonstrations in: labelled rows from a LeRobot v3.0 directory, a Minari dataset or a
run's episode record, ready to seed a run's aggregated set.

What becomes the label (``label=``):

- ``"aggregated"``: the rows the source run aggregated, with their labels (this library's
  records and exports): the source's own training set, self-labels included
  (``"label_source"`` 1 where the row was not queried);
- ``"teacher"``: every row where the teacher gave its action (queried), that action;
- ``"intervention"``: every row the teacher was in control of, the executed action (LeRobot's
  DAgger and HIL-SERL data mark them);
- ``"executed"``: every row, the executed action (plain demonstrations);
- ``"auto"`` (the default): the first of these the source has the columns for.

The rows come in the source's order (a record's write order, kept by this library's exports:
a run seeded from another's episode 0 aggregates the same rows in the same order), their
``"episode"`` the source's episode (:mod:`~torchrl_upms.data.demo_sources`). Pass them to
``InteractiveTrainer(..., demonstrations=rows)``, which checks them against the env's specs;
with ``skip_first_episode=True`` they stand in for the teacher-only episode 0.

Examples:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms.record.episodes import EpisodeRecord
    >>> from torchrl_upms.trainers.aggregation import LabelRule
    >>> batch = TensorDict({
    ...     "observation": torch.randn(1, 4, 3), "action": torch.ones(1, 4, 2),
    ...     ("teacher", "action"): torch.ones(1, 4, 2),
    ...     ("learner", "action"): torch.zeros(1, 4, 2),
    ...     ("teacher", "queried"): torch.tensor([[True, True, False, False]])[..., None],
    ...     ("mix", "source"): torch.tensor([[0, 0, 1, 1]])[..., None],
    ...     ("next", "observation"): torch.randn(1, 4, 3),
    ...     ("next", "done"): torch.zeros(1, 4, 1, dtype=torch.bool),
    ... }, [1, 4])
    >>> path = tempfile.mkdtemp()
    >>> writer = EpisodeRecord(path, capacity=4, label_rule=LabelRule())
    >>> _ = writer.append(batch, episode=0)
    >>> writer.commit(0)
    >>> rows = load_demonstrations(path, ["observation"])
    >>> len(rows), rows["label"].tolist()
    (2, [[1.0, 1.0], [1.0, 1.0]])
    >>> len(load_demonstrations(path, ["observation"], label="executed"))
    4
    >>> load_demonstrations(path, ["observation"], label="best")
    Traceback (most recent call last):
    ...
    ValueError: Unknown label 'best'; the choices are ('auto', 'aggregated', 'teacher', 'intervention', 'executed').
"""  # noqa: E501

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import torch
from tensordict import NestedKey, TensorDict

from torchrl_upms import keys
from torchrl_upms.data.demo_sources import read_frames

LABELS = ("auto", "aggregated", "teacher", "intervention", "executed")
# The frames' columns each label choice reads (besides the observations and "action").
NEEDS = {
    "aggregated": ("aggregated", "label"),
    "teacher": ("queried", "teacher_action"),
    "intervention": ("intervention",),
    "executed": (),
}


def _flag(value: torch.Tensor) -> torch.Tensor:
    return value.reshape(value.shape[0], -1)[:, 0].bool()


def load_demonstrations(
    path: str | Path,
    obs_keys: Sequence[NestedKey],
    *,
    label: str = "auto",
    episodes: Sequence[int] | None = None,
    key_map: Mapping[NestedKey, str] | None = None,
) -> TensorDict:
    """The labelled rows of the demonstrations at ``path``: a TensorDict ``[N]`` with
    ``obs_keys``, ``"label"``, ``"label_source"`` and ``"episode"``.

    Args:
        path: a LeRobot v3.0 directory, a Minari dataset (its directory, or a datasets root
            holding one), or a run's record (its checkpoint directory or ``record`` folder).
        obs_keys: the observation keys the learner reads (``learner.in_keys``).
        label: what becomes the label (see the module's docs).
        episodes: keep only the rows of these source episodes (e.g. ``[0]``).
        key_map: a learner key -> the source's feature or entry, where the names differ.

    Raises:
        FileNotFoundError: nothing readable at ``path`` (what was looked for named).
        KeyError: an observation the source lacks (the key and what it holds named).
        ValueError: an unknown ``label``, one the source has no columns for, or no row left.
    """
    if label not in LABELS:
        raise ValueError(f"Unknown label {label!r}; the choices are {LABELS}.")
    obs_keys = [obs_keys] if isinstance(obs_keys, str) else list(obs_keys)
    kind, frames = read_frames(path, obs_keys, key_map)
    if label == "auto":
        label = next(c for c in NEEDS if all(n in frames for n in NEEDS[c]))
    missing = [n for n in NEEDS[label] if n not in frames]
    if missing:
        have = [c for c in NEEDS if all(n in frames for n in NEEDS[c])]
        raise ValueError(
            f"label={label!r} reads the source's {missing}, which the {kind} at {path} lacks; "
            f"it supports {have}."
        )
    n = frames["action"].shape[0]
    source = torch.zeros(n, dtype=torch.long)
    if label == "aggregated":
        keep, target = _flag(frames["aggregated"]), frames["label"]
        if "queried" in frames:
            source = (~_flag(frames["queried"])).long()
    elif label == "teacher":
        keep, target = _flag(frames["queried"]), frames["teacher_action"]
    elif label == "intervention":
        keep, target = _flag(frames["intervention"]), frames["action"]
    else:
        keep, target = torch.ones(n, dtype=torch.bool), frames["action"]
    if episodes is not None:
        keep &= torch.isin(frames["episode"], torch.as_tensor(list(episodes), dtype=torch.long))
    order = torch.argsort(frames["order"], stable=True)
    order = order[keep[order]]
    if len(order) == 0:
        raise ValueError(
            f"No demonstration row at {path} with label={label!r}, episodes={episodes}."
        )
    rows = TensorDict({k: frames["obs", k][order] for k in obs_keys}, batch_size=[len(order)])
    target = target[order]  # a discrete action keeps its integer encoding
    rows.set(keys.LABEL, target.float() if target.is_floating_point() else target)
    rows.set(keys.LABEL_SOURCE, source[order].unsqueeze(-1))
    rows.set(keys.EPISODE, frames["episode"][order].unsqueeze(-1))
    return rows
