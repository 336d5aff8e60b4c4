"""An export's target directory: written beside it, renamed into place at the end.

Every export carries :data:`MARKER` (a small JSON file: the format, the source record, the run
id). ``overwrite`` replaces only a directory carrying it, a previous export: never a run's
folder, a record, a folder that holds runs or anything else. A target that is the export's
source, lies inside it or holds it is refused, and so is a second export to the same target
while one is being written (its lock: :func:`~torchrl_upms._utils.locks.hold_lock`).

Examples:
    >>> import tempfile
    >>> from pathlib import Path
    >>> root = Path(tempfile.mkdtemp())
    >>> out = root / "export"
    >>> with exporting(out, overwrite=False) as tmp:
    ...     _ = (tmp / "file.txt").write_text("done")
    >>> sorted(p.name for p in out.iterdir())
    ['.torchrl_upms_export.json', 'file.txt']
    >>> with exporting(out, overwrite=False) as tmp:  # doctest: +ELLIPSIS
    ...     pass
    Traceback (most recent call last):
    ...
    FileExistsError: The export target ... is not empty; pass overwrite=True to replace it.
    >>> with exporting(out, overwrite=True) as tmp:  # a previous export: replaced
    ...     _ = (tmp / "other.txt").write_text("done")
    >>> (root / "run").mkdir()
    >>> _ = (root / "run" / "config.json").write_text("{}")
    >>> with exporting(root / "run", overwrite=True) as tmp:  # doctest: +ELLIPSIS
    ...     pass
    Traceback (most recent call last):
    ...
    FileExistsError: The export target ... is not an export (it has no .torchrl_upms_export.json...
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from torchrl_upms._utils.locks import hold_lock

MARKER = ".torchrl_upms_export.json"  # in every export: what overwrite may replace


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def check_target(out: str | Path, *, overwrite: bool, source: str | Path | None = None) -> Path:
    """``out`` as an export's target (see the module); returns it.

    Raises:
        FileExistsError: ``out`` is a file; not empty without ``overwrite``; not empty and not
            a previous export (no :data:`MARKER`) with ``overwrite``.
        ValueError: ``out`` is ``source``, lies inside it, or holds it.
    """
    out = Path(out)
    if not str(out).strip():
        raise ValueError("The export target must name a directory, got ''.")
    if source is not None:
        src, target = Path(source).resolve(), out.resolve()
        if _inside(target, src):
            where = "is" if target == src else "lies inside"
            raise ValueError(f"The export target {out} {where} the export's source {source}.")
        if _inside(src, target):
            raise ValueError(
                f"The export target {out} holds the export's source {source}: it would be "
                "replaced by its own export."
            )
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"The export target {out} is a file, not a directory.")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise FileExistsError(
                f"The export target {out} is not empty; pass overwrite=True to replace it."
            )
        if not (out / MARKER).is_file():
            raise FileExistsError(
                f"The export target {out} is not an export (it has no {MARKER}): overwrite "
                "replaces only a previous export, never a run, a record or other files; "
                "export elsewhere."
            )
    return out


def _partial(out: Path) -> Path:
    return out.with_name(f".{out.name}.partial")


@contextlib.contextmanager
def exporting(
    out: str | Path,
    *,
    overwrite: bool,
    source: str | Path | None = None,
    marker: dict[str, Any] | None = None,
) -> Iterator[Path]:
    """Yields an empty temporary directory beside ``out``; when the block ends without an
    error it replaces ``out`` (a process killed before leaves ``out`` as it was, absent or
    intact; the temporary directory is removed by the next export to ``out``). ``out``'s lock
    is held throughout, and :data:`MARKER` (``marker``'s values) is written into the export.

    Raises:
        FileExistsError, ValueError: :func:`check_target`'s.
        FolderLockedError: another export to ``out`` is being written.
    """
    out = check_target(out, overwrite=overwrite, source=source)
    with hold_lock(out, f"The export target {out}"):
        out = check_target(out, overwrite=overwrite, source=source)  # as it is now, locked
        tmp = _partial(out)
        if tmp.exists():  # left by an export that was killed
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        try:
            yield tmp
            info = {"source": None if source is None else str(source), **(marker or {})}
            (tmp / MARKER).write_text(json.dumps(info, indent=1) + "\n")
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        old = out.with_name(f".{out.name}.old")
        if old.exists():
            shutil.rmtree(old)
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
