"""Projective point-to-plane ICP between two depth images, compiled (KinectFusion's frame-to-frame tracking).

The odometry of ``--odometry icp`` (:func:`cimloc.localize.odometry.icp_odometry`), with no
optional dependency and the same numbers on every run (serial sums in a fixed order):

- *vertex and normal maps* (:func:`vertex_normal_maps`), after an edge-preserving box filter of
  the depth (:func:`smooth_depth`): every valid pixel back-projected
  (eq. 5a inverted), its normal the direction of least spread of the valid vertices in a
  ``(2r+1)^2`` window within a depth-jump tolerance, oriented towards the camera;
- *projective association* (Newcombe et al., KinectFusion, ISMAR 2011; Blais & Levine
  1995): a source pixel's vertex, moved by the current estimate into the target camera, is
  paired with the target vertex at the pixel it projects to, if they lie within a distance
  and their normals within an angle;
- *Gauss-Newton* on the six parameters of a small motion applied on the left of the estimate,
  point-to-plane residuals ``n_t . (T p - q)`` with Huber weights
  (:func:`accumulate_point_to_plane`), coarse to fine over source pixel strides 4s, 2s, s;
- *weak directions held at the initial guess* (:func:`damped_step`): each step is damped by a
  share of the information matrix's trace (rotation about the matches' centroid in arc
  length, translation), so a bare wall fixes the distance and the tilt while the slide
  along it stays at the constant-velocity guess instead of wandering (as solution remapping
  does, Zhang, Kaess & Singh, ICRA 2016, but softly: a direction fixed weakly still converges
  over the iterations).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cimloc.geometry.rotations import quat_from_rotvec, quat_to_rotmat

#: Source pixels of the finest level at most (the pixel stride ``s`` is chosen for it).
MAX_SOURCE_PIXELS = 12000
#: Correspondence distance (m) and least normal agreement (cosine) of the three levels, coarse to fine.
LEVELS = ((4, 0.30, 12), (2, 0.15, 8), (1, 0.06, 6))  # (stride factor, max distance m, iterations)
MIN_NORMAL_COS = 0.8
#: Huber threshold of the point-to-plane residual (m).
HUBER_M = 0.02
#: Half-width (pixels) of the edge-preserving box filter of the depth before the maps (:func:`smooth_depth`,
#: KinectFusion filters bilaterally).  On the procedural flight (160x120, Kinect noise) it took the mean
#: increment error from 0.78 to 0.19 cm at 0.3 m/s and from 0.36 to 0.18 cm at 2 m/s (100 frames).
SMOOTH_PX = 1
#: Levenberg damping as a share of the information's trace (:func:`damped_step`).  On the
#: procedural flight at 2 m/s, frames along one wall (0.2-0.6 % of the information along the
#: weakest direction) erred by up to 35 cm undamped and 7 cm with that direction dropped
#: outright, 0.9 cm damped (docs/measurements.md, "Local mode without ground-truth odometry").
DAMPING_SHARE = 0.01


@njit(cache=True)
def vertex_normal_maps(depth, fx, fy, cx, cy, r, jump):  # pragma: no cover - compiled
    """Vertex ``V (H, W, 3)`` and unit normal ``N (H, W, 3)`` maps of a depth image; ``ok (H, W)`` where both exist.

    A pixel's normal is the eigenvector of the smallest eigenvalue of the covariance of the
    valid vertices within ``r`` pixels whose depth is within ``jump`` times its own depth
    (at least 6 of them), pointing towards the camera (``n . V < 0``).
    """
    H, W = depth.shape
    V = np.zeros((H, W, 3))
    N = np.zeros((H, W, 3))
    ok = np.zeros((H, W), dtype=np.bool_)
    for v in range(H):
        for u in range(W):
            z = depth[v, u]
            if np.isfinite(z) and z > 0:
                V[v, u, 0] = (u - cx) * z / fx
                V[v, u, 1] = (v - cy) * z / fy
                V[v, u, 2] = z
    C = np.empty((3, 3))
    for v in range(H):
        for u in range(W):
            z = V[v, u, 2]
            if z <= 0:
                continue
            n = 0
            s = np.zeros(3)
            C[:] = 0.0
            for dv in range(-r, r + 1):
                vv = v + dv
                if vv < 0 or vv >= H:
                    continue
                for du in range(-r, r + 1):
                    uu = u + du
                    if uu < 0 or uu >= W:
                        continue
                    zz = V[vv, uu, 2]
                    if zz <= 0 or abs(zz - z) > jump * z:
                        continue
                    n += 1
                    for i in range(3):
                        s[i] += V[vv, uu, i]
                        for j in range(3):
                            C[i, j] += V[vv, uu, i] * V[vv, uu, j]
            if n < 6:
                continue
            for i in range(3):
                for j in range(3):
                    C[i, j] = C[i, j] / n - s[i] * s[j] / (n * n)
            w, E = np.linalg.eigh(C)
            nx, ny, nz = E[0, 0], E[1, 0], E[2, 0]
            if nx * V[v, u, 0] + ny * V[v, u, 1] + nz * V[v, u, 2] > 0:
                nx, ny, nz = -nx, -ny, -nz
            N[v, u, 0] = nx
            N[v, u, 1] = ny
            N[v, u, 2] = nz
            ok[v, u] = True
    return V, N, ok


@njit(cache=True)
def accumulate_point_to_plane(
    Vs, Ns, oks, Vt, Nt, okt, R, t, fx, fy, cx, cy, stride, max_dist, min_cos, huber, matched
):  # pragma: no cover - compiled
    """One Gauss-Newton system of projective point-to-plane ICP: ``(H (6, 6), g (6,), moments (7,), count)``.

    For every ``stride``-th source pixel with a vertex ``p`` and normal: ``q = R p + t`` is
    projected into the target image; with the target's vertex ``y`` and normal ``n`` there,
    the pair counts when ``|q - y| <= max_dist`` and ``(R n_s) . n >= min_cos``.  Residual
    ``e = n . (q - y)``, Jacobian ``J = (q x n, n)`` of a motion ``(omega, v)`` applied on the
    left (``q -> q + omega x q + v``), Huber weight ``w = min(1, huber / |e|)``:
    ``H = sum w J J^T``, ``g = sum w J e``.  ``moments`` are the matched target vertices'
    ``sum y`` (3), ``sum |y|^2`` and 0-padding; ``matched (H, W)`` marks the target pixels used.
    """
    H, W = oks.shape
    Ht, Wt = okt.shape
    A = np.zeros((6, 6))
    g = np.zeros(6)
    mom = np.zeros(7)
    count = 0
    J = np.empty(6)
    for v in range(0, H, stride):
        for u in range(0, W, stride):
            if not oks[v, u]:
                continue
            px, py, pz = Vs[v, u, 0], Vs[v, u, 1], Vs[v, u, 2]
            qx = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0]
            qy = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1]
            qz = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2]
            if qz <= 0:
                continue
            ut = int(np.floor(fx * qx / qz + cx + 0.5))
            vt = int(np.floor(fy * qy / qz + cy + 0.5))
            if ut < 0 or ut >= Wt or vt < 0 or vt >= Ht or not okt[vt, ut]:
                continue
            dx = qx - Vt[vt, ut, 0]
            dy = qy - Vt[vt, ut, 1]
            dz = qz - Vt[vt, ut, 2]
            if dx * dx + dy * dy + dz * dz > max_dist * max_dist:
                continue
            nx, ny, nz = Nt[vt, ut, 0], Nt[vt, ut, 1], Nt[vt, ut, 2]
            sx, sy, sz = Ns[v, u, 0], Ns[v, u, 1], Ns[v, u, 2]
            rn = (
                (R[0, 0] * sx + R[0, 1] * sy + R[0, 2] * sz) * nx
                + (R[1, 0] * sx + R[1, 1] * sy + R[1, 2] * sz) * ny
                + (R[2, 0] * sx + R[2, 1] * sy + R[2, 2] * sz) * nz
            )
            if rn < min_cos:
                continue
            e = nx * dx + ny * dy + nz * dz
            w = 1.0 if abs(e) <= huber else huber / abs(e)
            J[0] = qy * nz - qz * ny
            J[1] = qz * nx - qx * nz
            J[2] = qx * ny - qy * nx
            J[3] = nx
            J[4] = ny
            J[5] = nz
            for i in range(6):
                g[i] += w * J[i] * e
                for j in range(6):
                    A[i, j] += w * J[i] * J[j]
            y0, y1, y2 = Vt[vt, ut, 0], Vt[vt, ut, 1], Vt[vt, ut, 2]
            mom[0] += y0
            mom[1] += y1
            mom[2] += y2
            mom[3] += y0 * y0 + y1 * y1 + y2 * y2
            matched[vt, ut] = True
            count += 1
    return A, g, mom, count


def _skew(c: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])


def damped_step(A: np.ndarray, g: np.ndarray, moments: np.ndarray, count: int, share: float) -> np.ndarray:
    """The Gauss-Newton step ``(omega, v)`` of ``A x = -g``, damped along the directions the matches hardly fix.

    The system is taken to the centred, scaled parameters of
    :func:`cimloc.localize.odometry.pose_constraint` (rotation about the matches' centroid ``c``
    times their RMS distance ``L`` from it, translation): ``x = M^T y`` with
    ``M = [[I/L, -[c]x/L], [0, I]]``, and ``(M A M^T + lambda I) y = -M g`` is solved with
    ``lambda = share * trace(M A M^T)`` (Levenberg's damping): a direction holding much more
    than ``share`` of the information takes the full Gauss-Newton step, one holding none
    keeps its current value, and one in between converges over the iterations.
    """
    c = moments[:3] / count
    L2 = moments[3] / count - float(c @ c)
    L = float(np.sqrt(max(L2, 1e-12)))
    M = np.eye(6)
    M[:3, :3] /= L
    M[:3, 3:] = -_skew(c) / L
    Ac = M @ A @ M.T
    y = -np.linalg.solve(Ac + share * float(np.trace(Ac)) * np.eye(6), M @ g)
    return M.T @ y


def _exp_left(x: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``exp(x) T`` for a small motion ``x = (omega, v)`` (rotation vector, translation), first-order in ``v``."""
    D = np.eye(4)
    D[:3, :3] = quat_to_rotmat(quat_from_rotvec(x[:3]))
    D[:3, 3] = x[3:]
    return D @ T


@njit(cache=True)
def smooth_depth(depth, r, jump):  # pragma: no cover - compiled
    """Each valid depth replaced by the mean of the valid depths within ``r`` pixels and ``jump`` of it (relative)."""
    H, W = depth.shape
    out = np.zeros((H, W))
    for v in range(H):
        for u in range(W):
            z = depth[v, u]
            if not (np.isfinite(z) and z > 0):
                continue
            acc = 0.0
            n = 0
            for vv in range(max(0, v - r), min(H, v + r + 1)):
                for uu in range(max(0, u - r), min(W, u + r + 1)):
                    zz = depth[vv, uu]
                    if np.isfinite(zz) and zz > 0 and abs(zz - z) <= jump * z:
                        acc += zz
                        n += 1
            out[v, u] = acc / n
    return out


def depth_maps(depth_m: np.ndarray, camera, r: int = 2, jump: float = 0.05, smooth: int = SMOOTH_PX):
    """:func:`vertex_normal_maps` of a depth image (first :func:`smooth_depth` over ``smooth`` pixels) with the
    camera's intrinsics."""
    d = np.ascontiguousarray(depth_m, dtype=np.float64)
    if smooth > 0:
        d = smooth_depth(d, smooth, jump)
    return vertex_normal_maps(d, float(camera.fx), float(camera.fy), float(camera.cx), float(camera.cy), r, jump)


def register(source, target, camera, init: np.ndarray, *, damping: float = DAMPING_SHARE):
    """Projective ICP of the ``source`` maps (frame t) onto the ``target`` maps (frame t-1), from ``init``.

    ``source`` and ``target`` are :func:`depth_maps` results; returns ``(T (4, 4), fitness,
    points (P, 3), normals (P, 3))``: the estimate of ``u_t`` (source camera to target
    camera), the share of valid source pixels matched at the finest level, and the matched
    target vertices and normals there.
    """
    Vs, Ns, oks = source
    Vt, Nt, okt = target
    H, W = oks.shape
    s = max(1, int(np.sqrt(H * W / MAX_SOURCE_PIXELS)))
    T = np.asarray(init, dtype=np.float64).copy()
    fx, fy, cx, cy = float(camera.fx), float(camera.fy), float(camera.cx), float(camera.cy)
    matched = np.zeros(okt.shape, dtype=np.bool_)
    count = 0
    for k, max_dist, iters in LEVELS:
        for _ in range(iters):
            matched[:] = False
            R = np.ascontiguousarray(T[:3, :3])
            t = np.ascontiguousarray(T[:3, 3])
            A, g, mom, count = accumulate_point_to_plane(
                Vs, Ns, oks, Vt, Nt, okt, R, t, fx, fy, cx, cy, k * s, max_dist, MIN_NORMAL_COS, HUBER_M, matched
            )
            if count < 6:
                break
            x = damped_step(A, g, mom, count, damping)
            T = _exp_left(x, T)
            if np.linalg.norm(x[:3]) < 1e-6 and np.linalg.norm(x[3:]) < 1e-6:
                break
    # the matches of the final estimate, for the fitness and the constraint check
    R = np.ascontiguousarray(T[:3, :3])
    t = np.ascontiguousarray(T[:3, 3])
    matched[:] = False
    _, _, _, count = accumulate_point_to_plane(
        Vs, Ns, oks, Vt, Nt, okt, R, t, fx, fy, cx, cy, s, LEVELS[-1][1], MIN_NORMAL_COS, HUBER_M, matched
    )
    n_src = int(oks[::s, ::s].sum())
    fitness = count / n_src if n_src else 0.0
    return T, fitness, Vt[matched], Nt[matched]


__all__ = [
    "MAX_SOURCE_PIXELS",
    "SMOOTH_PX",
    "LEVELS",
    "MIN_NORMAL_COS",
    "HUBER_M",
    "DAMPING_SHARE",
    "vertex_normal_maps",
    "smooth_depth",
    "accumulate_point_to_plane",
    "damped_step",
    "depth_maps",
    "register",
]
