"""Atomic checkpoint directories: write a new one beside the last, then swap it in.

:func:`write_checkpoint` fills ``<path>.tmp`` (``state.pt`` from the parts' ``state_dict()``
plus whatever the caller dumps into the directory), then renames it over ``path``, keeping
the previous one as ``<path>.old`` until the new one is in place, so a crash at any moment
leaves a complete checkpoint: :func:`checkpoint_to_resume` finds it.

Examples:
    >>> import tempfile, torch
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "checkpoint"
    >>> _ = write_checkpoint(path, {"net": torch.nn.Linear(2, 1).state_dict()})
    >>> sorted(read_checkpoint(path)["net"])
    ['bias', 'weight']
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

STATE_FILE = "state.pt"


def write_checkpoint(
    path: str | Path, state: dict[str, Any], dump: Callable[[Path], None] | None = None
) -> Path:
    """Writes ``state`` (``torch.save``) and ``dump(tmp_dir)`` atomically at ``path``."""
    final = Path(path)
    tmp, old = final.with_name(final.name + ".tmp"), final.with_name(final.name + ".old")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    if dump is not None:
        dump(tmp)
    torch.save(state, tmp / STATE_FILE)
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def checkpoint_to_resume(path: str | Path) -> Path | None:
    """The complete checkpoint at ``path``, or the previous one (``<path>.old``) if a crash
    interrupted the swap; None when there is none."""
    final = Path(path)
    for candidate in (final, final.with_name(final.name + ".old")):
        if (candidate / STATE_FILE).exists():
            return candidate
    return None


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The ``state`` :func:`write_checkpoint` saved at ``path``."""
    return torch.load(Path(path) / STATE_FILE, weights_only=False)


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

        return write_checkpoint(self.path, state, dump)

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
            part.load_state_dict(state["parts"][name])
        for name, part in self.dumped.items():
            part.load(path / name)
        return {k: v for k, v in state.items() if k != "parts"}
