"""An export's target directory: written beside it, renamed into place at the end.

Examples:
    >>> import tempfile
    >>> from pathlib import Path
    >>> out = Path(tempfile.mkdtemp()) / "export"
    >>> with exporting(out, overwrite=False) as tmp:
    ...     _ = (tmp / "file.txt").write_text("done")
    >>> [p.name for p in out.iterdir()]
    ['file.txt']
    >>> with exporting(out, overwrite=False) as tmp:  # doctest: +ELLIPSIS
    ...     pass
    Traceback (most recent call last):
    ...
    FileExistsError: The export target ... is not empty; pass overwrite=True to replace it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path


def _partial(out: Path) -> Path:
    return out.with_name(f".{out.name}.partial")


@contextlib.contextmanager
def exporting(out: str | Path, *, overwrite: bool) -> Iterator[Path]:
    """Yields an empty temporary directory beside ``out``; when the block ends without an
    error it replaces ``out`` (a process killed before leaves ``out`` as it was, absent or
    intact; the temporary directory is removed by the next export to ``out``).

    Raises:
        FileExistsError: ``out`` is a non-empty directory (or a file) and not ``overwrite``.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"The export target {out} is a file, not a directory.")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(
            f"The export target {out} is not empty; pass overwrite=True to replace it."
        )
    tmp = _partial(out)
    if tmp.exists():  # left by an export that was killed
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        yield tmp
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
