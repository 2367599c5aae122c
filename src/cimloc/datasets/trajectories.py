"""Trajectory files: RGB-D Scenes v2 ``.pose``, TUM ``groundtruth.txt``, Open3D ``trajectory.log``.

Every reader returns camera-to-world poses ``T_wc`` float64 ``(F, 4, 4)`` and converts the
file's quaternion order to the code's (w, x, y, z):

- RGB-D Scenes v2 ``.pose``: one line per frame, ``qw qx qy qz tx ty tz``.
- TUM RGB-D: ``timestamp tx ty tz qx qy qz qw``; ``#`` comments (the format ``evo_traj tum``
  reads).
- Open3D / Redwood ``trajectory.log``: per frame a metadata line ``id id frame`` and four
  lines of a 4x4 camera-to-world matrix.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.fileio import atomic_path
from cimloc.geometry.errors import GeometryError
from cimloc.geometry.poses import pose_from_quat_trans, pose_to_quat_trans, pose_validate
from cimloc.geometry.rotations import quat_validate


def _read_table(path: Path, ncols: int, layout: str) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``ncols`` finite numbers, skipping blank and ``#`` lines.

    Returns the values ``(R, ncols)`` and the 1-based file line of each row.
    """
    if not path.is_file():
        raise DatasetError(f"file not found; expected {layout}", path=path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise DatasetError(f"not a text file; expected {layout}", path=path) from None
    rows, lines = [], []
    for i, ln in enumerate(text.splitlines(), start=1):
        s = ln.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.replace(",", " ").split()
        if len(tok) != ncols:
            raise DatasetError(f"{len(tok)} columns; expected {ncols} ({layout})", path=path, line=i)
        try:
            vals = [float(t) for t in tok]
        except ValueError:
            raise DatasetError(f"non-numeric value in {s!r}; expected {layout}", path=path, line=i) from None
        if not all(np.isfinite(vals)):
            raise DatasetError(f"non-finite value in {s!r}; expected finite numbers", path=path, line=i)
        rows.append(vals)
        lines.append(i)
    if not rows:
        raise DatasetError(f"no data lines; expected {layout}", path=path)
    return np.array(rows, dtype=np.float64), np.array(lines, dtype=np.int64)


def _poses_from_rows(path: Path, q_wxyz: np.ndarray, t: np.ndarray, lines: np.ndarray) -> np.ndarray:
    try:
        quat_validate(q_wxyz)
    except GeometryError as exc:
        i = exc.index or 0
        raise DatasetError(
            f"zero-norm quaternion {q_wxyz[i].tolist()} (w, x, y, z); expected a rotation",
            path=path,
            line=int(lines[i]),
            field="quaternion",
        ) from None
    return pose_from_quat_trans(q_wxyz, t)


def read_rgbd_scenes_poses(path: str | os.PathLike) -> np.ndarray:
    """Read an RGB-D Scenes v2 ``.pose`` file (``qw qx qy qz tx ty tz`` per line).

    Returns
    -------
    numpy.ndarray, float64, shape (F, 4, 4)
        Camera-to-world poses, one per frame.
    """
    path = Path(path)
    tab, lines = _read_table(path, 7, "'qw qx qy qz tx ty tz' per line")
    return _poses_from_rows(path, tab[:, 0:4], tab[:, 4:7], lines)


def write_rgbd_scenes_poses(path: str | os.PathLike, T_wc) -> Path:
    """Write poses ``(F, 4, 4)`` as an RGB-D Scenes v2 ``.pose`` file, atomically."""
    q, t = pose_to_quat_trans(pose_validate(T_wc, where="T_wc"))
    return _write_rows(Path(path), np.concatenate([q, t], axis=1).reshape(-1, 7), header=None)


def read_tum_trajectory(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory (``timestamp tx ty tz qx qy qz qw`` per line).

    Returns
    -------
    timestamps : numpy.ndarray, float64, shape (F,)
        Seconds.
    T_wc : numpy.ndarray, float64, shape (F, 4, 4)
    """
    path = Path(path)
    tab, lines = _read_table(path, 8, "'timestamp tx ty tz qx qy qz qw' per line")
    q_wxyz = tab[:, [7, 4, 5, 6]]
    return tab[:, 0].copy(), _poses_from_rows(path, q_wxyz, tab[:, 1:4], lines)


def write_tum_trajectory(path: str | os.PathLike, timestamps, T_wc) -> Path:
    """Write a TUM trajectory file (readable by ``evo_traj tum``), atomically, every value to full precision."""
    ts = np.asarray(timestamps, dtype=np.float64).reshape(-1)
    T = pose_validate(T_wc, where="T_wc").reshape(-1, 4, 4)
    if ts.shape[0] != T.shape[0]:
        raise DatasetError(
            f"{ts.shape[0]} timestamps for {T.shape[0]} poses; expected equal counts", field="timestamps"
        )
    q, t = pose_to_quat_trans(T)
    tab = np.concatenate([ts[:, None], t, q[:, 1:4], q[:, :1]], axis=1)
    return _write_rows(Path(path), tab, header="# timestamp tx ty tz qx qy qz qw", fmt="%.17g")


def _write_rows(path: Path, tab: np.ndarray, header: str | None, fmt: str = "%.9f") -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            if header:
                fh.write(header + "\n")
            np.savetxt(fh, tab, fmt=fmt)
    return path


def read_open3d_trajectory_log(path: str | os.PathLike) -> np.ndarray:
    """Read an Open3D / Redwood ``trajectory.log`` (metadata line + 4x4 matrix per frame).

    Returns
    -------
    numpy.ndarray, float64, shape (F, 4, 4)
        Camera-to-world poses, in file order.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError("file not found; expected an Open3D trajectory.log", path=path)
    lines = [(i, ln.split()) for i, ln in enumerate(path.read_text().splitlines(), start=1) if ln.strip()]
    if not lines:
        raise DatasetError("no data lines; expected blocks of 'id id frame' + 4 matrix rows", path=path)
    if len(lines) % 5:
        raise DatasetError(
            f"{len(lines)} non-empty lines; expected a multiple of 5 (metadata line + 4x4 matrix per frame)",
            path=path,
            line=lines[-1][0],
        )
    poses = np.empty((len(lines) // 5, 4, 4))
    for f in range(poses.shape[0]):
        meta_line, meta = lines[5 * f]
        if len(meta) != 3:
            raise DatasetError(f"{len(meta)} columns; expected 3 ('id id frame')", path=path, line=meta_line)
        for r in range(4):
            i, tok = lines[5 * f + 1 + r]
            if len(tok) != 4:
                raise DatasetError(f"{len(tok)} columns; expected 4 (a matrix row)", path=path, line=i)
            try:
                poses[f, r] = [float(x) for x in tok]
            except ValueError:
                raise DatasetError(f"non-numeric value in {' '.join(tok)!r}", path=path, line=i) from None
            if not np.isfinite(poses[f, r]).all():
                raise DatasetError(f"non-finite value in {' '.join(tok)!r}", path=path, line=i)
        if not np.allclose(poses[f, 3], [0, 0, 0, 1], atol=1e-6):
            raise DatasetError(
                f"last matrix row {poses[f, 3].tolist()}; expected [0, 0, 0, 1]", path=path, line=lines[5 * f + 4][0]
            )
    return poses


def write_open3d_trajectory_log(path: str | os.PathLike, T_wc) -> Path:
    """Write poses ``(F, 4, 4)`` as an Open3D ``trajectory.log``, atomically."""
    T = pose_validate(T_wc, where="T_wc").reshape(-1, 4, 4)
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            for f, M in enumerate(T):
                fh.write(f"{f} {f} {f + 1}\n")
                np.savetxt(fh, M, fmt="%.12f")
    return path


def associate_timestamps(
    t_query, t_ref, *, max_diff_s: float = 0.02, query_name: str = "query", ref_name: str = "reference"
) -> tuple[np.ndarray, np.ndarray]:
    """Match each query timestamp to the nearest reference timestamp within ``max_diff_s``.

    One-to-one greedy matching by increasing time difference (as TUM's ``associate.py``).

    Returns
    -------
    i_query, i_ref : numpy.ndarray, int64
        Indices of matched pairs, sorted by query time.

    Raises
    ------
    DatasetError
        When nothing matches; the message gives both time ranges and ``max_diff_s``.
    """
    tq = np.asarray(t_query, dtype=np.float64)
    tr = np.asarray(t_ref, dtype=np.float64)
    order = np.argsort(tr)
    trs = tr[order]
    cand_q, cand_r, cand_d = [], [], []
    if trs.size and tq.size:
        pos = np.searchsorted(trs, tq)
        for shift in (-1, 0):
            j = np.clip(pos + shift, 0, trs.size - 1)
            d = np.abs(trs[j] - tq)
            ok = d <= max_diff_s
            cand_q.append(np.nonzero(ok)[0])
            cand_r.append(order[j[ok]])
            cand_d.append(d[ok])
    if cand_q:
        cq, cr, cd = (np.concatenate(a) for a in (cand_q, cand_r, cand_d))
    else:
        cq = cr = np.zeros(0, dtype=np.int64)
        cd = np.zeros(0)
    used_q, used_r, pairs = set(), set(), []
    for k in np.argsort(cd, kind="stable"):
        a, b = int(cq[k]), int(cr[k])
        if a not in used_q and b not in used_r:
            used_q.add(a)
            used_r.add(b)
            pairs.append((a, b))
    if not pairs:
        rq = f"[{tq.min():.6f}, {tq.max():.6f}]" if tq.size else "[]"
        rr = f"[{tr.min():.6f}, {tr.max():.6f}]" if tr.size else "[]"
        raise DatasetError(
            f"found no matching timestamps between {query_name} {rq} and {ref_name} {rr} with "
            f"max. time diff {max_diff_s} s",
            field="timestamps",
        )
    pairs.sort()
    arr = np.array(pairs, dtype=np.int64)
    return arr[:, 0], arr[:, 1]
