"""Shipping a sweep's input files to Dask workers that do not share this machine's files.

A scene given as a path (a ``.ply`` cloud with its ``.pose``, a dataset folder, or
``sceneNN`` from the shared data folder) is read where the sweep is started, sent to
every worker once (``client.scatter(..., broadcast=True)``) and written there into a
private temporary folder, which :func:`cimloc.studies.scenes.load_scene` then reads in
place of the path.  The scene spec (and so every cell id and seed) stays what the user
typed; only where the bytes are read from changes.  The procedural scene needs no files.
"""

from __future__ import annotations

import atexit
import re
import shutil
import tempfile
from pathlib import Path

from cimloc.studies.errors import StudyError

#: Largest input a sweep ships (a bigger dataset belongs on storage the workers share).
MAX_BYTES = 2 * 2**30

_installed: dict[str, Path] = {}


def scene_files(spec: str) -> tuple[Path, list[str], str] | None:
    """``(root, files relative to root, target relative to root)`` of a scene spec, or None if it needs no files."""
    if spec in ("none",) or re.fullmatch(r"synthetic(?::\d+)?", spec):
        return None
    m = re.fullmatch(r"scene(\d\d)", spec)
    if m:
        from cimloc.paths import shared_data_dir

        root = shared_data_dir() / "rgbd-scenes-v2"
        return root, [f"{m.group(1)}_ascii.ply", f"{m.group(1)}.pose"], f"{m.group(1)}_ascii.ply"
    p = Path(spec)
    if p.is_file():
        files = [p.name]
        n = re.match(r"(\d+)", p.stem)
        if n and (p.parent / f"{n.group(1)}.pose").is_file():
            files.append(f"{n.group(1)}.pose")
        return p.parent, files, p.name
    if p.is_dir():
        files = sorted(str(f.relative_to(p)) for f in p.rglob("*") if f.is_file())
        return p, files, "."
    raise StudyError(f"scene {spec!r} not found on this machine", path=p, field="scenes")


def pack_scenes(specs) -> dict[str, dict]:
    """The files of every scene in ``specs`` that needs some: ``{spec: {"target": ..., "files": {rel: bytes}}}``."""
    out, total = {}, 0
    for spec in specs:
        found = scene_files(spec)
        if found is None:
            continue
        root, names, target = found
        files = {}
        for name in names:
            try:
                files[name] = (root / name).read_bytes()
            except OSError as exc:
                raise StudyError(f"cannot read ({exc.strerror})", path=root / name, field="scenes") from None
            total += len(files[name])
        if total > MAX_BYTES:
            raise StudyError(
                f"the scenes' files exceed {MAX_BYTES / 2**30:.0f} GiB; put them on storage the workers share "
                "and give that path",
                field="scenes",
            )
        out[spec] = {"target": target, "files": files}
    return out


def install(shipped: dict[str, dict]) -> None:
    """On a worker: write each shipped scene once per process and point the scene loader at the copy."""
    from cimloc.studies import scenes

    for spec, pack in shipped.items():
        if spec in _installed:
            continue
        root = Path(tempfile.mkdtemp(prefix="cimloc-shipped-"))
        atexit.register(shutil.rmtree, root, True)
        for name, data in pack["files"].items():
            dst = root / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_bytes(data)
        _installed[spec] = root / pack["target"] if pack["target"] != "." else root
        scenes.LOCAL_COPIES[spec] = _installed[spec]


__all__ = ["pack_scenes", "install", "scene_files", "MAX_BYTES"]
