"""PCD point clouds (Point Cloud Library format): ``DATA ascii`` and ``DATA binary``.

Fields ``x y z`` are required; ``normal_x normal_y normal_z`` are read when present.
Points with non-finite coordinates are dropped: in PCD, NaN marks an invalid point of an
organized cloud (the format's own convention), not a corrupt file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.pointcloud import PointCloud

_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
    ("I", 8): "i8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("U", 8): "u8",
}
_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")


def read_pcd(path: str | os.PathLike) -> PointCloud:
    """Read a PCD file (ascii or binary; ``binary_compressed`` is refused with a clear error)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError("file not found; expected a PCD point cloud", path=path)
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    lineno = 0
    while "DATA" not in header:
        nl = raw.find(b"\n", pos)
        if nl < 0:
            raise DatasetError("header ends before its DATA line", path=path, line=lineno + 1)
        lineno += 1
        text = raw[pos:nl].decode("ascii", errors="replace").strip()
        pos = nl + 1
        if not text or text.startswith("#"):
            continue
        tok = text.split()
        if tok[0] not in _KEYS:
            raise DatasetError(
                f"unknown header keyword {tok[0]!r}; expected one of {list(_KEYS)}", path=path, line=lineno
            )
        header[tok[0]] = tok[1:]
    fields = header.get("FIELDS")
    if not fields:
        raise DatasetError("no FIELDS line", path=path, field="FIELDS")
    nf = len(fields)
    sizes = [int(s) for s in header.get("SIZE", ["4"] * nf)]
    types = header.get("TYPE", ["F"] * nf)
    counts = [int(c) for c in header.get("COUNT", ["1"] * nf)]
    if not (len(sizes) == len(types) == len(counts) == nf):
        raise DatasetError(
            f"FIELDS/SIZE/TYPE/COUNT have {nf}/{len(sizes)}/{len(types)}/{len(counts)} entries; expected equal counts",
            path=path,
            field="SIZE",
        )
    try:
        n = int(header["POINTS"][0]) if "POINTS" in header else int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
    except (KeyError, ValueError, IndexError):
        raise DatasetError("no valid POINTS (or WIDTH and HEIGHT) line", path=path, field="POINTS") from None
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise DatasetError(f"fields {fields} lack {missing}", path=path, field="FIELDS")
    mode = header["DATA"][0] if header["DATA"] else ""
    cols = []
    for f, s, t, c in zip(fields, sizes, types, counts):
        if (t, s) not in _TYPES:
            raise DatasetError(f"field {f!r} has TYPE {t} SIZE {s}; expected F4/F8/I1-8/U1-8", path=path, field="TYPE")
        cols.append((f, _TYPES[(t, s)], c))
    width = sum(c for _, _, c in cols)
    if mode == "ascii":
        lines = raw[pos:].decode("ascii", errors="replace").splitlines()
        lines = [ln for ln in lines if ln.strip()]
        if len(lines) < n:
            raise DatasetError(
                f"{len(lines)} data lines; expected POINTS = {n}", path=path, line=lineno + len(lines) + 1
            )
        rows = [ln.split() for ln in lines[:n]]
        for i, r in enumerate(rows):
            if len(r) != width:
                raise DatasetError(
                    f"{len(r)} values; expected {width} ({' '.join(fields)})", path=path, line=lineno + 1 + i
                )
        try:
            table = np.array(rows, dtype=np.float64).reshape(n, width)
        except ValueError:
            raise DatasetError("non-numeric value in the data section", path=path, line=lineno + 1) from None
        offsets = np.cumsum([0] + [c for _, _, c in cols])
        get = {f: table[:, offsets[k]] for k, (f, _, _) in enumerate(cols)}
    elif mode == "binary":
        dt = np.dtype([(f, "<" + t, (c,)) if c > 1 else (f, "<" + t) for f, t, c in cols])
        if len(raw) - pos < n * dt.itemsize:
            raise DatasetError(
                f"binary data holds {len(raw) - pos} bytes; expected {n * dt.itemsize}", path=path, field="DATA"
            )
        rec = np.frombuffer(raw, dtype=dt, count=n, offset=pos)
        get = {f: rec[f].astype(np.float64).reshape(n, -1)[:, 0] for f, _, _ in cols}
    else:
        raise DatasetError(f"DATA {mode!r} is not supported; expected 'ascii' or 'binary'", path=path, field="DATA")
    pts = np.stack([get[c] for c in "xyz"], axis=1)
    nrm = None
    if all(c in get for c in ("normal_x", "normal_y", "normal_z")):
        nrm = np.stack([get[c] for c in ("normal_x", "normal_y", "normal_z")], axis=1)
    keep = np.isfinite(pts).all(axis=1)
    return PointCloud(pts[keep], None if nrm is None else nrm[keep])
