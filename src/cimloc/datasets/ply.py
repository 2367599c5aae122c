"""PLY point clouds and meshes: reading (ascii, binary little/big endian) and writing.

Only the ``vertex`` element is read (``x y z`` and, when all three are present,
``nx ny nz``); other elements are skipped.  Every malformed input raises
:class:`~cimloc.datasets.errors.DatasetError` naming the file and the header or data line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.pointcloud import PointCloud, TriangleMesh
from cimloc.fileio import atomic_path

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass
class _Element:
    name: str
    count: int
    line: int
    props: list[tuple[str, str, str | None]] = field(default_factory=list)  # (name, type, list count type)

    @property
    def has_list(self) -> bool:
        return any(p[2] is not None for p in self.props)


def _parse_header(path: Path, raw: bytes) -> tuple[str, list[_Element], int, int]:
    """Parse the header; returns (format, elements, body byte offset, header line count)."""
    if not raw.startswith(b"ply"):
        raise DatasetError(f"not a PLY file: starts with {raw[:8]!r}; expected 'ply'", path=path, line=1)
    end = raw.find(b"end_header")
    if end < 0:
        raise DatasetError("no 'end_header' line; the PLY header is truncated", path=path)
    nl = raw.find(b"\n", end)
    body = len(raw) if nl < 0 else nl + 1
    try:
        lines = raw[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise DatasetError("PLY header is not ASCII text", path=path) from None
    fmt = None
    elements: list[_Element] = []
    for i, text in enumerate(lines[1:], start=2):
        tok = text.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            if len(tok) != 3 or tok[1] not in _FORMATS:
                raise DatasetError(
                    f"format line {text!r}; expected 'format ascii|binary_little_endian|binary_big_endian 1.0'",
                    path=path,
                    line=i,
                    field="format",
                )
            fmt = tok[1]
        elif tok[0] == "element":
            if len(tok) != 3 or not tok[2].isdigit():
                raise DatasetError(f"element line {text!r}; expected 'element NAME COUNT'", path=path, line=i)
            elements.append(_Element(tok[1], int(tok[2]), i))
        elif tok[0] == "property":
            if not elements:
                raise DatasetError("property before any element", path=path, line=i)
            if len(tok) == 5 and tok[1] == "list":
                if tok[2] not in _PLY_TYPES or tok[3] not in _PLY_TYPES:
                    raise DatasetError(
                        f"list property types {tok[2]!r} {tok[3]!r}; expected PLY types {sorted(set(_PLY_TYPES))}",
                        path=path,
                        line=i,
                    )
                elements[-1].props.append((tok[4], _PLY_TYPES[tok[3]], _PLY_TYPES[tok[2]]))
            elif len(tok) == 3 and tok[1] in _PLY_TYPES:
                elements[-1].props.append((tok[2], _PLY_TYPES[tok[1]], None))
            else:
                raise DatasetError(
                    f"property line {text!r}; expected 'property TYPE NAME' or "
                    "'property list COUNT_TYPE ITEM_TYPE NAME'",
                    path=path,
                    line=i,
                )
        else:
            raise DatasetError(f"unknown header keyword {tok[0]!r}", path=path, line=i)
    if fmt is None:
        raise DatasetError("no 'format' line in the PLY header", path=path, field="format")
    return fmt, elements, body, len(lines) + 1


def _vertex_arrays(path: Path, elem: _Element, table: np.ndarray, first_line: int | None) -> PointCloud:
    names = [p[0] for p in elem.props]
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise DatasetError(
            f"vertex element lacks properties {missing}; has {names}", path=path, line=elem.line, field="vertex"
        )
    cols = {n: k for k, n in enumerate(names)}
    pts = np.stack([table[:, cols[c]] for c in "xyz"], axis=1).astype(np.float64)
    nrm = None
    if all(c in cols for c in ("nx", "ny", "nz")):
        nrm = np.stack([table[:, cols[c]] for c in ("nx", "ny", "nz")], axis=1).astype(np.float64)
    check = pts if nrm is None else np.concatenate([pts, nrm], axis=1)
    bad = ~np.isfinite(check).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        where = {"line": first_line + i} if first_line is not None else {"field": f"vertex {i}"}
        raise DatasetError(f"non-finite vertex values {check[i].tolist()}; expected finite numbers", path=path, **where)
    return PointCloud(pts, nrm)


def _read_ascii(path: Path, raw: bytes, elements: list[_Element], body: int, header_lines: int) -> PointCloud:
    try:
        lines = raw[body:].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise DatasetError("ASCII PLY body holds non-ASCII bytes", path=path) from None
    pos = 0
    for elem in elements:
        if elem.name != "vertex":
            pos += elem.count
            continue
        chunk = lines[pos : pos + elem.count]
        first = header_lines + pos + 1
        if len(chunk) < elem.count:
            raise DatasetError(
                f"file ends after {len(chunk)} of {elem.count} vertex lines", path=path, line=first + len(chunk)
            )
        if elem.has_list:
            raise DatasetError(
                "list properties in the vertex element are not supported", path=path, line=elem.line, field="vertex"
            )
        rows = [ln.split() for ln in chunk]
        lens = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
        bad = np.nonzero(lens != len(elem.props))[0]
        if bad.size:
            i = int(bad[0])
            raise DatasetError(
                f"{lens[i]} values; expected {len(elem.props)} ({' '.join(p[0] for p in elem.props)})",
                path=path,
                line=first + i,
            )
        try:
            table = np.array(rows, dtype=np.float64)
        except ValueError:
            for i, r in enumerate(rows):
                try:
                    [float(x) for x in r]
                except ValueError:
                    raise DatasetError(
                        f"non-numeric value in {chunk[i].strip()!r}; expected numbers", path=path, line=first + i
                    ) from None
            raise
        return _vertex_arrays(path, elem, table.reshape(-1, len(elem.props)), first)
    raise DatasetError("no 'vertex' element in the PLY header", path=path, field="vertex")


def _read_binary(path: Path, raw: bytes, elements: list[_Element], body: int, order: str) -> PointCloud:
    offset = body
    for elem in elements:
        if elem.name != "vertex":
            if elem.count and elem.has_list:
                raise DatasetError(
                    f"binary element {elem.name!r} with list properties comes before the vertex element; not supported",
                    path=path,
                    line=elem.line,
                )
            offset += elem.count * sum(np.dtype(p[1]).itemsize for p in elem.props)
            continue
        if elem.has_list:
            raise DatasetError(
                "list properties in the vertex element are not supported", path=path, line=elem.line, field="vertex"
            )
        dt = np.dtype([(p[0], order + p[1]) for p in elem.props])
        need = elem.count * dt.itemsize
        if len(raw) - offset < need:
            raise DatasetError(
                f"binary body holds {max(len(raw) - offset, 0)} bytes; expected {need} for "
                f"{elem.count} vertices of {dt.itemsize} bytes",
                path=path,
                field="vertex",
            )
        rec = np.frombuffer(raw, dtype=dt, count=elem.count, offset=offset)
        table = (
            np.stack([rec[p[0]].astype(np.float64) for p in elem.props], axis=1)
            if elem.count
            else np.zeros((0, len(elem.props)))
        )
        return _vertex_arrays(path, elem, table, None)
    raise DatasetError("no 'vertex' element in the PLY header", path=path, field="vertex")


def read_ply(path: str | os.PathLike) -> PointCloud:
    """Read the vertices (and normals) of a PLY file (ascii or binary).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    PointCloud
        float64 points in the file's units (metres for every dataset here) and the
        normals when the vertex element has ``nx ny nz``.

    Raises
    ------
    DatasetError
        Missing file, bad magic or header, truncated body, wrong value count on a line,
        non-numeric or non-finite values; the message names the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError("file not found; expected a PLY point cloud", path=path)
    raw = path.read_bytes()
    fmt, elements, body, header_lines = _parse_header(path, raw)
    if fmt == "ascii":
        return _read_ascii(path, raw, elements, body, header_lines)
    return _read_binary(path, raw, elements, body, _FORMATS[fmt])


def _write_ply(path: Path, vertex: dict[str, np.ndarray], faces: np.ndarray | None, ascii: bool) -> Path:
    n = next(iter(vertex.values())).shape[0]
    head = [
        "ply",
        f"format {'ascii' if ascii else 'binary_little_endian'} 1.0",
        "comment written by cimloc",
        f"element vertex {n}",
    ]
    head += [f"property double {k}" for k in vertex]
    if faces is not None:
        head += [f"element face {faces.shape[0]}", "property list uchar int vertex_indices"]
    head.append("end_header")
    table = np.stack(list(vertex.values()), axis=1).astype(np.float64)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(("\n".join(head) + "\n").encode("ascii"))
            if ascii:
                np.savetxt(fh, table, fmt="%.9g")
                if faces is not None:
                    np.savetxt(fh, np.concatenate([np.full((faces.shape[0], 1), 3), faces], axis=1), fmt="%d")
            else:
                fh.write(table.astype("<f8").tobytes())
                if faces is not None:
                    rec = np.empty(faces.shape[0], dtype=[("n", "u1"), ("v", "<i4", (3,))])
                    rec["n"] = 3
                    rec["v"] = faces
                    fh.write(rec.tobytes())
    return path


def write_ply(path: str | os.PathLike, cloud: PointCloud, *, ascii: bool = False) -> Path:
    """Write a point cloud (with normals when present) as PLY, atomically; doubles, binary by default."""
    vertex = {c: cloud.points[:, k] for k, c in enumerate("xyz")}
    if cloud.normals is not None:
        vertex.update({c: cloud.normals[:, k] for k, c in enumerate(("nx", "ny", "nz"))})
    return _write_ply(Path(path), vertex, None, ascii)


def write_mesh_ply(path: str | os.PathLike, mesh: TriangleMesh, *, ascii: bool = False) -> Path:
    """Write a triangle mesh as PLY (``vertex`` + ``face`` elements), atomically."""
    vertex = {c: mesh.vertices[:, k] for k, c in enumerate("xyz")}
    return _write_ply(Path(path), vertex, mesh.triangles, ascii)
