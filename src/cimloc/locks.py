"""Exclusive locks between processes: one writer per output folder and per results folder.

A lock is an ``fcntl.flock`` on a small file (``msvcrt.locking`` on Windows), held for as long as the writer runs; the
kernel releases it when the process ends in any way (a crash or ``kill -9`` included), so
a lock never outlives its holder.  The file holds a JSON line naming the holder (process
id, host, command, start time), which the refusal message quotes.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import sys
from collections.abc import Iterator
from pathlib import Path

from cimloc.errors import InputError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: a byte-range lock through msvcrt instead
    fcntl = None
    import msvcrt


def _try_lock(fd: int, shared: bool = False) -> None:
    """Lock ``fd`` without waiting; ``BlockingIOError`` if another process holds it."""
    if fcntl is not None:
        fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        return
    try:  # pragma: no cover - Windows
        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
    except OSError:  # pragma: no cover
        raise BlockingIOError from None


class LockedError(InputError):
    """Another process holds the lock of a folder this run would write."""


def _holder(fd: int) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        info = json.loads(os.read(fd, 4096).decode() or "{}")
    except (OSError, ValueError, UnicodeDecodeError):
        info = {}
    if not info:
        return "another process"
    return (
        f"process {info.get('pid', '?')} on {info.get('host', '?')} "
        f"({info.get('command', '?')}, since {info.get('started', '?')})"
    )


def _record() -> bytes:
    cmd = " ".join(["cimloc", *sys.argv[1:]]) if sys.argv and sys.argv[0].endswith(("cimloc", "__main__.py")) else ""
    return json.dumps(
        {
            "pid": os.getpid(),
            "host": platform.node(),
            "command": cmd or " ".join(sys.argv) or "python",
            "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        }
    ).encode()


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike, *, what: str, remove: bool = False) -> Iterator[Path]:
    """Hold an exclusive lock on the file ``path`` (created if needed) for the ``with`` block.

    Raises :class:`LockedError` at once, naming ``what`` and the holding process, when
    another process holds it.  With ``remove`` the lock file is deleted on release; a
    process that opened the file before it was deleted notices and opens it afresh, so the
    lock stays exclusive.
    """
    path = Path(path)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            _try_lock(fd)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise LockedError(f"{what} is being written by {holder}; wait for it to end", path=path) from None
        try:
            st, now = os.fstat(fd), os.stat(path)
        except FileNotFoundError:
            os.close(fd)
            continue
        if (st.st_dev, st.st_ino) != (now.st_dev, now.st_ino):  # deleted and re-created meanwhile
            os.close(fd)
            continue
        break
    try:
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, _record())
        yield path
    finally:
        if remove:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        os.close(fd)


def is_locked(path: str | os.PathLike) -> bool:
    """Whether some process holds the lock file ``path`` now (False if it does not exist)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        _try_lock(fd, shared=True)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
