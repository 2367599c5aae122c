"""Output folders are cimloc's own: written whole, never mixed with or replacing a user's files.

A folder that cimloc writes holds a marker file, ``.cimloc-output.json``, listing the
entries cimloc put there.  The rules:

* A new folder is built in a hidden sibling (``.NAME.partial-*``) and renamed into place
  when complete, so it appears whole or not at all.
* A folder that cimloc wrote before (the marker is there and it holds nothing else) is
  replaced in one atomic step: the two folders are exchanged (``renameat2`` with
  ``RENAME_EXCHANGE`` on Linux); where that call is missing the old folder is first
  renamed to ``.NAME.old-*``, which the next run puts back if it finds no folder.
* A folder with entries that cimloc did not write is refused
  (:class:`OutputFolderError`, one line naming it) unless ``overwrite`` is given; with
  ``overwrite`` cimloc's entries are moved in one by one beside the user's, replacing only
  entries the marker lists (a name clash with a user's entry is refused before anything
  moves), and the marker then lists cimloc's entries only.
* One writer at a time: a lock file ``.NAME.lock`` beside the folder is held while it is
  written.  A run that finds ``.NAME.partial-*`` or ``.NAME.old-*`` left by a killed run
  removes them (or puts a lost folder back) before it starts.

Single output files (a map, a card, a report) follow the same ownership rule through
:func:`check_output_file`: an existing file is replaced only if cimloc wrote it (its own
metadata says so) or with ``overwrite``.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from cimloc.errors import InputError, WriteError
from cimloc.fileio import clean_temp_files, file_kind, make_dirs, umask, write_error, write_json
from cimloc.locks import exclusive_lock

MARKER = ".cimloc-output.json"


class OutputFolderError(InputError):
    """An output folder holds files that cimloc did not write (and ``--overwrite`` was not given)."""


class OutputFileError(InputError):
    """An output file exists and is not one cimloc wrote (and ``--overwrite`` was not given)."""


def _abs(path: str | os.PathLike) -> Path:
    return Path(os.path.abspath(os.fspath(path)))


def _listed(path: Path) -> set[str] | None:
    """The entries the marker of ``path`` lists, or None when there is no (readable) marker."""
    try:
        m = json.loads((path / MARKER).read_text())
        return {str(f) for f in m["files"]}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _inspect(path: Path) -> tuple[bool, set[str], set[str]]:
    """``(exists, cimloc's entries, other entries)`` of the folder ``path``."""
    if not os.path.lexists(path):
        return False, set(), set()
    if not path.is_dir():
        raise OutputFolderError("exists and is not a folder", path=path)
    try:
        entries = set(os.listdir(path)) - {MARKER}
    except OSError as exc:
        raise write_error(exc, path) from None
    listed = _listed(path) or set()
    return True, entries & listed, entries - listed


def _refusal(path: Path, others: set[str]) -> OutputFolderError:
    first = sorted(others)[:3]
    more = f" and {len(others) - 3} more" if len(others) > 3 else ""
    return OutputFolderError(
        f"holds {len(others)} entries cimloc did not write ({', '.join(first)}{more}); choose a new or empty "
        "folder, or pass --overwrite to write beside them (only cimloc's own files are ever replaced)",
        path=path,
    )


def check_output_dir(path: str | os.PathLike, *, overwrite: bool = False, need_bytes: int = 1 << 20) -> Path:
    """Check, before any work, that the output folder ``path`` can be written; create nothing.

    Refuses a folder holding entries cimloc did not write (unless ``overwrite``), a path
    that is a file or lies under one, a location where a file cannot be created, and one
    with less than ``need_bytes`` free.  Returns the absolute path.
    """
    path = _abs(path)
    exists, _ours, others = _inspect(path)
    if exists and others and not overwrite:
        raise _refusal(path, others)
    probe_in(path if exists else _existing_ancestor(path), path, need_bytes)
    return path


def check_output_file(
    path: str | os.PathLike,
    *,
    overwrite: bool = False,
    kinds: tuple[str, ...] = (),
    owned: Callable[[Path], bool] | None = None,
    need_bytes: int = 1 << 20,
) -> Path:
    """Check, before any work, that the file ``path`` can be written (its folder created); create nothing.

    An existing file is refused (:class:`OutputFileError`) unless ``overwrite`` is given or
    cimloc wrote it: its own metadata names one of ``kinds``
    (:func:`cimloc.fileio.file_kind`; a kind ending in ``.`` matches as a prefix), or
    ``owned(path)`` says so.  Temporary files that killed writers of ``path`` left beside it
    are removed (:func:`cimloc.fileio.clean_temp_files`).  Returns the absolute path.
    """
    path = _abs(path)
    if path.is_dir():
        raise WriteError(path, "is a folder")
    if os.path.lexists(path) and not overwrite and not _owned_file(path, kinds, owned):
        raise OutputFileError("exists; pass --overwrite to replace it", path=path)
    probe_in(_existing_ancestor(path), path, need_bytes)
    clean_temp_files(path)
    return path


def _owned_file(path: Path, kinds: tuple[str, ...], owned: Callable[[Path], bool] | None) -> bool:
    """Whether the existing file ``path`` is one cimloc wrote, of the sort about to replace it."""
    if not path.is_file():
        return False
    kind = file_kind(path) if kinds else None
    if kind is not None and any(kind == k or (k.endswith(".") and kind.startswith(k)) for k in kinds):
        return True
    return owned is not None and bool(owned(path))


def _existing_ancestor(path: Path) -> Path:
    p = path.parent
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def probe_in(folder: Path, target: Path, need_bytes: int = 0) -> None:
    """Create and delete a file in ``folder``; a failure is a :class:`WriteError` naming ``target``."""
    if not folder.is_dir():
        raise WriteError(target, f"{folder} exists and is not a folder")
    try:
        fd, name = tempfile.mkstemp(prefix=".cimloc-probe-", dir=folder)
        os.close(fd)
        os.unlink(name)
        free = shutil.disk_usage(folder).free
    except OSError as exc:
        raise write_error(exc, target) from None
    if free < need_bytes:
        raise WriteError(target, f"needs about {need_bytes / 1e6:.1f} MB, {free / 1e6:.1f} MB free")


def clean_leftovers(path: str | os.PathLike) -> list[Path]:
    """Remove what a killed run on ``path`` left beside it; put back a folder lost mid-replacement.

    Call with the folder's lock held (as :func:`atomic_dir` does).  Returns what it removed.
    """
    path = _abs(path)
    removed = []
    olds = sorted(path.parent.glob(f".{path.name}.old-*"))
    if not os.path.lexists(path) and olds:  # killed between the two renames of the fallback
        os.rename(olds[-1], path)
        olds = olds[:-1]
    for p in [*path.parent.glob(f".{path.name}.partial-*"), *olds]:
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    try:
        make_dirs(path.parent)
    except WriteError as exc:
        raise WriteError(path, f"{exc.path}: {exc.reason}") from None
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(
                exclusive_lock(path.parent / f".{path.name}.lock", what=f"output folder {path}", remove=True)
            )
            clean_leftovers(path)
        except OSError as exc:
            raise write_error(exc, path) from None
        yield


def _fresh_dir(path: Path) -> Path:
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.partial-", dir=path.parent))
        os.chmod(tmp, 0o777 & ~umask())
    except OSError as exc:
        raise write_error(exc, path) from None
    return tmp


def _write_marker(folder: Path, entries: set[str]) -> None:
    write_json(folder / MARKER, {"written_by": "cimloc", "files": sorted(entries)})


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh hidden folder to fill; on success it becomes ``path`` (see the module docstring).

    Nothing appears at ``path`` unless the block succeeds; on an exception the folder is
    removed and ``path`` is left as it was.  ``overwrite`` allows writing into a folder
    holding entries cimloc did not write (they are kept).
    """
    path = _abs(path)
    with _locked(path):
        exists, ours, others = _inspect(path)
        if exists and others and not overwrite:
            raise _refusal(path, others)
        tmp = _fresh_dir(path)
        try:
            try:
                yield tmp
            except OSError as exc:
                if exc.filename is None:
                    raise write_error(exc, path) from None
                if _inside(exc.filename, tmp):
                    raise write_error(exc, path / _abs(exc.filename).relative_to(tmp)) from None
                raise
            except WriteError as exc:
                if _inside(exc.path, tmp):
                    raise WriteError(path / _abs(exc.path).relative_to(tmp), exc.reason) from None
                raise
            new = set(os.listdir(tmp)) - {MARKER}
            _write_marker(tmp, new)
            if not exists:
                os.rename(tmp, path)
            elif not others and not _is_cwd_or_above(path):
                _replace_whole(tmp, path)
            else:
                _merge(tmp, path, new, ours, others)
        except OSError as exc:
            raise write_error(exc, path) from None
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


def _inside(name, folder: Path) -> bool:
    return name is not None and folder in _abs(name).parents


def _is_cwd_or_above(path: Path) -> bool:
    cwd = Path.cwd()
    return cwd == path or path in cwd.parents


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap the folders ``a`` and ``b`` in one step (Linux ``renameat2``); False where not supported."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError, TypeError):  # no renameat2 (not Linux, old glibc)
        return False
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _replace_whole(tmp: Path, path: Path) -> None:
    """Make ``tmp`` the folder ``path``; the old folder ends at ``tmp`` (removed by the caller)."""
    if _exchange(tmp, path):
        return
    old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
    os.rmdir(old)
    os.rename(path, old)
    os.rename(tmp, path)
    os.rename(old, tmp)


def _merge(tmp: Path, path: Path, new: set[str], ours: set[str], others: set[str]) -> None:
    """Move ``tmp``'s entries into the existing folder ``path``, replacing only cimloc's own entries."""
    clash = sorted(new & others)
    if clash:
        raise OutputFolderError(
            f"would replace {clash[0]!r}, which cimloc did not write; move it away or choose another folder",
            path=path,
        )
    for name in sorted(new):
        src, dst = tmp / name, path / name
        if dst.is_dir() and not dst.is_symlink():
            if src.is_dir() and _exchange(src, dst):
                continue
            aside = Path(tempfile.mkdtemp(prefix=f".{name}.old-", dir=tmp))
            os.rename(dst, aside / name)
        elif src.is_dir() and os.path.lexists(dst):
            dst.unlink()
        os.replace(src, dst)
    for name in sorted(ours - new):  # cimloc's entries of the previous run that this run did not write
        p = path / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    _write_marker(path, new)


def add_file(folder: str | os.PathLike, name: str, text: str) -> Path:
    """Write the file ``name`` into the cimloc output ``folder`` (atomically) and list it in the marker.

    For a file written after the folder itself (the resolved ``config.toml`` of a run), so
    that the next run into the folder counts it as cimloc's own.
    """
    from cimloc.fileio import write_text

    folder = _abs(folder)
    with _locked(folder):
        listed = _listed(folder)
        out = write_text(folder / name, text)
        if listed is not None:
            _write_marker(folder, listed | {name})
    return out


@contextlib.contextmanager
def owned_dir(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Write into the folder ``path`` in place (for outputs built step by step, like the demo's).

    The same refusal as :func:`atomic_dir`; the folder is created with a marker, and when
    the block ends (also by an exception) the marker lists every entry except those that
    were there before and not cimloc's.  Entries of earlier runs that this run does not
    write again are removed first.
    """
    path = _abs(path)
    with _locked(path):
        exists, ours, others = _inspect(path)
        if exists and others and not overwrite:
            raise _refusal(path, others)
        make_dirs(path)
        for name in ours:
            p = path / name
            try:
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise write_error(exc, p) from None
        _write_marker(path, set())
        try:
            yield path
        finally:
            with contextlib.suppress(OSError, WriteError):
                _write_marker(path, set(os.listdir(path)) - {MARKER} - others)
