"""Atomic, verified checkpoint directories: write a new one beside the last, then swap it in.

:func:`write_checkpoint` fills ``<path>.tmp`` (``state.pt`` from the parts' ``state_dict()``
plus whatever the caller dumps into the directory), writes ``manifest.json`` last (the size
and SHA-256 of every file: the mark of a complete checkpoint), then renames the last complete
checkpoint to ``<path>.old`` and the new one to ``path``. The previous checkpoint is kept as
``<path>.old``, so there is always one to fall back to. :func:`checkpoint_to_resume` checks
every file against its manifest and takes the newest complete, intact one (``path``, then a
complete ``<path>.tmp`` left by a crash between the renames, then ``<path>.old``), warning
about each one it skips, and raises :class:`CorruptCheckpointError` (naming the files) when
none is intact. A full disk is reported as ``ENOSPC`` with the path, and leaves no partial
directory.

Examples:
    >>> import tempfile, torch
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "checkpoint"
    >>> _ = write_checkpoint(path, {"net": torch.nn.Linear(2, 1).state_dict()})
    >>> sorted(read_checkpoint(path)["net"])
    ['bias', 'weight']
    >>> sorted(p.name for p in path.iterdir())
    ['manifest.json', 'state.pt']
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


class RngStates:
    """The random state a resumed run needs: torch's global generator and the envs' own
    (:class:`~torchrl_upms.contracts.StartPoseEnv`), with ``state_dict`` /
    ``load_state_dict``."""

    def __init__(self, envs: list) -> None:
        self.envs = envs

    def state_dict(self) -> dict[str, Any]:
        return {"torch": torch.get_rng_state(), "envs": [e.rng_state() for e in self.envs]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        torch.set_rng_state(state["torch"])
        for env, saved in zip(self.envs, state["envs"], strict=True):
            env.set_rng_state(saved)


class Checkpointer:
    """Saves and restores named stateful parts (anything with ``state_dict`` /
    ``load_state_dict``) and dumped parts (``dump(dir)`` / ``load(dir)``, e.g. the aggregated
    dataset) in one atomic checkpoint directory, with extra values beside them.

    Args:
        path: the checkpoint directory.
        parts: name -> stateful part (saved in ``state.pt``).
        dumped: name -> part written to its own subdirectory.

    Examples:
        >>> import tempfile, torch
        >>> from pathlib import Path
        >>> net = torch.nn.Linear(2, 1)
        >>> ckpt = Checkpointer(Path(tempfile.mkdtemp()) / "ckpt", {"net": net})
        >>> _ = ckpt.save(episode=3)
        >>> ckpt.load()["episode"]
        3
    """

    def __init__(
        self, path: str | Path, parts: dict[str, Any], dumped: dict[str, Any] | None = None
    ):
        self.path = Path(path)
        self.parts, self.dumped = parts, dict(dumped or {})

    def exists(self) -> bool:
        """Whether a complete checkpoint is there to resume from."""
        return checkpoint_to_resume(self.path) is not None

    def save(self, **extra: Any) -> Path:
        """Writes every part and ``extra`` atomically."""
        state = {"parts": {name: p.state_dict() for name, p in self.parts.items()}, **extra}

        def dump(folder: Path) -> None:
            for name, part in self.dumped.items():
                part.dump(folder / name)

        size = sum(getattr(part, "nbytes", lambda: 0)() for part in self.dumped.values())
        return write_checkpoint(self.path, state, dump, dump_bytes=size)

    def peek(self) -> dict[str, Any]:
        """The extra values of the last complete checkpoint, restoring nothing."""
        path = checkpoint_to_resume(self.path)
        if path is None:
            raise FileNotFoundError(f"No checkpoint at {self.path} (nor {self.path}.old).")
        return {k: v for k, v in read_checkpoint(path).items() if k != "parts"}

    def load(self) -> dict[str, Any]:
        """Restores every part from the last complete checkpoint; returns the extra values."""
        path = checkpoint_to_resume(self.path)
        if path is None:
            raise FileNotFoundError(f"No checkpoint at {self.path} (nor {self.path}.old).")
        state = read_checkpoint(path)
        for name, part in self.parts.items():
            if name not in state["parts"]:  # a part added since that checkpoint was written
                warnings.warn(
                    f"{path} holds no {name!r}; it keeps its current state.", stacklevel=2
                )
                continue
            part.load_state_dict(state["parts"][name])
        for name, part in self.dumped.items():
            part.load(path / name)
        return {k: v for k, v in state.items() if k != "parts"}
