"""Atomic file writing and the package's own file formats (npz + JSON metadata).

Saved files are never pickles: arrays go to ``numpy.savez`` and are read back with
``allow_pickle=False``; metadata is JSON stored inside the archive as a byte array.
Every write goes to a temporary file in the target folder and is renamed into place,
so an interrupted run never leaves a half-written file; a write that fails raises
:class:`~cimloc.errors.WriteError` naming the target and the system's reason.  Files get
the permissions the umask allows (``0666 & ~umask``), like any other program's.

The temporary file is named ``.NAME.XXXXXXXX.tmp`` (plus NAME's suffix, for writers that
look at it) and held under an ``flock`` while it is written, so the kernel releases it when
its writer dies in any way; :func:`clean_temp_files` removes the unheld ones a killed run
left beside a file.  :func:`file_kind` says which of cimloc's own formats a file holds.
Output folders (:func:`cimloc.outdirs.atomic_dir`) live in :mod:`cimloc.outdirs`.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from cimloc.errors import FormatError, InputError, WriteError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: temporary files are not locked, nor cleaned
    fcntl = None

_META_KEY = "__meta_json__"
#: The generator ``<meta>`` tag that cimloc's HTML pages carry (:func:`file_kind` reads it).
HTML_GENERATOR = '<meta name="generator" content="cimloc">'
HTML_KIND = "cimloc.report"


def umask() -> int:
    """The process's umask, read without changing it where the system allows (Linux)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def write_error(exc: OSError, path: str | os.PathLike | None = None) -> WriteError:
    """The :class:`WriteError` for ``exc``: the target ``path`` (else the file the system names) and the reason."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    return WriteError(path if path is not None else exc.filename, reason)


def make_dirs(path: str | os.PathLike) -> Path:
    """``mkdir -p path``, raising :class:`WriteError` naming the folder and the reason."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise WriteError(path, "exists and is not a folder") from None
    except OSError as exc:
        raise write_error(exc, path) from None
    return path


def _temp_pattern(path: Path) -> re.Pattern:
    """The names :func:`atomic_path` gives its temporary files beside ``path`` (``mkstemp``'s 8 random characters)."""
    return re.compile(re.escape(f".{path.name}.") + r"[a-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?")


def _try_flock(fd: int) -> bool:
    """Lock ``fd`` exclusively without waiting; False if another open file holds the lock."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    The temporary file (``.NAME.XXXXXXXX.tmp`` + ``path``'s suffix, or ``suffix``) keeps the
    extension so writers that look at it behave, and is ``flock``-ed while the block runs.
    On an exception the temporary file is removed and ``path`` is left as it was; an
    ``OSError`` (no space, not a folder, permission) becomes a :class:`WriteError` naming ``path``.
    """
    path = Path(path)
    if path.is_dir():
        raise WriteError(path, "is a folder")
    try:
        make_dirs(path.parent)
    except WriteError as exc:
        raise WriteError(path, f"{exc.path}: {exc.reason}") from None
    try:
        fd, tmp_path = _locked_temp(path, ".tmp" + (suffix or path.suffix))
    except OSError as exc:
        raise write_error(exc, path) from None
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if isinstance(exc, OSError):
            raise write_error(exc, path) from None
        raise
    finally:
        if fd >= 0:
            os.close(fd)  # releases the lock


def _locked_temp(path: Path, suffix: str) -> tuple[int, Path]:
    """A new temporary file beside ``path``, open and locked, with the umask's permissions."""
    while True:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
        try:
            os.chmod(tmp, 0o666 & ~umask())
            if fcntl is None:  # pragma: no cover - Windows: no lock, and an open file cannot be renamed
                os.close(fd)
                return -1, Path(tmp)
            try:
                locked = _try_flock(fd)
            except OSError:  # a file system without flock: written unlocked (and never cleaned as dead)
                locked = True
            # a cleaner may have taken the fresh file in the moment before it was locked: then take another
            if locked and os.stat(tmp).st_ino == os.fstat(fd).st_ino:
                return fd, Path(tmp)
        except BaseException:
            os.close(fd)
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        os.close(fd)


def clean_temp_files(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary files that killed writers of ``path`` left beside it; return them.

    Only names of :func:`atomic_path`'s pattern for ``path``, only regular files, and only
    those no live process holds (a writer in progress keeps its lock, a dead one's lock is
    gone).  Files that cannot be opened or removed are left alone.
    """
    path = Path(path)
    if fcntl is None:  # pragma: no cover - no locks: a live writer's file could not be told apart
        return []
    pattern = _temp_pattern(path)
    try:
        names = [n for n in os.listdir(path.parent) if pattern.fullmatch(n)]
    except OSError:
        return []
    removed = []
    for name in names:
        p = path.parent / name
        try:
            fd = os.open(p, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_NONBLOCK", 0))
        except OSError:
            continue
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or not _try_flock(fd):
                continue
            if os.stat(p, follow_symlinks=False).st_ino == st.st_ino:  # still the file we locked
                os.unlink(p)
                removed.append(p)
        except OSError:
            continue
        finally:
            os.close(fd)
    return removed


def file_kind(path: str | os.PathLike) -> str | None:
    """Which of cimloc's own formats ``path`` holds, by its own metadata; None for any other file.

    A ``.npz`` written by :func:`save_npz` gives its metadata's ``kind`` (``"cimloc.maps.HMGM"``),
    a JSON object with a ``kind`` starting ``"cimloc."`` and an integer ``format_version`` gives
    that kind (a device card), and an HTML page carrying :data:`HTML_GENERATOR` gives
    :data:`HTML_KIND`.  Reads only the metadata (never a whole archive).
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return None
    if head.startswith(b"PK"):
        try:
            with np.load(path, allow_pickle=False) as npz:
                meta = json.loads(npz[_META_KEY].tobytes().decode()) if _META_KEY in npz.files else None
        except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError, UnicodeDecodeError):
            return None
    elif head.lstrip().startswith(b"{"):
        try:
            meta = json.loads(path.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            return None
    else:
        return HTML_KIND if HTML_GENERATOR.encode() in head else None
    if not isinstance(meta, dict) or not isinstance(meta.get("format_version"), int):
        return None
    kind = meta.get("kind")
    return kind if isinstance(kind, str) and kind.startswith("cimloc.") else None


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any, indent: int = 2) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (NumPy scalars and arrays converted)."""
    return write_text(path, json.dumps(obj, indent=indent, default=_json_default) + "\n")


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file, raising :class:`InputError` naming the file on failure."""
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", path=path)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"not valid JSON ({exc})", path=path) from None


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"cannot serialise {type(o).__name__} to JSON")


def save_npz(
    path: str | os.PathLike,
    arrays: dict[str, np.ndarray],
    *,
    kind: str,
    version: int,
    meta: dict[str, Any] | None = None,
) -> Path:
    """Save ``arrays`` and JSON ``meta`` to ``path`` (``.npz``), atomically, never pickled.

    ``kind`` (for example ``"cimloc.maps.HMGM"``) and the format ``version`` are stored in
    the metadata and checked by :func:`load_npz`.
    """
    if _META_KEY in arrays:
        raise ValueError(f"array name {_META_KEY!r} is reserved")
    header = {"kind": kind, "format_version": int(version), **(meta or {})}
    blob = np.frombuffer(json.dumps(header, default=_json_default).encode(), dtype=np.uint8)
    for name, arr in arrays.items():
        if np.asarray(arr).dtype == object:
            raise ValueError(f"array {name!r} has dtype object; refusing to pickle")
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{_META_KEY: blob}, **{k: np.asarray(v) for k, v in arrays.items()})
    return Path(path)


def load_npz(
    path: str | os.PathLike, *, kind: str, version: int, required: tuple[str, ...] = ()
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Load a file written by :func:`save_npz`, checking kind, version and required arrays.

    Raises :class:`FormatError` naming the file and the field for a corrupt file, another
    kind, a newer format version or a missing array.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", path=path)
    if not zipfile.is_zipfile(path):  # NumPy would try it as a pickle and say so
        with path.open("rb") as f:
            head = f.read(8)
        raise FormatError(f"not an .npz archive (no zip header: starts with {head!r})", path=path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise FormatError(f"not a readable .npz archive ({exc})", path=path) from None
    if _META_KEY not in data:
        raise FormatError("no cimloc metadata in archive", path=path, field=_META_KEY)
    try:
        meta = json.loads(data.pop(_META_KEY).tobytes().decode())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"metadata is not valid JSON ({exc})", path=path, field=_META_KEY) from None
    if meta.get("kind") != kind:
        raise FormatError(f"holds a {meta.get('kind')!r}, expected a {kind!r}", path=path, field="kind")
    fv = meta.get("format_version")
    if not isinstance(fv, int) or fv > version or fv < 1:
        raise FormatError(
            f"format version {fv!r} is not supported (this cimloc reads 1..{version})",
            path=path,
            field="format_version",
        )
    for name in required:
        if name not in data:
            raise FormatError("array missing", path=path, field=name)
    return data, meta
