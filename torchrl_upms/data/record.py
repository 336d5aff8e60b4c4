"""Reading a run's episode record: its steps, and its trajectories.

A run with ``checkpoint_dir`` writes every collected step to ``<checkpoint_dir>/record``
(:class:`~torchrl_upms.record.episodes.EpisodeRecord`). :func:`load_record` opens it (read
only the rows of complete episodes, as ``meta.json`` counts them), after checking every file.

A trajectory (:meth:`Record.trajectories`) is one env's steps of one protocol episode, split
after every done step: a TensorDict ``[T]`` holding the recorded keys and, for every
observation key ``k``, ``("next", k)`` for all ``T`` steps (the following row's observation
inside the trajectory, the recorded next observation at its end): the ``T + 1`` observations
an exporter needs are ``k`` and ``("next", k)[-1]``; :func:`trajectory_summary` tells where it
comes from and tallies it as ``metrics.csv`` tallies an episode.

Examples:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms.record.episodes import EpisodeRecord
    >>> obs = torch.arange(12.0).reshape(2, 6, 1)
    >>> done = torch.zeros(2, 6, 1, dtype=torch.bool)
    >>> done[0, 2] = True  # env 0's first trajectory ends at its step 2
    >>> batch = TensorDict({"observation": obs, ("next", "observation"): obs + 0.5,
    ...                     ("next", "done"): done}, [2, 6])
    >>> path = tempfile.mkdtemp()
    >>> writer = EpisodeRecord(path, capacity=12)
    >>> _ = writer.append(batch, episode=0)
    >>> writer.commit(0)
    >>> record = load_record(path)
    >>> [len(t) for t in record.trajectories()]
    [3, 3, 6]
    >>> first = next(iter(record.trajectories()))
    >>> first["next", "observation"].flatten().tolist()
    [1.0, 2.0, 2.5]
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from torchrl_upms import keys
from torchrl_upms.record.episodes import FORMAT, META, ROWS_DIR, check_rows_files
from torchrl_upms.record.record_checksums import verify_appends
from torchrl_upms.trainers.tally import EpisodeTally


def record_dir(path: str | Path) -> Path:
    """The record's directory: ``path`` itself, or ``path/record`` (a run's checkpoint
    directory)."""
    path = Path(path)
    if not (path / META).is_file() and (path / "record").is_dir():
        return path / "record"
    return path


class Record:
    """A run's episode record, opened for reading (see :func:`load_record`).

    Attributes:
        path: the record's directory.
        meta: its ``meta.json`` (rows, last complete episode, algorithm, seed, fps, ...).
        next_keys: the next-observation keys (``("next", k)``), written at trajectory ends.
    """

    def __init__(self, path: Path, meta: dict[str, Any], rows: TensorDictBase) -> None:
        self.path, self.meta = path, meta
        self.next_keys = [tuple(k) for k in meta.get("next_keys", [])]
        self._rows = rows[: int(meta["rows"])]

    def __len__(self) -> int:
        return self._rows.shape[0]

    @property
    def observation_keys(self) -> list[tuple[str, ...]]:
        """The observation keys (those with a next observation), e.g. ``("pixels",)``."""
        return [k[1:] for k in self.next_keys]

    def steps(self) -> TensorDictBase:
        """Every recorded row in write order (memory-mapped; no next observations)."""
        return self._rows.exclude(*self.next_keys)

    def trajectory_indices(self) -> list[torch.Tensor]:
        """The rows of every trajectory, in order of (episode, env, step)."""
        n = len(self)
        if n == 0:
            return []
        rows = self._rows
        episode, env, step = (
            rows.get(k).reshape(-1).long()
            for k in (keys.RECORD_EPISODE, keys.RECORD_ENV, keys.RECORD_STEP)
        )
        span_step, span_env = int(step.max()) + 1, int(env.max()) + 1
        order = torch.argsort((episode * span_env + env) * span_step + step, stable=True)
        done_key = keys.next_key(keys.DONE)
        done = rows.get(done_key).reshape(-1)[order] if done_key in rows.keys(True) else None
        ends = torch.zeros(n, dtype=torch.bool)
        ends[-1] = True
        ends[:-1] = (episode[order][1:] != episode[order][:-1]) | (
            env[order][1:] != env[order][:-1]
        )
        if done is not None:
            ends |= done.bool()
        cuts = (ends.nonzero().squeeze(-1) + 1).tolist()
        return list(torch.tensor_split(order, cuts[:-1]))

    def trajectory(self, index: torch.Tensor) -> TensorDict:
        """The rows ``index`` of one trajectory, in memory, with ``("next", k)`` complete."""
        out = self._rows.exclude(*self.next_keys)[index].clone()
        for key in self.next_keys:
            obs = self._rows.get(key[1:])
            nxt = torch.cat([obs[index[1:]], self._rows.get(key)[index[-1:]]])
            out.set(key, nxt.clone())
        return out

    def trajectories(self) -> Iterator[TensorDict]:
        """Every trajectory (one env's steps of one episode, split after done steps)."""
        for index in self.trajectory_indices():
            yield self.trajectory(index)


def load_record(path: str | Path) -> Record:
    """Opens the record at ``path`` (a record directory or a run's checkpoint directory).

    Raises:
        FileNotFoundError: ``meta.json`` or a rows file is missing (named).
        ValueError: a file is truncated or damaged (named), or ``meta.json`` is not a record's;
            :class:`~torchrl_upms.record.record_checksums.RecordDamagedError` where a
            committed row differs from its checksum, or the row count from the appends.
    """
    path = record_dir(path)
    meta_file = path / META
    if not meta_file.is_file():
        raise FileNotFoundError(f"No episode record at {path}: {meta_file} is missing.")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"The record's {meta_file} is damaged: {err}.") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{meta_file} is not an episode record's (format {meta.get('format')}).")
    folder = path / ROWS_DIR
    if int(meta["rows"]) == 0:
        verify_appends(None, meta, path)
        return Record(path, meta, TensorDict({}, batch_size=[0]))
    check_rows_files(folder)
    rows = TensorDict.load_memmap(folder)
    if rows.shape[0] < int(meta["rows"]):
        raise ValueError(
            f"{meta_file} counts {meta['rows']} rows but {folder} holds {rows.shape[0]}."
        )
    verify_appends(rows, meta, path)  # every committed row against its checksum
    return Record(path, meta, rows)


def trajectory_summary(trajectory: TensorDictBase) -> dict[str, Any]:
    """Where ``trajectory`` (one of :meth:`Record.trajectories`) comes from (env, episode,
    first step, the learner version that acted, whether it ended done) and its counts
    (:class:`~torchrl_upms.trainers.tally.EpisodeTally`'s, as ``metrics.csv`` has them;
    ``None`` where the env has no such signal).

    Examples:
        >>> t = TensorDict({keys.MIX_SOURCE: torch.tensor([[0], [1], [1]]),
        ...                 keys.TEACHER_QUERIED: torch.tensor([[True], [True], [False]]),
        ...                 keys.RECORD_STEP: torch.tensor([[4], [5], [6]])}, [3])
        >>> s = trajectory_summary(t)
        >>> s["steps"], s["first_step"], s["teacher_steps"], s["learner_steps"]
        (3, 4, 1, 2)
        >>> s["interventions"], s["safety_violations"]
        (2, None)
    """
    tally = EpisodeTally.over([trajectory])
    out: dict[str, Any] = {"steps": trajectory.shape[0], **tally}
    for name, key in (
        ("env", keys.RECORD_ENV),
        ("episode", keys.RECORD_EPISODE),
        ("first_step", keys.RECORD_STEP),
        ("learner_version", keys.RECORD_LEARNER_VERSION),
    ):
        out[name] = int(trajectory.get(key)[0]) if key in trajectory.keys(True, True) else None
    done = keys.next_key(keys.DONE)
    out["done"] = bool(trajectory.get(done)[-1]) if done in trajectory.keys(True, True) else None
    return out
