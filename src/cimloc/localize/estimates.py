"""Per-frame pose estimates from a weighted particle set: mean, best particle, bounds, covariance.

- the weighted mean pose: the weighted mean position and the weighted quaternion average
  (Markley et al., "Averaging quaternions", JGCD 2007: the principal eigenvector of
  ``sum_i w_i q_i q_i^T``, insensitive to the sign of each ``q_i``);
- the best particle (the largest weight: the MAP particle of eq. 3);
- per-axis bounds as in Fig. 8c: the weighted 2.5 % and 97.5 % quantiles of x, y, z and
  of roll, pitch, yaw (the angles taken as the mean's plus the particle's deviation in
  the tangent space, so that they never wrap around inside an interval);
- the 6x6 weighted covariance of ``[position (m), rotation vector of q_mean^-1 q_i (rad)]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from cimloc.geometry.rotations import (
    quat_multiply_nb,
    quat_to_euler_nb,
    quat_to_rotmat_nb,
    quat_weighted_mean,
    wrap_pi_nb,
)
from cimloc.localize.particles import ParticleSet, quat_euler

BOUND_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class PoseEstimate:
    """What the filter reports for one frame.

    Attributes
    ----------
    T_mean, T_best : (4, 4) float64
        Weighted mean pose and the largest-weight particle's pose (camera-to-world).
    lower, upper : (6,) float64
        Bounds of ``(x, y, z, roll, pitch, yaw)`` (m, rad): weighted 2.5 % / 97.5 % quantiles.
    covariance : (6, 6) float64
        Covariance of ``[position, rotation deviation]`` (m^2, rad^2).
    ess : float
        Effective sample size of the weights.
    n_particles : int
    updated : bool
        False when the frame carried no depth and only the prediction ran.
    """

    T_mean: np.ndarray
    T_best: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    covariance: np.ndarray
    ess: float
    n_particles: int
    updated: bool = True

    @property
    def position_std_m(self) -> np.ndarray:
        """Standard deviation of x, y, z (m)."""
        return np.sqrt(np.diag(self.covariance)[:3])


def weighted_quantile(x: np.ndarray, w: np.ndarray, qs: tuple[float, ...]) -> np.ndarray:
    """Weighted quantiles of each column of ``x`` (K, D) for probabilities ``qs``: ``(len(qs), D)``.

    Mid-point rule: the sorted sample ``i`` sits at ``(cumsum(w)_i - w_i / 2) / sum(w)`` of the
    distribution, linear interpolation in between, clamped to the extremes outside.
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    w = np.ascontiguousarray(w, dtype=np.float64)
    out = np.empty((len(qs), x.shape[1]))
    q = np.array(qs, dtype=np.float64)
    # read-only, as the fused step's compiled caller passes its module constant (numba freezes
    # globals read-only): one compiled signature for both callers, not two
    q.setflags(write=False)
    _weighted_quantile_kernel(x, w, q, out)
    return out


#: Samples from which :func:`stable_argsort` sorts by radix instead of merging.
RADIX_SORT_MIN = 1024


@njit(cache=True)
def stable_argsort(x):  # pragma: no cover - compiled
    """``np.argsort(x, kind="mergesort")`` of a float64 vector without NaN: the same permutation.

    From :data:`RADIX_SORT_MIN` samples, a least-significant-digit radix sort (11-bit
    digits of the float's bits made monotonic, -0.0 read as 0.0; passes whose digit is
    the same for every sample skipped): stable as the merge sort, so ties keep their
    order, and 4x faster at 20,000 samples.
    """
    n = x.shape[0]
    if n < RADIX_SORT_MIN:
        return np.argsort(x, kind="mergesort")
    buf = np.empty(n)
    for i in range(n):
        v = x[i]
        buf[i] = 0.0 if v == 0.0 else v
    bits = buf.view(np.uint64)
    keys = np.empty(n, dtype=np.uint64)
    top = np.uint64(1) << np.uint64(63)
    for i in range(n):
        k = bits[i]
        keys[i] = ~k if (k & top) else (k | top)
    idx = np.arange(n)
    tmp = np.empty(n, dtype=np.int64)
    kt = np.empty(n, dtype=np.uint64)
    cnt = np.empty(2049, dtype=np.int64)
    for p in range(6):
        sh = np.uint64(11 * p)
        cnt[:] = 0
        for i in range(n):
            cnt[np.int64((keys[i] >> sh) & np.uint64(0x7FF)) + 1] += 1
        if cnt.max() == n:
            continue
        for d in range(2048):
            cnt[d + 1] += cnt[d]
        for i in range(n):
            d = np.int64((keys[i] >> sh) & np.uint64(0x7FF))
            j = cnt[d]
            tmp[j] = idx[i]
            kt[j] = keys[i]
            cnt[d] = j + 1
        idx, tmp = tmp, idx
        keys, kt = kt, keys
    return idx


@njit(cache=True)
def _weighted_quantile_kernel(x, w, qs, out):  # pragma: no cover - compiled
    K, D = x.shape
    cdf = np.empty(K)
    xs = np.empty(K)
    col = np.empty(K)
    for d in range(D):
        col[:] = x[:, d]
        order = stable_argsort(col)
        total = 0.0
        for i in range(K):
            total += w[order[i]]
        c = 0.0
        for i in range(K):
            wi = w[order[i]]
            c += wi
            cdf[i] = (c - 0.5 * wi) / total
            xs[i] = x[order[i], d]
        out[:, d] = np.interp(qs, cdf, xs)


@njit(cache=True)
def _deviation_kernel(quat, q_mean, out):  # pragma: no cover - compiled
    """The rotation deviations ``d_k = q_mean^-1 q_k`` made unit with ``w >= 0`` (the first steps of
    :func:`~cimloc.geometry.rotations.quat_to_rotvec_nb`) into ``out (5, K)``: ``|xyz|``, ``w``, ``x``, ``y``, ``z``."""
    cw, cx, cy, cz = q_mean[0], -q_mean[1], -q_mean[2], -q_mean[3]
    for k in range(quat.shape[0]):
        w, x, y, z = quat_multiply_nb(cw, cx, cy, cz, quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3])
        n = np.sqrt(w * w + x * x + y * y + z * z)
        if w < 0:
            n = -n
        w, x, y, z = w / n, x / n, y / n, z / n
        out[0, k] = np.sqrt(x * x + y * y + z * z)
        out[1, k] = w
        out[2, k] = x
        out[3, k] = y
        out[4, k] = z


def tangent_inputs(quat: np.ndarray, q_mean: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What :func:`_tangent_kernel` needs of the rotations, its ``arctan2`` and ``arcsin`` in NumPy's
    vector loops (a scalar call each in a compiled loop cost most of the estimate at 20,000
    particles): ``dev (5, K)`` of :func:`_deviation_kernel`, ``half (K,)`` the half angle of each
    deviation and ``eul (K, 3)`` the particles' Euler angles (:func:`~cimloc.localize.particles.quat_euler`)."""
    dev = np.empty((5, quat.shape[0]))
    _deviation_kernel(quat, q_mean, dev)
    return dev, np.arctan2(dev[0], dev[1]), quat_euler(quat)


@njit(cache=True)
def _tangent_kernel(pos, w, dev, half, eul, q_mean, p_mean, cov, states):  # pragma: no cover - compiled
    """Mean position, 6x6 covariance and bound states of one weighted set in one pass.

    ``dev``, ``half``, ``eul``: :func:`tangent_inputs` of the set about ``q_mean``.  ``p_mean (3,)``:
    the weighted mean position; ``cov (6, 6)``: the weighted covariance of ``[position -
    p_mean, rotvec(q_mean^-1 q_i)]`` (the rotation vector as
    :func:`~cimloc.geometry.rotations.quat_to_rotvec_nb` forms it); ``states (K, 6)``: positions
    and the mean's Euler angles plus each particle's Euler deviation wrapped to (-pi, pi]
    (:func:`~cimloc.geometry.rotations.wrap_pi_nb`).
    """
    K = pos.shape[0]
    for a in range(3):
        s = 0.0
        for k in range(K):
            s += w[k] * pos[k, a]
        p_mean[a] = s
    eul_m = quat_to_euler_nb(q_mean[0], q_mean[1], q_mean[2], q_mean[3])
    d = np.empty(6)
    cov[:, :] = 0.0
    for k in range(K):
        for a in range(3):
            d[a] = pos[k, a] - p_mean[a]
        sn = dev[0, k]
        f = 2.0 if sn < 1e-12 else 2.0 * half[k] / sn
        d[3], d[4], d[5] = f * dev[2, k], f * dev[3, k], f * dev[4, k]
        for i in range(6):
            for j in range(6):
                cov[i, j] += w[k] * d[i] * d[j]
        for a in range(3):
            states[k, a] = pos[k, a]
            states[k, 3 + a] = eul_m[a] + wrap_pi_nb(eul[k, a] - eul_m[a])


@njit(cache=True)
def _pose_kernel(q, t):  # pragma: no cover - compiled
    """``pose_from_quat_trans(q, t)`` of one pose ``(4, 4)``, bit for bit (:func:`quat_to_rotmat_nb`)."""
    T = np.zeros((4, 4))
    R = quat_to_rotmat_nb(q[0], q[1], q[2], q[3])
    for i in range(3):
        for j in range(3):
            T[i, j] = R[3 * i + j]
        T[i, 3] = t[i]
    T[3, 3] = 1.0
    return T


def estimate_pose(particles: ParticleSet, updated: bool = True) -> PoseEstimate:
    """Weighted mean, best particle, Fig. 8c bounds and covariance of ``particles``.

    The mean quaternion is Markley's (:func:`~cimloc.geometry.rotations.quat_weighted_mean`); the rotation
    deviations live in the tangent space at the mean (camera frame); the angle bounds are
    the mean's Euler angles plus each particle's deviation from them, wrapped to
    (-pi, pi], so an interval never wraps around (:func:`_tangent_kernel`).
    """
    w = particles.weights
    q_mean = quat_weighted_mean(particles.quaternions, w)
    K = len(particles)
    p_mean = np.empty(3)
    cov = np.empty((6, 6))
    states = np.empty((K, 6))
    dev, half, eul = tangent_inputs(particles.quaternions, q_mean)
    _tangent_kernel(particles.positions, w, dev, half, eul, q_mean, p_mean, cov, states)
    T_mean = _pose_kernel(q_mean, p_mean)
    best = int(np.argmax(particles.log_weights))
    T_best = _pose_kernel(particles.quaternions[best], particles.positions[best])
    lo, hi = weighted_quantile(states, w, (0.025, 0.975))
    return PoseEstimate(
        T_mean=T_mean,
        T_best=T_best,
        lower=lo,
        upper=hi,
        covariance=cov,
        ess=float(1.0 / np.sum(w * w)),
        n_particles=K,
        updated=updated,
    )
