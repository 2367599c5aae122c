"""ngspice analyses of programmed columns: currents at given input points and the 3-D peak.

A *column* here is one full six-transistor inverter (Fig. 3a) with its own threshold
shifts (``delvto``, (6,), :data:`~cimloc.device.spice.TRANSISTORS` order).  Many columns
go into one netlist as copies, each with its own input offsets
(:func:`~cimloc.device.spice.inverter_netlist`), so that

- :func:`column_currents` puts every copy at its own input point and solves one DC
  operating point for all of them;
- :func:`column_peaks` sweeps a small cube around every copy's own guess in one run and
  takes the peak from a quadratic fit of ``ln I`` over the cube, re-centred until the peak
  lies inside it.

The peak of a column is where its current is largest over the three inputs together (the
3-D maximum): the point the component mean of a map stands for.  The 1-D peaks of the
card (``fits.peaks_1d``, ``dmu_dvth``) are those of one input's sweep with the other two
held at VDD/2, a different quantity as soon as the current is not separable.
"""

from __future__ import annotations

import numpy as np

from cimloc.device.errors import DeviceInputError, SpiceError
from cimloc.device.spice import InverterSpec, SpiceDeck

__all__ = ["column_currents", "column_peaks", "MAX_COPIES", "OP_COPIES"]

#: Inverter copies per ngspice run (larger batches are split over several runs).
MAX_COPIES = 400
#: Copies per operating-point run of :func:`column_currents`: a run's Newton iterations are those of its
#: slowest copy and its sparse matrix grows with the copies, so 100 copies cost half the ngspice time per
#: point of 400 (measured: 8.5 s against 17.5 s of CPU for 400 points; 25 copies, 9.3 s).
OP_COPIES = 100


def _delvtos(delvtos) -> np.ndarray:
    d = np.atleast_2d(np.asarray(delvtos, dtype=float))
    if d.ndim != 2 or d.shape[1] != 6 or not np.all(np.isfinite(d)):
        raise DeviceInputError(f"expected finite (k, 6) threshold shifts (V), got shape {d.shape}", field="delvtos")
    return d


def column_currents(
    spec: InverterSpec, delvtos, points_V, timeout_s: float = 300.0, workers: int | None = None
) -> np.ndarray:
    """Supply current (A) of each column at each of its input points, by ngspice DC operating points.

    The points go :data:`OP_COPIES` copies to a run, ``workers`` runs at a time (default: the
    CPU count); each run is independent, so the currents do not depend on ``workers``.

    Parameters
    ----------
    spec : InverterSpec
        Design point (its own ``delvto`` is ignored; ``delvtos`` are the columns).
    delvtos : array_like, shape (k, 6)
        Threshold shifts of the columns (V).
    points_V : array_like, shape (k, P, 3)
        Input voltages (V_X, V_Y, V_Z) of each column's points.

    Returns
    -------
    numpy.ndarray, shape (k, P)
    """
    d = _delvtos(delvtos)
    pts = np.asarray(points_V, dtype=float)
    if pts.ndim != 3 or pts.shape[0] != len(d) or pts.shape[2] != 3 or not np.all(np.isfinite(pts)):
        raise DeviceInputError(
            f"expected finite ({len(d)}, P, 3) input points, got shape {pts.shape}", field="points_V"
        )
    import os
    from concurrent.futures import ThreadPoolExecutor

    k, P = pts.shape[:2]
    rows_d = np.repeat(d, P, axis=0)
    rows_v = pts.reshape(-1, 3)

    def run(s: int) -> np.ndarray:
        e = min(s + OP_COPIES, k * P)
        deck = SpiceDeck(spec, delvtos=rows_d[s:e], offsets=rows_v[s:e])
        deck.set_inputs([0.0, 0.0, 0.0])
        name = deck.op()
        return deck.run(timeout_s)[name][0, 1 : 1 + (e - s)]

    with ThreadPoolExecutor(max_workers=max(1, int(workers or os.cpu_count() or 1))) as pool:
        parts = list(pool.map(run, range(0, k * P, OP_COPIES)))
    return np.concatenate(parts).reshape(k, P) if parts else np.empty((k, P))


def _cube(half_V: float, n: int) -> np.ndarray:
    return np.linspace(-half_V, half_V, n)


def _quadratic_peak(u: np.ndarray, ln_i: np.ndarray) -> tuple[np.ndarray, float, bool]:
    """Stationary point of a quadratic fitted to ``ln_i`` over offsets ``u`` (n, 3), its value, and
    whether the fitted Hessian is negative definite."""
    x, y, z = u.T
    A = np.stack([np.ones_like(x), x, y, z, x * x, y * y, z * z, x * y, x * z, y * z], axis=1)
    c = np.linalg.lstsq(A, ln_i, rcond=None)[0]
    g = c[1:4]
    H = np.array(
        [
            [2 * c[4], c[7], c[8]],
            [c[7], 2 * c[5], c[9]],
            [c[8], c[9], 2 * c[6]],
        ]
    )
    if np.any(np.linalg.eigvalsh(H) >= 0):
        return _refined_best(u, ln_i), float(ln_i.max()), False
    p = -np.linalg.solve(H, g)
    val = c[0] + g @ p + 0.5 * p @ H @ p
    return p, float(val), True


def _refined_best(u: np.ndarray, ln_i: np.ndarray) -> np.ndarray:
    """The best sample of a cube, refined along each axis by a parabola through it and its two
    neighbours on that axis (where both exist and the parabola opens downwards)."""
    k = int(np.argmax(ln_i))
    best = u[k].copy()
    key = {tuple(np.round(p, 9)): j for j, p in enumerate(u)}
    for a in range(3):
        steps = np.unique(np.round(u[:, a], 9))
        h = float(steps[1] - steps[0]) if len(steps) > 1 else 0.0
        lo, hi = best.copy(), best.copy()
        lo[a] -= h
        hi[a] += h
        jl, jh = key.get(tuple(np.round(lo, 9))), key.get(tuple(np.round(hi, 9)))
        if jl is None or jh is None:
            continue
        a0, b0, c0 = ln_i[jl], ln_i[k], ln_i[jh]
        curv = a0 - 2 * b0 + c0
        if curv < 0:
            best[a] = u[k, a] + 0.5 * (a0 - c0) / curv * h
    return best


def column_peaks(
    spec: InverterSpec,
    delvtos,
    guess_V,
    half_V: tuple = (0.08, 0.03),
    n: int = 7,
    max_rounds: int = 12,
    refine_rounds: int = 3,
    refine_half_V: float = 0.02,
    refine_step_V: float = 0.002,
    timeout_s: float = 300.0,
) -> tuple[np.ndarray, np.ndarray]:
    """3-D peak position (V) and peak current (A) of each column, by ngspice.

    Each round sweeps an ``n^3`` cube of half-width ``half_V[r]`` around every column's
    current estimate (one nested DC sweep of V_X, V_Y per V_Z level, all columns in one
    run through their own input offsets), fits a quadratic to ``ln I`` over the cube and
    moves the estimate to its maximum (where the fit is not concave, to the best sample).
    A column whose maximum falls outside its cube (or on its faces) is swept again around
    the new point at the same width; its width steps down once its maximum lies inside.
    A quadratic's maximum is biased where the current is not symmetric about its peak, so
    the estimate is then refined input by input (``refine_rounds`` rounds of 1-D sweeps of
    +-``refine_half_V`` in ``refine_step_V`` steps through it, each taking that sweep's peak,
    :func:`~cimloc.device.analyses.peak_of`): the result is a point where every input's
    sweep through it peaks.

    Parameters
    ----------
    spec : InverterSpec
    delvtos : array_like, shape (k, 6)
        Threshold shifts of the columns (V).
    guess_V : array_like, shape (k, 3) or (3,)
        Starting estimates of the peaks (V).
    half_V : tuple of float
        Half-widths of the cube, coarse to fine (V).
    n : int
        Samples per axis of the cube (odd).

    Returns
    -------
    peak_V : numpy.ndarray, shape (k, 3)
    i_peak_A : numpy.ndarray, shape (k,)

    Raises
    ------
    SpiceError
        When a column's peak is not inside its cube after ``max_rounds`` rounds.
    """
    d = _delvtos(delvtos)
    est = np.broadcast_to(np.asarray(guess_V, dtype=float), (len(d), 3)).copy()
    ln_pk = np.full(len(d), np.nan)
    widths = list(half_V)
    stage = np.zeros(len(d), dtype=np.int64)  # index into widths per column
    u1 = _cube(1.0, n)
    for _ in range(max_rounds):
        todo = np.flatnonzero(stage < len(widths))
        if todo.size == 0:
            return est, np.exp(ln_pk)
        for s in range(0, todo.size, MAX_COPIES):
            idx = todo[s : s + MAX_COPIES]
            h = np.array([widths[stage[i]] for i in idx])
            # one deck per width level present, so that the shared sweep has one range
            for w in np.unique(h):
                sel = idx[h == w]
                deck = SpiceDeck(spec, delvtos=d[sel], offsets=est[sel])
                grid = w * u1
                names = []
                for vz in grid:
                    deck.set_inputs([0.0, 0.0, vz])
                    step = grid[1] - grid[0]
                    stop = grid[-1] + 0.25 * step  # rounding of the step must not drop the last sample
                    names.append(deck.dc("X", grid[0], stop, step, "Y", grid[0], stop, step))
                tables = deck.run(timeout_s)
                gy, gx = np.meshgrid(grid, grid, indexing="ij")
                for j, col in enumerate(sel):
                    u, li = [], []
                    for vz, name in zip(grid, names):
                        t = tables[name]
                        if t.shape[0] != n * n:
                            raise SpiceError(f"column peak: ngspice returned {t.shape[0]} points, expected {n * n}")
                        u.append(np.stack([gx.ravel(), gy.ravel(), np.full(n * n, vz)], axis=1))
                        li.append(np.log(np.maximum(t[:, 1 + j], 1e-300)))
                    u, li = np.concatenate(u), np.concatenate(li)
                    p, val, concave = _quadratic_peak(u, li)
                    # a fit that is not concave (a flat direction) keeps the best sample; it is
                    # the peak when it lies inside the cube, not on its faces
                    inside = bool(np.all(np.abs(p) < w - 1e-12)) if not concave else bool(np.all(np.abs(p) <= w))
                    if not inside:
                        p = np.clip(p, -w, w)
                    est[col] += p
                    ln_pk[col] = val if inside else float(li.max())
                    if inside:
                        stage[col] += 1
        left = np.flatnonzero(stage < len(widths))
        if left.size == 0:
            break
    left = np.flatnonzero(stage < len(widths))
    if left.size:
        raise SpiceError(
            f"no current peak found for {left.size} columns within {max_rounds} rounds "
            f"(threshold shifts {d[left[:3]].tolist()}); they may peak outside [0, VDD]"
        )
    if refine_rounds < 1:
        return est, np.exp(ln_pk)
    return _refine_by_axis(spec, d, est, np.exp(ln_pk), refine_rounds, refine_half_V, refine_step_V, timeout_s)


def _refine_by_axis(spec, d, est, ip0, rounds: int, half_V: float, step_V: float, timeout_s: float):
    """Coordinate-wise refinement: each input swept through the estimate (others held there), its
    1-D peak (:func:`~cimloc.device.analyses.peak_of`) taken, ``rounds`` times over X, Y, Z.
    ``ip0`` is the current at ``est`` (kept for a column whose sweeps never peak inside)."""
    from cimloc.device.analyses import peak_of

    est = est.copy()
    ip = np.asarray(ip0, dtype=float).copy()
    n = int(round(2 * half_V / step_V)) + 1
    for _ in range(rounds):
        for a, name in enumerate("XYZ"):
            todo = np.arange(len(d))
            before = est[:, a].copy()
            for _attempt in range(4):  # a peak on the sweep's edge: move there and sweep again
                edge = []
                for s in range(0, len(todo), MAX_COPIES):
                    sel = todo[s : s + MAX_COPIES]
                    deck = SpiceDeck(spec, delvtos=d[sel], offsets=est[sel])
                    deck.set_inputs([0.0, 0.0, 0.0])
                    key = deck.dc(name, -half_V, half_V + 0.25 * step_V, step_V)
                    t = deck.run(timeout_s)[key]
                    if t.shape[0] != n:
                        raise SpiceError(f"column peak: ngspice returned {t.shape[0]} points, expected {n}")
                    for j, col in enumerate(sel):
                        k = int(np.argmax(t[:, 1 + j]))
                        if k in (0, n - 1):
                            est[col, a] += t[k, 0]
                            edge.append(col)
                            continue
                        off, ip[col] = peak_of(t[:, 0], t[:, 1 + j])
                        est[col, a] += off
                todo = np.asarray(edge, dtype=np.int64)
                if todo.size == 0:
                    break
            # no 1-D peak within 80 mV (a column peaking at a rail, where the sweep through it
            # runs along a ridge): that input keeps the cube's estimate
            est[todo, a] = before[todo]
    return est, ip
