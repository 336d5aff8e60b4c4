"""Atomic, verified checkpoint directories: write a new one beside the last, then swap it in.

This is the layer ``torchrl.checkpoint`` lacks; what goes into the directory (the parts'
state dicts, the aggregated rows, the random state) is written by torchrl's adapters
(:mod:`torchrl_upms.trainers.run_checkpoint`).

:func:`write_checkpoint` fills ``<path>.tmp`` (``state.pt`` from ``state`` plus whatever the
caller dumps into the directory), writes ``manifest.json`` last (the size and SHA-256 of every
file: the mark of a complete checkpoint), then renames the last complete checkpoint to
``<path>.old`` and the new one to ``path``. The previous checkpoint is kept as ``<path>.old``,
so there is always one to fall back to. :func:`checkpoint_to_resume` checks every file against
its manifest and takes the newest complete, intact one (``path``, then a complete
``<path>.tmp`` left by a crash between the renames, then ``<path>.old``), warning about each
one it skips, and raises :class:`CorruptCheckpointError` (naming the files) when none is
intact. A full disk is reported as ``ENOSPC`` with the path, and leaves no partial directory.

Why not torchrl's own container (``torchrl/checkpoint/_checkpoint.py``, 0.14.1):

- ``Checkpoint.save`` stages in ``.<name>.stage-<uuid>`` and publishes with
  ``Checkpoint._publish_path``: the previous checkpoint is renamed to
  ``.<name>.backup-<uuid>`` and deleted once the new one is in. No previous checkpoint is
  kept to fall back to, a crash between its two renames leaves no ``<name>`` (only the
  randomly named backup and stage, which ``Checkpoint.load`` never looks for), and nothing
  is flushed (``fsync``) before the renames.
- Its ``manifest.json`` lists each component's files by name only: no size, no checksum.
  ``Checkpoint.manifest`` reads that file alone, so a truncated, zeroed or garbled payload
  passes it: the damage shows at load at best, and not at all where the format survives it
  (zeroed memmap rows load as zeros).
- It checks no free space: a memory-mapped dump on a full disk does not raise, it kills the
  process (``SIGBUS``).
- Its layout (``components/<index>-<name>/``) and staging names are not this directory's
  (``state.pt``, ``<part>/``, ``dataset/``, ``<path>.tmp``, ``<path>.old``), which the
  checkpoints already written, the examples' ``--resume`` and the fault tests rely on.
- ``CheckpointRotation`` keeps ``<prefix>-<step:012d>`` entries of that layout and takes the
  newest by step, checking only its manifest, so a damaged newest one would be taken; the
  swap here keeps exactly two, under fixed names, and the newest intact one wins.

Examples:
    >>> import tempfile, torch
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "checkpoint"
    >>> _ = write_checkpoint(path, {"net": torch.nn.Linear(2, 1).state_dict()})
    >>> sorted(read_checkpoint(path)["net"])
    ['bias', 'weight']
    >>> sorted(p.name for p in path.iterdir())
    ['manifest.json', 'state.pt']
    >>> verify_checkpoint(path)
    []
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import pickle
import shutil
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

STATE_FILE = "state.pt"
MANIFEST = "manifest.json"


class CorruptCheckpointError(RuntimeError):
    """No intact checkpoint to resume from (the message names every damaged file)."""


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_manifest(folder: Path) -> None:
    """Flushes every file to disk, then writes their sizes and checksums (atomically)."""
    entries = {}
    for file in _files(folder):
        _fsync(file)
        entries[str(file.relative_to(folder))] = {
            "size": file.stat().st_size,
            "sha256": _sha256(file),
        }
    partial = folder / (MANIFEST + ".partial")
    partial.write_text(json.dumps({"files": entries}, indent=1))
    _fsync(partial)
    os.replace(partial, folder / MANIFEST)
    _fsync(folder)


def verify_checkpoint(folder: str | Path) -> list[str]:
    """The problems of the checkpoint directory ``folder`` (empty: complete and intact)."""
    folder = Path(folder)
    manifest = folder / MANIFEST
    if not manifest.is_file():
        return [f"{folder}: no {MANIFEST} (incomplete: the save did not finish)"]
    try:
        files = json.loads(manifest.read_text())["files"]
    except (ValueError, KeyError, TypeError) as err:
        return [f"{manifest}: unreadable ({err})"]
    problems = []
    for name, expected in files.items():
        file = folder / name
        if not file.is_file():
            problems.append(f"{file}: missing")
        elif file.stat().st_size != expected["size"]:
            size = file.stat().st_size
            problems.append(f"{file}: {size} bytes, {expected['size']} were written")
        elif _sha256(file) != expected["sha256"]:
            problems.append(f"{file}: contents changed (SHA-256 differs from the manifest)")
    return problems


def _disk_full(err: BaseException, folder: Path) -> bool:
    if isinstance(err, OSError) and err.errno == errno.ENOSPC:
        return True
    try:  # torch.save reports a full disk as a RuntimeError from its zip writer
        return shutil.disk_usage(folder).free < (1 << 20)
    except OSError:
        return False


def tensor_bytes(obj: Any) -> int:
    """The bytes of every tensor in a nested state (dicts, lists, tuples)."""
    if isinstance(obj, torch.Tensor):
        return obj.numel() * obj.element_size()
    if isinstance(obj, dict):
        return sum(tensor_bytes(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(tensor_bytes(v) for v in obj)
    return 0


def _no_space(tmp: Path, final: Path, detail: str) -> OSError:
    return OSError(
        errno.ENOSPC,
        f"No space left on the device writing the checkpoint {tmp} ({detail}); the previous "
        f"checkpoint at {final} is kept",
        str(tmp),
    )


def write_checkpoint(
    path: str | Path,
    state: dict[str, Any],
    dump: Callable[[Path], None] | None = None,
    *,
    dump_bytes: int = 0,
) -> Path:
    """Writes ``state`` (``torch.save``), ``dump(tmp_dir)`` and the manifest atomically at
    ``path``, keeping the previous checkpoint as ``<path>.old``.

    ``dump_bytes`` is what ``dump`` will write (at most): the free space is checked for it
    and the state first, because memory-mapped files on a full disk do not fail with an
    error but kill the process (``SIGBUS``).

    Raises:
        OSError: ``ENOSPC`` (with the path) when the disk is full; nothing partial is left.
    """
    final = Path(path)
    tmp, old = final.with_name(final.name + ".tmp"), final.with_name(final.name + ".old")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    needed = int(1.1 * (dump_bytes + tensor_bytes(state))) + (1 << 20)
    free = shutil.disk_usage(tmp).free
    if free < needed:
        shutil.rmtree(tmp, ignore_errors=True)
        raise _no_space(tmp, final, f"about {needed} bytes needed, {free} free")
    try:
        if dump is not None:
            dump(tmp)
        torch.save(state, tmp / STATE_FILE)
        _write_manifest(tmp)
    except (OSError, RuntimeError) as err:
        shutil.rmtree(tmp, ignore_errors=True)
        if _disk_full(err, tmp.parent):
            raise _no_space(tmp, final, str(err)) from err
        raise
    if final.exists():  # the last complete one becomes the fallback
        shutil.rmtree(old, ignore_errors=True)
        os.replace(final, old)
    os.replace(tmp, final)
    _fsync(final.parent)
    return final


def checkpoint_to_resume(path: str | Path) -> Path | None:
    """The newest complete and intact checkpoint among ``path``, ``<path>.tmp`` (complete:
    a crash between the swap's renames) and ``<path>.old``; None when there is none at all.

    Raises:
        CorruptCheckpointError: checkpoints are there but none is intact (each problem named).
    """
    final = Path(path)
    candidates = [final, final.with_name(final.name + ".tmp"), final.with_name(final.name + ".old")]
    problems: list[str] = []
    for candidate in candidates:
        if not candidate.is_dir():
            continue
        legacy = not candidate.name.endswith(".tmp") and not (candidate / MANIFEST).exists()
        if legacy and (candidate / STATE_FILE).is_file():  # written before manifests existed
            warnings.warn(
                f"{candidate} has no {MANIFEST} (written by an older version): resuming from "
                "it unverified.",
                stacklevel=2,
            )
            return candidate
        issues = verify_checkpoint(candidate)
        if not issues:
            if problems:
                warnings.warn(
                    f"Resuming from {candidate}; skipped: " + "; ".join(problems), stacklevel=2
                )
            return candidate
        if candidate.name.endswith(".tmp") and not (candidate / MANIFEST).exists():
            continue  # a save that did not finish: expected after a crash, not damage
        problems += issues
    if problems:
        raise CorruptCheckpointError("No intact checkpoint: " + "; ".join(problems))
    return None


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The ``state`` :func:`write_checkpoint` saved at ``path``.

    Raises:
        CorruptCheckpointError: the file cannot be read (named).
    """
    file = Path(path) / STATE_FILE
    try:
        return torch.load(file, weights_only=False)
    except (OSError, EOFError, RuntimeError, ValueError, pickle.UnpicklingError) as err:
        raise CorruptCheckpointError(f"{file} cannot be read: {type(err).__name__}: {err}") from err
