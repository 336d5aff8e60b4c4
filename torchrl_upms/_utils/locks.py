"""One writer per folder: a lock file beside the folder, held while a command writes into it.

:func:`hold_lock` takes an exclusive ``flock`` on ``<parent>/.<name>.lock`` (beside the folder,
so the folder's own files are never touched, and a folder replaced whole keeps its lock). A
second writer, in another process, is refused at once with :class:`FolderLockedError` naming
the lock file and the process holding it. The kernel drops the lock when its process ends, a
``kill -9`` included, so a lock is never stale; the file is removed on release. Within one
process the lock is re-entrant (a command holds it, the trainer it runs takes it again).

Examples:
    >>> import tempfile
    >>> from pathlib import Path
    >>> run = Path(tempfile.mkdtemp()) / "upms-seed0"
    >>> with hold_lock(run) as lock:
    ...     with hold_lock(run):  # the same process: re-entrant
    ...         lock.name
    '.upms-seed0.lock'
    >>> lock.exists()  # removed on release
    False
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

# The locks this process holds: lock file -> (its descriptor, how many holders).
_HELD: dict[Path, list[int]] = {}


class FolderLockedError(RuntimeError):
    """Another process writes into the folder (the message names the lock file and its pid)."""


def lock_file(folder: str | os.PathLike) -> Path:
    """The lock file of ``folder``: ``<parent>/.<name>.lock``.

    Examples:
        >>> lock_file("runs/lane/checkpoints/upms-seed0").as_posix()
        'runs/lane/checkpoints/.upms-seed0.lock'
    """
    folder = Path(folder) if Path(folder).name else Path(os.path.abspath(folder))
    return folder.with_name(f".{folder.name}.lock")


def _holder(path: Path) -> str:
    try:
        pid = path.read_text().strip()
    except OSError:
        pid = ""
    return f"process {pid}" if pid else "another process"


def _acquire(path: Path, what: str) -> int:
    """An open descriptor of ``path`` holding its exclusive lock (the file is the one at
    ``path`` now, not one a releasing holder unlinked meanwhile)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise FolderLockedError(
                f"{what} is being written by {_holder(path)} (lock {path}); wait for it to "
                "end, or write elsewhere."
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:  # the holder released and removed it meanwhile
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)


@contextlib.contextmanager
def hold_lock(folder: str | os.PathLike, what: str | None = None) -> Iterator[Path]:
    """Holds the lock of ``folder`` for the block (re-entrant in this process); yields the
    lock file.

    Args:
        folder: the folder written (it need not exist yet).
        what: how the error names it (default ``"the folder <folder>"``).

    Raises:
        FolderLockedError: another process holds it.
    """
    path = lock_file(os.path.abspath(folder))
    if path in _HELD:
        _HELD[path][1] += 1
    else:
        _HELD[path] = [_acquire(path, what or f"the folder {folder}"), 1]
    try:
        yield path
    finally:
        _HELD[path][1] -= 1
        if _HELD[path][1] == 0:
            fd = _HELD.pop(path)[0]
            with contextlib.suppress(FileNotFoundError):
                path.unlink()  # while locked: a contender sees another inode and retries
            os.close(fd)
