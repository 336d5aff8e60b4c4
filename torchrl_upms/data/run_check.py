"""A run's folder read as one run: its record, checkpoint and ``config.json`` bound and agreeing.

:func:`check_run` runs before a record is exported or inspected. The record's own checksums are
checked when it is opened (:func:`~torchrl_upms.data.record.load_record`); here, for a record in
a run's folder (``<run>/record``), the run id of ``config.json``, of the checkpoint and of the
record's ``meta.json`` must be one (:mod:`~torchrl_upms.trainers.run_files`), and the record's
rows of every episode the checkpoint counts must match the run's own totals, episode by episode:
its frames, the steps the teacher executed (``teacher_steps``: an export's interventions) and
the steps it was asked (``interventions``). A mismatch is refused, the file named.

Examples:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms import keys
    >>> from torchrl_upms.data.record import load_record
    >>> from torchrl_upms.record.episodes import EpisodeRecord
    >>> batch = TensorDict({"observation": torch.zeros(1, 4, 1),
    ...                     keys.MIX_SOURCE: torch.zeros(1, 4, 1, dtype=torch.long),
    ...                     keys.TEACHER_QUERIED: torch.ones(1, 4, 1, dtype=torch.bool)}, [1, 4])
    >>> writer = EpisodeRecord(tempfile.mkdtemp(), capacity=4)
    >>> _ = writer.append(batch, episode=0)
    >>> writer.commit(0)
    >>> record = load_record(writer.path)
    >>> episode_counts(record)
    {0: {'frames': 4, 'teacher_steps': 4, 'interventions': 4}}
    >>> check_totals(record, [{"episode": 0, "frames": 4, "teacher_steps": 4,
    ...                        "interventions": 4}], "state.pt")
    >>> try:
    ...     check_totals(record, [{"episode": 0, "frames": 4, "teacher_steps": 0}], "state.pt")
    ... except RunMismatchError as err:
    ...     print(err)  # doctest: +ELLIPSIS
    The record at ... holds 4 teacher_steps in episode 0, the run counts 0 (state.pt): ...
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from torchrl_upms import keys
from torchrl_upms.data.record import Record
from torchrl_upms.record.episodes import META
from torchrl_upms.trainers.checkpoint import STATE_FILE, checkpoint_to_resume, read_checkpoint
from torchrl_upms.trainers.run_files import (
    CONFIG_FILE,
    RUN_ID,
    RunMismatchError,
    check_same_run,
    json_run_id,
)

COUNTS = ("frames", "teacher_steps", "interventions")  # a metrics row's, the record's


def episode_counts(record: Record) -> dict[int, dict[str, int]]:
    """The record's frames, teacher-executed and teacher-asked steps, by episode."""
    if len(record) == 0:
        return {}
    steps = record.steps()
    episode = steps.get(keys.RECORD_EPISODE).reshape(-1).long()
    present = set(steps.keys(True, True))
    teacher = (
        steps.get(keys.MIX_SOURCE).reshape(-1) == keys.SOURCE_TEACHER
        if keys.MIX_SOURCE in present
        else None
    )
    asked = None
    if keys.TEACHER_QUERIED in present:
        asked = steps.get(keys.TEACHER_QUERIED).reshape(-1).bool()
    out = {}
    for e in torch.unique(episode).tolist():
        rows = episode == e
        counts = {"frames": int(rows.sum())}
        if teacher is not None:
            counts["teacher_steps"] = int((teacher & rows).sum())
        if asked is not None:
            counts["interventions"] = int((asked & rows).sum())
        out[int(e)] = counts
    return out


def check_totals(record: Record, metrics: list[dict[str, Any]], source: str | Path) -> None:
    """The record's counts of every episode of ``metrics`` (the run's rows, read from
    ``source``) against the run's own.

    Raises:
        RunMismatchError: an episode's count differs (the episode, count and files named).
    """
    have = episode_counts(record)
    last = int(record.meta.get("episode", -1))
    for row in metrics:
        episode = int(row["episode"])
        if episode > last:  # not committed to the record (yet)
            continue
        counts = have.get(episode, {})
        for name in COUNTS:
            if name not in row or (name not in counts and episode in have):
                continue
            value = counts.get(name, 0)
            if int(row[name]) != value:
                raise RunMismatchError(
                    f"The record at {record.path} holds {value} {name} in episode {episode}, the "
                    f"run counts {row[name]} ({source}): the record is not this run's, or was "
                    "changed."
                )


def check_run(record: Record) -> None:
    """Checks that ``record`` is its run's (see the module): a bare record (not in a run's
    folder) has nothing to be checked against.

    Raises:
        RunMismatchError: another run's file, or counts that differ (the file named).
        CorruptCheckpointError: the run's checkpoint is there but damaged.
    """
    if record.path.name != "record":
        return
    run_dir = record.path.parent
    ids = {str(run_dir / CONFIG_FILE): json_run_id(run_dir / CONFIG_FILE)}
    saved = None
    checkpoint = checkpoint_to_resume(run_dir / "checkpoint")
    if checkpoint is not None:
        saved = read_checkpoint(checkpoint)
        ids[str(checkpoint / STATE_FILE)] = saved.get(RUN_ID)
    ids[str(record.path / META)] = record.meta.get(RUN_ID)
    check_same_run(ids)  # the one that differs from config.json (or the checkpoint) named
    if saved is not None and checkpoint is not None:
        check_totals(record, list(saved.get("metrics", [])), checkpoint / STATE_FILE)
