"""Atomic file writing and the package's own file formats (npz + JSON metadata).

Saved files are never pickles: arrays go to ``numpy.savez`` and are read back with
``allow_pickle=False``; metadata is JSON stored inside the archive as a byte array.
Every write goes to a temporary file in the target folder and is renamed into place,
so an interrupted run never leaves a half-written file; a write that fails raises
:class:`~cimloc.errors.WriteError` naming the target and the system's reason.  Files get
the permissions the umask allows (``0666 & ~umask``), like any other program's.
Output folders (:func:`cimloc.outdirs.atomic_dir`) live in :mod:`cimloc.outdirs`.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from cimloc.errors import FormatError, InputError, WriteError

_META_KEY = "__meta_json__"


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


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    The temporary file keeps ``path``'s suffix (or ``suffix``) so writers that look at the
    extension behave.  On an exception the temporary file is removed and ``path`` is left
    as it was; an ``OSError`` (no space, not a folder, permission) becomes a
    :class:`WriteError` naming ``path``.
    """
    path = Path(path)
    if path.is_dir():
        raise WriteError(path, "is a folder")
    try:
        make_dirs(path.parent)
    except WriteError as exc:
        raise WriteError(path, f"{exc.path}: {exc.reason}") from None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix or ".tmp", dir=path.parent)
        os.close(fd)
        os.chmod(tmp, 0o666 & ~umask())
    except OSError as exc:
        raise write_error(exc, path) from None
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if isinstance(exc, OSError):
            raise write_error(exc, path) from None
        raise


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
