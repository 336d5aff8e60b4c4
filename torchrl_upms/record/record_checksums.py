"""The episode record's checksums: every committed append's rows, file by file.

Each :meth:`~torchrl_upms.record.episodes.EpisodeRecord.commit` adds one entry to ``meta.json``'s
``"appends"``: the rows it commits (``[start, end)``, the episode) and the SHA-256 of those rows'
bytes in every ``.memmap`` file of ``rows/`` (as the checkpoint's manifest does for its files).
Only the new rows are hashed at a commit, so a run's checksums cost one pass over its record.
:func:`verify_appends` hashes them again when the record is read (export, inspect, resume): a
file zeroed, swapped or edited, or a ``meta.json`` whose row count does not end on its last
append, is refused with :class:`RecordDamagedError`, the file named.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> rows = TensorDict({"obs": torch.arange(8.0).reshape(4, 2),
    ...                    ("mix", "source"): torch.zeros(4, 1, dtype=torch.long)}, [4])
    >>> meta = {"rows": 4, "appends": [append_entry(rows, 0, 4, episode=0)]}
    >>> sorted(meta["appends"][0]["sha256"])
    ['mix/source.memmap', 'obs.memmap']
    >>> verify_appends(rows, meta, "rec")
    >>> rows["mix", "source"][2] = 1  # one intervention forged
    >>> try:
    ...     verify_appends(rows, meta, "rec")
    ... except RecordDamagedError as err:
    ...     print(err)  # doctest: +ELLIPSIS
    The record file rec/rows/mix/source.memmap changed: its rows 0-3 (episode 0) differ ...
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

META = "meta.json"  # a record's, and each memory-mapped TensorDict folder's
APPENDS = "appends"  # meta.json's list of committed appends


class RecordDamagedError(ValueError):
    """A record's file differs from what was committed (the file named)."""


def check_rows_files(folder: Path) -> None:
    """Raises if a ``.memmap`` file of the memory-mapped TensorDict in ``folder`` is missing or
    of the wrong size (naming it): TensorDict's loader would silently zero-fill it."""
    folder = Path(folder)
    if not (folder / META).is_file():
        raise FileNotFoundError(f"The record's rows are missing: no {folder / META}.")
    for meta_file in sorted(folder.rglob(META)):
        entries = json.loads(meta_file.read_text())
        for name, entry in entries.items():
            if not isinstance(entry, dict) or "dtype" not in entry:
                continue
            file = meta_file.parent / f"{name}.memmap"
            itemsize = torch.empty((), dtype=getattr(torch, entry["dtype"].split(".")[-1]))
            expected = math.prod(entry["shape"]) * itemsize.element_size()
            if not file.is_file():
                raise FileNotFoundError(f"The record file {file} is missing.")
            if file.stat().st_size != expected:
                raise ValueError(
                    f"The record file {file} is truncated or damaged: "
                    f"{file.stat().st_size} bytes, expected {expected}."
                )


def _file(key: tuple[str, ...]) -> str:
    return "/".join(key) + ".memmap"


def _digest(value: torch.Tensor) -> str:
    data = value.detach().cpu().contiguous()
    if data.dtype == torch.bool:
        data = data.to(torch.uint8)
    flat = data.reshape(-1).view(torch.uint8) if data.numel() else data.reshape(-1)
    return hashlib.sha256(flat.numpy().data).hexdigest()  # the bytes in place, no copy


def row_digests(rows: TensorDictBase, start: int, end: int) -> dict[str, str]:
    """The SHA-256 of rows ``start .. end - 1`` of every key of ``rows``, by its file name."""
    out = {}
    for key in rows.keys(True, True):
        key = (key,) if isinstance(key, str) else tuple(key)
        out[_file(key)] = _digest(rows.get(key)[start:end])
    return out


def append_entry(rows: TensorDictBase, start: int, end: int, *, episode: int) -> dict[str, Any]:
    """The ``meta.json`` entry of one committed append (rows ``start .. end - 1``)."""
    return {"start": start, "end": end, "episode": episode, "sha256": row_digests(rows, start, end)}


def verify_appends(rows: TensorDictBase | None, meta: dict[str, Any], path: str | Path) -> None:
    """Checks the committed rows of the record at ``path`` against ``meta``'s checksums.

    A record written before the checksums (no ``"appends"``) is not checked.

    Raises:
        RecordDamagedError: the appends do not cover ``meta["rows"]`` exactly, a file is
            missing from them or its rows differ (the file named).
    """
    if APPENDS not in meta:
        return
    path = Path(path)
    meta_file, appends = path / META, meta[APPENDS]
    end = 0
    for entry in appends:
        if entry["start"] != end:
            raise RecordDamagedError(
                f"{meta_file} is damaged: its appends are not contiguous at row {end}."
            )
        end = entry["end"]
    if end != int(meta["rows"]):
        raise RecordDamagedError(
            f"{meta_file} counts {meta['rows']} rows but its committed appends hold {end}: the "
            "row count was changed."
        )
    if rows is None or not appends:
        return
    for entry in appends:
        have = row_digests(rows, entry["start"], entry["end"])
        for name, digest in entry["sha256"].items():
            file = path / "rows" / name
            if name not in have:
                raise RecordDamagedError(f"The record file {file} is missing (committed).")
            if have[name] != digest:
                raise RecordDamagedError(
                    f"The record file {file} changed: its rows {entry['start']}-"
                    f"{entry['end'] - 1} (episode {entry['episode']}) differ from their checksum "
                    f"in {meta_file}."
                )
