"""EpisodeRecord: every collected step of a run, appended to a memory-mapped storage on disk.

The aggregated dataset keeps only labelled rows and the observation the learner reads; the
record keeps every row of every env: the batch's keys (observations, pixels included, the
executed ``action``, who acted, the teacher's and the learner's actions and uncertainties, the
mixing probability, a human teacher's keys where there is one), the step's outcome under
``"next"`` (reward, done / terminated / truncated, penalty, out of bounds), and the record's
bookkeeping (:data:`~torchrl_upms.keys.RECORD_ENV`, ``RECORD_STEP``, ``RECORD_EPISODE``,
``RECORD_LEARNER_VERSION``; with a label rule, ``"label"`` and ``RECORD_AGGREGATED``).

Layout of ``path`` (a run's ``<checkpoint_dir>/record``): ``rows/`` is a memory-mapped
TensorDict (one ``.memmap`` file per key) of ``capacity`` rows, read through a torchrl
``TensorStorage``; ``meta.json`` says how many rows belong to complete episodes. The next
observations (``("next", key)`` for every observation key) are written only where a
trajectory may end (a done step, the last step of a batch): inside a trajectory the next
observation is the following row's. Unwritten rows cost no disk space (sparse files).

Crash consistency: the checkpoint stores :attr:`EpisodeRecord.rows` with the episode it was
written after (:class:`~torchrl_upms.trainers.run_checkpoint.RunCheckpoint`); a resumed run
calls :meth:`EpisodeRecord.rewind` with that count, so the rows of an interrupted episode are
written again, and the record equals the uninterrupted run's. The rows are in the page cache
once written (a killed process loses none); they are flushed to the disk by the kernel.

Examples:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> batch = TensorDict({
    ...     "observation": torch.randn(2, 3, 4), "action": torch.zeros(2, 3, 1),
    ...     ("next", "observation"): torch.randn(2, 3, 4),
    ...     ("next", "done"): torch.zeros(2, 3, 1, dtype=torch.bool),
    ... }, [2, 3])
    >>> record = EpisodeRecord(tempfile.mkdtemp(), capacity=12)
    >>> record.append(batch, episode=0)
    6
    >>> record.commit(0)
    >>> record.storage[torch.arange(6)]["record", "env"].flatten().tolist()
    [0, 0, 0, 1, 1, 1]
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.data import TensorStorage

from torchrl_upms import keys
from torchrl_upms.modules.discrete_actions import row_mask
from torchrl_upms.record.record_checksums import (
    APPENDS,
    META,
    append_entry,
    check_rows_files,
    verify_appends,
)

ROWS_DIR = "rows"
FORMAT = "torchrl_upms.record"
VERSION = 2  # 2: meta.json holds the checksums of every committed append
# Not recorded: torchrl's collector counters.
SKIPPED = ("collector",)
# Outcomes of the step: recorded on every row (the other "next" keys found at the root too are
# the next observations, written where a trajectory may end).
OUTCOMES = tuple(
    keys.next_key(k)
    for k in (
        keys.REWARD,
        keys.DONE,
        keys.TERMINATED,
        keys.TRUNCATED,
        keys.PENALTY,
        keys.OUT_OF_BOUNDS,
    )
)


def _key(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def split_keys(batch: TensorDictBase) -> tuple[list[tuple], list[tuple]]:
    """The keys a record stores of ``batch``: ``(every row's, the next observations')``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.zeros(2, 1), ("next", "observation"):
        ...     torch.zeros(2, 1), ("next", "reward"): torch.zeros(2, 1)}, [2])
        >>> split_keys(td)
        ([('observation',), ('next', 'reward')], [('next', 'observation')])
    """
    leaves = [_key(k) for k in batch.keys(True, True)]
    root = {k for k in leaves if k[0] != "next"}
    rows, nexts = [], []
    for k in leaves:
        if k[0] in SKIPPED:
            continue
        if k[0] == "next" and k[1:] in root and k not in OUTCOMES:
            nexts.append(k)
        else:
            rows.append(k)
    return rows, nexts


def write_json(path: Path, value: dict) -> None:
    """Writes ``value`` to ``path`` atomically (a temporary file renamed over it)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=1))
    os.replace(tmp, path)


class EpisodeRecord:
    """Appends every collected row of a run to ``path/rows`` (memory-mapped, on disk).

    Args:
        path: the record's directory (created at the first write).
        capacity: the rows to allocate (a run's ``episodes * horizon * num_envs``); the
            storage grows (copied) if more come.
        label_rule: a :class:`~torchrl_upms.trainers.aggregation.LabelRule` (anything with
            ``select(flat_batch) -> (teacher_rows, self_rows)``): then ``"label"`` (the
            aggregated label, zeros elsewhere) and ``RECORD_AGGREGATED`` are recorded too.
        info: extra values for ``meta.json`` (the algorithm, the seed, the env's frame rate).
    """

    def __init__(
        self,
        path: str | Path,
        capacity: int,
        *,
        label_rule: Any = None,
        info: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"EpisodeRecord capacity must be an int >= 1, got {capacity!r}.")
        self.path = Path(path)
        self.capacity = capacity
        self.label_rule = label_rule
        self.info = dict(info or {})
        self.rows = 0  # rows written (a checkpoint stores it)
        self._td: TensorDictBase | None = None
        self._keys: tuple[list[tuple], list[tuple]] | None = None
        self._episode: int | None = None
        self._step = 0
        self._appends: list[dict[str, Any]] = []  # meta.json's, one per commit
        self._committed = 0  # the rows the appends cover

    @property
    def storage(self) -> TensorStorage:
        """The rows as a torchrl ``TensorStorage`` over the memory-mapped TensorDict."""
        if self._td is None:
            raise RuntimeError(f"The record at {self.path} has no rows yet.")
        return TensorStorage(self._td, max_size=self._td.shape[0])

    def append(self, batch: TensorDictBase, episode: int) -> int:
        """Writes every row of ``batch`` (``[*envs, steps]``) collected in ``episode``;
        returns how many."""
        if self._episode != episode:
            self._episode, self._step = episode, 0
        envs = batch.reshape(-1, batch.shape[-1]) if batch.ndim > 1 else batch.unsqueeze(0)
        num_envs, steps = envs.shape
        n = num_envs * steps
        rows = self._rows(envs, episode)
        if self._td is None and self.rows == 0:
            self._create(rows, envs)
        elif self._td is None:
            raise RuntimeError(f"The record at {self.path} was not rewound before appending.")
        assert self._td is not None and self._keys is not None  # made above, or rewound
        self._check_keys(envs)
        if self.rows + n > self._td.shape[0]:
            self._grow(self.rows + n)
        start = self.rows
        for key, value in rows.items(True, True):
            self._td.get(key)[start : start + n] = value
        # Where a trajectory may end (done, or the batch's last step): the next observations.
        done = envs.get(keys.next_key(keys.DONE), None)
        ends = torch.zeros(num_envs, steps, dtype=torch.bool)
        ends[:, -1] = True
        if done is not None:
            ends |= done.reshape(num_envs, steps).cpu()
        where = start + ends.reshape(-1).nonzero().squeeze(-1)
        flat_ends = ends.reshape(-1)
        for key in self._keys[1]:
            value = envs.get(key).reshape(n, *envs.get(key).shape[2:])
            self._td.get(key)[where] = value[flat_ends].cpu()
        self.rows += n
        self._step += steps
        return n

    def _rows(self, envs: TensorDictBase, episode: int) -> TensorDict:
        num_envs, steps = envs.shape
        n = num_envs * steps
        row_keys, _ = split_keys(envs) if self._keys is None else self._keys
        flat = envs.reshape(-1)
        out = TensorDict({k: flat.get(k).cpu() for k in row_keys}, batch_size=[n])
        env = torch.arange(num_envs).repeat_interleave(steps)
        step = (self._step + torch.arange(steps)).repeat(num_envs)
        out.set(keys.RECORD_ENV, env.unsqueeze(-1))
        out.set(keys.RECORD_STEP, step.unsqueeze(-1))
        out.set(keys.RECORD_EPISODE, torch.full((n, 1), int(episode)))
        out.set(keys.RECORD_LEARNER_VERSION, torch.full((n, 1), int(episode) - 1))
        if self.label_rule is not None:
            teacher, self_rows = (m.cpu() for m in self.label_rule.select(flat))
            learner = flat.get(keys.LEARNER_ACTION).cpu()
            label = torch.where(
                row_mask(teacher, teacher.shape, learner),
                flat.get(keys.TEACHER_ACTION).cpu(),
                learner,
            )
            label = label.float() if label.is_floating_point() else label  # a discrete: its dtype
            kept = (teacher | self_rows).unsqueeze(-1)
            out.set(keys.LABEL, label * row_mask(kept, teacher.shape, label))
            out.set(keys.RECORD_AGGREGATED, kept)
        return out

    def _create(self, rows: TensorDict, envs: TensorDictBase) -> None:
        self._keys = split_keys(envs)
        template = rows[:1].clone()
        for key in self._keys[1]:
            value = envs.get(key)
            template.set(key, value.reshape(-1, *value.shape[2:])[:1].cpu().clone())
        folder = self.path / ROWS_DIR
        if folder.exists():  # a record of an earlier, not resumed run
            shutil.rmtree(folder)
        self.path.mkdir(parents=True, exist_ok=True)
        self._appends, self._committed = [], 0
        size = max(self.capacity, rows.shape[0])
        self._td = template.expand(size).memmap_like(folder, num_threads=0)

    def _check_keys(self, envs: TensorDictBase) -> None:
        assert self._keys is not None  # set with the rows
        have = {_key(k) for k in envs.keys(True, True)}
        missing = [k for k in self._keys[0] + self._keys[1] if k not in have]
        if missing:
            raise KeyError(f"The batch lacks the keys {missing} of the record at {self.path}.")

    def _grow(self, needed: int) -> None:
        assert self._td is not None  # grown only once made
        size = max(needed, 2 * self._td.shape[0])
        tmp = self.path / (ROWS_DIR + ".grow")
        if tmp.exists():
            shutil.rmtree(tmp)
        grown = self._td[:1].clone().expand(size).memmap_like(tmp, num_threads=0)
        for key, value in self._td.items(True, True):
            grown.get(key)[: value.shape[0]] = value
        del grown
        self._td = None
        folder = self.path / ROWS_DIR
        shutil.rmtree(folder)
        os.replace(tmp, folder)
        self._td = TensorDict.load_memmap(folder)

    def commit(self, episode: int) -> None:
        """Writes ``meta.json``: the rows so far belong to complete episodes up to
        ``episode`` (called after the checkpoint of ``episode`` is written), with the
        checksums of the rows appended since the last commit
        (:mod:`~torchrl_upms.record.record_checksums`)."""
        meta = {"format": FORMAT, "version": VERSION, "rows": self.rows, "episode": episode}
        if self._keys is not None:
            meta["next_keys"] = [list(k) for k in self._keys[1]]
        if self._td is not None and self.rows > self._committed:
            entry = append_entry(self._td, self._committed, self.rows, episode=episode)
            self._appends.append(entry)
            self._committed = self.rows
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.path / META, {**meta, APPENDS: self._appends, **self.info})

    def rewind(self, rows: int) -> None:
        """Continues after the first ``rows`` rows (a resumed run: the count its checkpoint
        stored); the rows after them are written again. The committed rows kept are checked
        against their checksums first (:class:`~torchrl_upms.record.record_checksums.
        RecordDamagedError`, the file named)."""
        folder = self.path / ROWS_DIR
        self._appends, self._committed = [], 0
        if rows > 0:
            check_rows_files(folder)
            self._td = TensorDict.load_memmap(folder)
            meta = json.loads((self.path / META).read_text()) if (self.path / META).exists() else {}
            kept = [e for e in meta.get(APPENDS, []) if e["end"] <= rows]
            if APPENDS in meta:
                end = kept[-1]["end"] if kept else 0
                verify_appends(self._td, {"rows": end, APPENDS: kept}, self.path)
                self._appends, self._committed = kept, end
            nexts = meta.get("next_keys")
            if nexts is None:
                nexts = [k for k in map(_key, self._td.keys(True, True)) if k[0] == "next"]
                nexts = [k for k in nexts if k not in OUTCOMES]
            nexts = [tuple(k) for k in nexts]
            written = [k for k in map(_key, self._td.keys(True, True)) if k not in nexts]
            row_keys = [k for k in written if k[0] != "record" and k != _key(keys.LABEL)]
            self._keys = (row_keys, nexts)
        self.rows = rows
        self._episode = None
