"""The aggregated dataset (DAgger's ``D``) on a torchrl replay buffer, and the label rules.

Every collected batch goes through a :class:`LabelRule`, which picks the rows to keep and
their label: the teacher's action where it was queried (or, for rules that aggregate only
teacher-controlled steps, where it acted), and with self-labelling the learner's mean action
where no teacher label exists and the learner was in control. Stored rows hold the
observation keys, ``"label"``, ``"label_source"`` (0 teacher, 1 self-label) and ``"episode"``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.data import (
    LazyMemmapStorage,
    LazyTensorStorage,
    SamplerWithoutReplacement,
    TensorDictReplayBuffer,
)

from torchrl_upms import keys
from torchrl_upms._utils.compat import storage_tensordict
from torchrl_upms.config import STORAGES
from torchrl_upms.contracts import IntermittentTeacher
from torchrl_upms.modules.discrete_actions import row_mask

TEACHER_LABEL_RULES = ("queried", "acting")
# A fresh sampler's state (no order drawn), from its public state_dict(): loading it makes the
# buffer's sampler forget the order it drew for an epoch nobody reads.
EMPTY_SAMPLER = SamplerWithoutReplacement(drop_last=False).state_dict()


@dataclass(frozen=True)
class LabelRule:
    """Which collected rows are aggregated, and with which label.

    Args:
        teacher: ``"queried"``: every row where the teacher gave its action (in control, or
            attentive); ``"acting"``: only rows where the teacher was in control (AggreVaTe,
            HG-DAgger). Either way, a row the rule holds out for its own model
            (``("mix", "held_out")``, SafeDAgger's share of the demonstrations) is not kept.
        self_label: also aggregate ``(s, learner mean action)`` where no teacher label exists
            and the learner was in control (the ``-SL`` variants); not on a fleet's idle
            robot (``("fleet", "idle")``: it executed a no-op).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> batch = TensorDict({
        ...     ("teacher", "queried"): torch.tensor([[True], [False], [False]]),
        ...     ("mix", "source"): torch.tensor([[0], [1], [2]]),
        ... }, [3])
        >>> teacher_rows, self_rows = LabelRule(self_label=True).select(batch)
        >>> teacher_rows.tolist(), self_rows.tolist()
        ([True, False, False], [False, True, False])
    """

    teacher: Literal["queried", "acting"] = "queried"
    self_label: bool = False

    def __post_init__(self) -> None:
        if self.teacher not in TEACHER_LABEL_RULES:
            raise ValueError(f"teacher={self.teacher!r} is not one of {TEACHER_LABEL_RULES}.")

    def select(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Bool masks ``[*B]``: rows with a teacher label, rows with a self-label."""
        for key in (keys.TEACHER_QUERIED, keys.MIX_SOURCE):
            if key not in batch.keys(True, True):
                raise KeyError(f"The label rule reads {key!r}, which the batch lacks.")
        queried = batch.get(keys.TEACHER_QUERIED).reshape(batch.batch_size)
        source = batch.get(keys.MIX_SOURCE).reshape(batch.batch_size)
        teacher = queried if self.teacher == "queried" else queried & (source == 0)
        held_out = batch.get(keys.MIX_HELD_OUT, None)
        if held_out is not None:
            teacher = teacher & ~held_out.reshape(batch.batch_size)
        self_rows = ~queried & (source == keys.SOURCE_LEARNER)
        idle = batch.get(keys.FLEET_IDLE, None)  # a fleet's robot waiting for its reset
        if idle is not None:
            self_rows = self_rows & ~idle.reshape(batch.batch_size)
        if not self.self_label:
            self_rows = torch.zeros_like(self_rows)
        return teacher, self_rows


class AggregatedDataset:
    """The aggregated ``(observation, label)`` rows: a thin ``TensorDictReplayBuffer``.

    Training epochs come from the buffer's ``SamplerWithoutReplacement(drop_last=False)`` with
    a seeded generator: one shuffled pass over every row per epoch, the last minibatch smaller.
    The sampler draws the next epoch's order as soon as one ends; :meth:`epochs` rewinds the
    generator past the order nobody reads after the last epoch, so a training phase draws
    exactly one permutation per epoch (and a run's shuffles do not depend on how its phases
    are split).

    Args:
        obs_keys: the observation keys the learner reads (stored with each row).
        max_size: the capacity in rows (allocated at the first write).
        label_rule: the :class:`LabelRule`.
        storage: ``"memory"`` (``LazyTensorStorage``) or ``"memmap"`` (``LazyMemmapStorage``,
            on disk under ``scratch_dir``).
        scratch_dir: where a memmap storage lives.
        seed: the seed of the shuffling generator used by :meth:`epochs`.
        device: where the minibatches go (the learner's device): a memory storage lives
            there; a memmap storage stays on disk and its minibatches are moved.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> data = AggregatedDataset(["observation"], max_size=100)
        >>> batch = TensorDict({
        ...     "observation": torch.randn(4, 3),
        ...     ("teacher", "queried"): torch.tensor([[True], [True], [False], [False]]),
        ...     ("teacher", "action"): torch.ones(4, 2),
        ...     ("learner", "action"): torch.zeros(4, 2),
        ...     ("mix", "source"): torch.tensor([[0], [1], [1], [0]]),
        ... }, [4])
        >>> data.extend(batch, episode=0)
        2
        >>> [b["label"].shape for b in data.epochs(1, batch_size=1)]
        [torch.Size([1, 2]), torch.Size([1, 2])]
    """

    def __init__(
        self,
        obs_keys: Sequence[NestedKey],
        max_size: int,
        *,
        label_rule: LabelRule | None = None,
        storage: Literal["memory", "memmap"] = "memory",
        scratch_dir: str | Path | None = None,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        if storage not in STORAGES:
            raise ValueError(f"storage={storage!r} is not one of {STORAGES}.")
        if not isinstance(max_size, int) or max_size < 1:
            raise ValueError(f"AggregatedDataset max_size must be an int >= 1, got {max_size!r}.")
        self.obs_keys = [obs_keys] if isinstance(obs_keys, str) else list(obs_keys)
        self.label_rule = label_rule or LabelRule()
        self.max_size = int(max_size)
        self.device = torch.device(device)
        if storage == "memory":
            store = LazyTensorStorage(self.max_size, device=self.device)
        else:
            store = LazyMemmapStorage(self.max_size, scratch_dir=scratch_dir)
        self.generator = torch.Generator().manual_seed(seed)
        self.buffer = TensorDictReplayBuffer(
            storage=store,
            sampler=SamplerWithoutReplacement(drop_last=False),
            generator=self.generator,
        )

    def __len__(self) -> int:
        return len(self.buffer)

    def rows(self, batch: TensorDictBase, episode: int) -> TensorDictBase:
        """The labelled rows ``batch`` contributes under the label rule (flat)."""
        flat = batch.reshape(-1)
        teacher_rows, self_rows = self.label_rule.select(flat)
        keep = teacher_rows | self_rows
        missing = [k for k in self.obs_keys if k not in flat.keys(True, True)]
        if missing:
            raise KeyError(f"The batch lacks the observation keys {missing}.")
        picked = flat[keep]
        n = int(keep.sum())
        learner_label = picked.get(keys.LEARNER_ACTION)
        label = torch.where(
            row_mask(teacher_rows[keep], (n,), learner_label),
            picked.get(keys.TEACHER_ACTION),
            learner_label,
        )
        out = TensorDict(
            {k: picked.get(k) for k in self.obs_keys}, batch_size=[n], device=flat.device
        )
        # float labels as float32; a discrete action keeps the env's encoding and dtype
        out.set(keys.LABEL, label.detach().float() if label.is_floating_point() else label.detach())
        out.set(keys.LABEL_SOURCE, (~teacher_rows[keep]).long().unsqueeze(-1))
        out.set(keys.EPISODE, torch.full((n, 1), int(episode), dtype=torch.long))
        return out

    def extend(self, batch: TensorDictBase, episode: int) -> int:
        """Aggregates the rows of ``batch``; returns how many were added."""
        return self.add_rows(self.rows(batch, episode))

    def add_rows(self, rows: TensorDictBase) -> int:
        """Adds rows already labelled (the observation keys, ``"label"``, ``"label_source"``
        and ``"episode"``, e.g. demonstrations); returns how many were added."""
        if len(rows) == 0:
            return 0
        if len(self) + len(rows) > self.max_size:
            raise RuntimeError(
                f"The aggregated dataset is full ({len(self)} + {len(rows)} > max_size="
                f"{self.max_size}); rows would be overwritten. Give a larger max_size."
            )
        self.buffer.extend(rows.to(self.buffer.storage.device))
        return len(rows)

    def nbytes(self) -> int:
        """The bytes of the storage's tensors (what :meth:`dump` writes, at most)."""
        if not len(self):
            return 0
        storage = storage_tensordict(self.buffer.storage)
        return sum(v.numel() * v.element_size() for v in storage.values(True, True))

    def all(self) -> TensorDictBase:
        """Every stored row, in insertion order."""
        return self.buffer.storage[torch.arange(len(self))]

    def epochs(self, epochs: int, batch_size: int) -> Iterator[TensorDictBase]:
        """``epochs`` shuffled passes over every row, in minibatches of ``batch_size``."""
        n = len(self)
        if n == 0 or epochs == 0:
            return
        per_epoch = math.ceil(n / batch_size)
        for e in range(epochs):
            for b in range(per_epoch):
                last = e == epochs - 1 and b == per_epoch - 1
                if last:  # the sampler then draws an order for an epoch that never comes
                    state = self.generator.get_state()
                batch = self.buffer.sample(batch_size).to(self.device)
                if last:
                    self.generator.set_state(state)
                    self.buffer.sampler.load_state_dict(EMPTY_SAMPLER)
                yield batch

    def epoch(self, batch_size: int) -> Iterator[TensorDictBase]:
        """One shuffled pass over every row, in minibatches (the last may be smaller)."""
        return self.epochs(1, batch_size)

    # ------------------------------------------------------------ checkpoint
    def dump(self, path: str | Path) -> None:
        """Writes the rows and the shuffling generator's state under ``path``."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        if len(self):
            self.buffer.dumps(path / "buffer")
        meta = {
            "len": len(self),
            "max_size": self.max_size,
            "generator": self.generator.get_state(),
        }
        torch.save(meta, path / "meta.pt")

    def load(self, path: str | Path) -> None:
        """Restores what :meth:`dump` wrote."""
        path = Path(path)
        meta = torch.load(path / "meta.pt", weights_only=False)
        if meta["len"] > self.max_size:
            raise RuntimeError(
                f"Checkpoint at {path} holds {meta['len']} rows, more than max_size="
                f"{self.max_size}."
            )
        if meta["len"] and meta["max_size"] == self.max_size:
            self.buffer.loads(path / "buffer")
        elif meta["len"]:  # saved with another capacity (e.g. a run resumed for more episodes)
            saved = TensorDictReplayBuffer(
                storage=LazyTensorStorage(meta["max_size"], device=self.buffer.storage.device),
                sampler=SamplerWithoutReplacement(),
            )
            saved.loads(path / "buffer")
            self.buffer.empty()
            self.buffer.extend(saved.storage[torch.arange(meta["len"])])
        self.generator.set_state(meta["generator"])
        self.buffer.set_rng(self.generator)  # loads() installs a generator of its own
        self.buffer.sampler.load_state_dict(EMPTY_SAMPLER)
        if len(self) != meta["len"]:
            raise RuntimeError(
                f"Checkpoint at {path} holds {meta['len']} rows but {len(self)} were restored."
            )


def keep_given_labels(teacher: Any, batch: TensorDictBase) -> TensorDictBase:
    """``batch`` with ``("teacher", "queried")`` cleared where an
    :class:`~torchrl_upms.contracts.IntermittentTeacher` gave no command (in place; any other
    teacher's batch is returned as is)."""
    if isinstance(teacher, IntermittentTeacher):
        queried = batch.get(keys.TEACHER_QUERIED)
        given = teacher.gave_label(batch).reshape(queried.shape).to(queried.device)
        batch.set(keys.TEACHER_QUERIED, queried & given)
    return batch
