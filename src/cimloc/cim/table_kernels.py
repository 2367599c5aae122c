"""Compiled table path of the array emulator: the table build per bank and the table lookup.

A bank's table holds the ADC code of every DAC code triple.  The build uses the scalar
kernels of :mod:`cimloc.cim.converters` and :mod:`cimloc.cim.column_kernels` and adds the
column currents in the direct path's order (:mod:`cimloc.cim.direct_kernels`) with the
same arithmetic, so each entry is exactly the code the direct path computes for that
triple: the two paths agree bit for bit.

Table layout.  A table of ``L^3`` codes is stored in Morton (Z) order: entry
``(c0, c1, c2)`` lies at the interleave of the three codes' bits (:func:`morton_index`),
so codes close in all three axes lie close in memory at every scale (a 64-byte cache
line holds a 4x4x4 brick, a 4 KiB page a 16x16x16 brick).  The points one particle
sees lie on the map's surfaces, which a linear ``(c0 * L + c1) * L + c2`` layout
scatters over one cache line per z-run; in Morton order the same lookups touch fewer
lines and pages (measured in docs/measurements.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from cimloc.cim.column_kernels import (
    column_axis_factor_nb,
    column_current_nb,
    grid_bilinear_nb,
    grid_cell_nb,
    grid_column_current_nb,
    grid_lerp_nb,
)
from cimloc.cim.converters import dac_code_nb, dac_locate_nb, dac_voltage_nb, log_adc_code_nb, nonfinite3_nb
from cimloc.compiled import build_as

__all__ = [
    "axis_factor_table",
    "build_table_kernel",
    "build_grid_table_kernel",
    "lookup_kernel",
    "lookup_kernel_serial",
    "lookup_particle_nb",
    "lookup_log_likelihood_nb",
    "touched_banks_kernel",
    "morton_spread",
    "morton_index",
    "morton_spread_nb",
]


def morton_spread(code):
    """The bits of an 8-bit code spread to every third bit: ``b7..b0 -> b7 0 0 b6 0 0 .. b0``.

    Works on integers and on integer NumPy arrays; compiled as :func:`morton_spread_nb`.
    """
    v = (code | (code << 8)) & 0x0300F00F
    v = (v | (v << 4)) & 0x030C30C3
    return (v | (v << 2)) & 0x09249249


morton_spread_nb = njit(cache=True, inline="always")(morton_spread)


def morton_index(c0, c1, c2):
    """Position of DAC code triple ``(c0, c1, c2)`` (each < 256) in a table in Morton order.

    ``spread(c0) << 2 | spread(c1) << 1 | spread(c2)``, below ``L^3`` for codes below
    ``L = 2^b``; the NumPy form of the index the compiled kernels compute.
    """
    c0, c1, c2 = (np.asarray(c, dtype=np.int64) for c in (c0, c1, c2))
    return (morton_spread(c0) << 2) | (morton_spread(c1) << 1) | morton_spread(c2)


@njit(cache=True, error_model="numpy")
def axis_factor_table(v_lo, lsb, L, mu, sig, sig_hi, alp, alp_hi):
    """Factors ``exp(g(V_code - mu_ca))`` (float32) for every column c, axis a and DAC code: (C, 3, L).

    ``V_code`` comes from :func:`~cimloc.cim.converters.dac_voltage_nb`, and the widths below
    and above each peak are ``sig, alp`` and ``sig_hi, alp_hi`` (C, 3), as in the direct path.
    """
    C = mu.shape[0]
    out = np.empty((C, 3, L), dtype=np.float32)
    for c in range(C):
        for a in range(3):
            for q in range(L):
                v = dac_voltage_nb(q, v_lo, lsb)
                out[c, a, q] = np.float32(column_axis_factor_nb(v, c, a, mu, sig, sig_hi, alp, alp_hi))
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def build_table_kernel(fac, i0_rel, leak_rel, i_ref, gain, v_range, inv_ln_c, adc_levels, out):
    """ADC code for every DAC code triple of one bank, in Morton order: ``out (L^3,)``.

    ``out[morton_index(i, j, k)]`` is the code of triple ``(i, j, k)``.  Uses the separable
    structure: per column the three axis factor rows ``fac[c, a, :]`` (from
    :func:`axis_factor_table`), combined per column as in eq. 11 and summed over the
    columns in the direct path's order (a vectorized loop over the z code); threaded over
    the x code.
    """
    C = fac.shape[0]
    L = fac.shape[2]
    for i in prange(L):
        acc = np.empty(L, dtype=np.float32)
        sz = np.empty(L, dtype=np.int64)
        for q in range(L):
            sz[q] = morton_spread_nb(np.int64(q))
        sx = morton_spread_nb(np.int64(i)) << 2
        for j in range(L):
            for q in range(L):
                acc[q] = np.float32(0.0)
            for c in range(C):
                fxy = fac[c, 0, i] + fac[c, 1, j]
                i0c = i0_rel[c]
                lc = leak_rel[c]
                fz = fac[c, 2]
                for q in range(L):
                    acc[q] += column_current_nb(i0c, np.float32(0.0), fxy, fz[q], lc)
            base = sx | (morton_spread_nb(np.int64(j)) << 1)
            for q in range(L):
                out[base | sz[q]] = log_adc_code_nb(np.float64(acc[q]) * i_ref * gain, v_range, inv_ln_c, adc_levels)


@njit(cache=True, parallel=True, error_model="numpy")
def build_grid_table_kernel(
    grid, base, inv_step, leak_rel, v_lo, lsb, L, i_ref, gain, v_range, inv_ln_c, adc_levels, out
):
    """:func:`build_table_kernel` for columns given as grids of their ln current (card format 4).

    ``grid, base, inv_step, leak_rel`` as in :func:`~cimloc.cim.direct_kernels.direct_grid_kernel`, ``L`` DAC
    codes per input from ``v_lo`` in steps of ``lsb`` (V), ``out (L^3,)`` in Morton order.  Per x and y
    code, each column's bilinear interpolation at every z node is computed once (the values the direct path
    computes at the two z nodes around a point), then interpolated along z for every z code and summed over the
    columns in the direct path's order; threaded over the x code.
    """
    C = grid.shape[0]
    m = grid.shape[1]
    cy = np.empty((C, L), dtype=np.int64)
    wy = np.empty((C, L), dtype=np.float64)
    cz = np.empty((C, L), dtype=np.int64)
    wz = np.empty((C, L), dtype=np.float64)
    for c in range(C):
        for q in range(L):
            v = dac_voltage_nb(q, v_lo, lsb)
            cy[c, q], wy[c, q] = grid_cell_nb(v, base[c, 1], inv_step, m)
            cz[c, q], wz[c, q] = grid_cell_nb(v, base[c, 2], inv_step, m)
    for i in prange(L):
        acc = np.empty(L, dtype=np.float32)
        line = np.empty(m, dtype=np.float64)
        val = np.empty(L, dtype=np.float64)
        sz = np.empty(L, dtype=np.int64)
        for q in range(L):
            sz[q] = morton_spread_nb(np.int64(q))
        sx = morton_spread_nb(np.int64(i)) << 2
        vx = dac_voltage_nb(i, v_lo, lsb)
        for j in range(L):
            for q in range(L):
                acc[q] = np.float32(0.0)
            for c in range(C):
                ix, wx = grid_cell_nb(vx, base[c, 0], inv_step, m)
                for kz in range(m):
                    line[kz] = grid_bilinear_nb(grid, c, ix, wx, cy[c, j], wy[c, j], kz)
                lc = leak_rel[c]
                for q in range(L):  # the gathers apart from the exponentials, whose loop vectorizes
                    k = cz[c, q]
                    val[q] = grid_lerp_nb(line[k], line[k + 1], wz[c, q])
                for q in range(L):
                    acc[q] += grid_column_current_nb(val[q], lc)
            base_ij = sx | (morton_spread_nb(np.int64(j)) << 1)
            for q in range(L):
                out[base_ij | sz[q]] = log_adc_code_nb(np.float64(acc[q]) * i_ref * gain, v_range, inv_ln_c, adc_levels)


@njit(cache=True, parallel=True, error_model="numpy")
def touched_banks_kernel(points, lo, inv_tile, ntiles, max_code, n_banks):
    """Which banks the points select: bool (n_banks,)."""
    K = points.shape[0]
    N = points.shape[1]
    hit = np.zeros((K, n_banks), dtype=np.bool_)
    for k in prange(K):
        for n in range(N):
            t0, c0, k0 = dac_locate_nb(np.float64(points[k, n, 0]), lo[0], inv_tile[0], ntiles[0], max_code)
            t1, c1, k1 = dac_locate_nb(np.float64(points[k, n, 1]), lo[1], inv_tile[1], ntiles[1], max_code)
            t2, c2, k2 = dac_locate_nb(np.float64(points[k, n, 2]), lo[2], inv_tile[2], ntiles[2], max_code)
            hit[k, (t0 * ntiles[1] + t1) * ntiles[2] + t2] = True
    out = np.zeros(n_banks, dtype=np.bool_)
    for k in range(K):
        for b in range(n_banks):
            if hit[k, b]:
                out[b] = True
    return out


@njit(cache=True, inline="always")
def outside_box_nb(pf, n, box_lo, box_hi):
    """Whether point ``n`` of the interleaved row ``pf`` lies outside ``[box_lo, box_hi]`` (the floor's test)."""
    x = pf[3 * n]
    y = pf[3 * n + 1]
    z = pf[3 * n + 2]
    return (x < box_lo[0]) | (x > box_hi[0]) | (y < box_lo[1]) | (y > box_hi[1]) | (z < box_lo[2]) | (z > box_hi[2])


@njit(cache=True, inline="always", error_model="numpy")
def lookup_particle_nb(
    pf, lo, inv_tile, ntiles, max_code, flat, base_of_bank, top_code, floor, box_lo, box_hi, sentinel, idx, codes_row
):
    """One particle's pass of the table path: quantize, index, gather, floor, sum.

    ``pf`` holds the particle's N points interleaved (``3 N``, float32 or float64),
    ``idx (N,)`` is scratch for the table offsets and ``codes_row`` receives the per-pixel
    codes when it has N entries (length 0: not kept).  With ``floor`` the code of a point
    outside the box ``[box_lo, box_hi]`` (in the points' precision) is 0, the out-of-range
    floor of :mod:`cimloc.cim.evaluation` applied in the same pass: the point's offset is
    replaced by ``sentinel``, the offset of a 0 after the tables in ``flat``, so the
    gathering loop stays a plain gather.  Returns
    ``(code sum, clipped, low rail, high rail, non-finite)`` (see :func:`lookup_kernel`).
    """
    N = idx.shape[0]
    nclip = 0
    nbad = 0
    if ntiles[0] == 1 and ntiles[1] == 1 and ntiles[2] == 1:
        b0 = base_of_bank[0]
        for n in range(N):
            x = np.float64(pf[3 * n])
            y = np.float64(pf[3 * n + 1])
            z = np.float64(pf[3 * n + 2])
            c0, k0 = dac_code_nb(x, lo[0], inv_tile[0], max_code)
            c1, k1 = dac_code_nb(y, lo[1], inv_tile[1], max_code)
            c2, k2 = dac_code_nb(z, lo[2], inv_tile[2], max_code)
            j = b0 + ((morton_spread_nb(c0) << 2) | (morton_spread_nb(c1) << 1) | morton_spread_nb(c2))
            idx[n] = sentinel if floor and outside_box_nb(pf, n, box_lo, box_hi) else j
            nclip += k0 | k1 | k2
            nbad += nonfinite3_nb(x, y, z)
    else:
        for n in range(N):
            x = np.float64(pf[3 * n])
            y = np.float64(pf[3 * n + 1])
            z = np.float64(pf[3 * n + 2])
            t0, c0, k0 = dac_locate_nb(x, lo[0], inv_tile[0], ntiles[0], max_code)
            t1, c1, k1 = dac_locate_nb(y, lo[1], inv_tile[1], ntiles[1], max_code)
            t2, c2, k2 = dac_locate_nb(z, lo[2], inv_tile[2], ntiles[2], max_code)
            j = base_of_bank[(t0 * ntiles[1] + t1) * ntiles[2] + t2] + (
                (morton_spread_nb(c0) << 2) | (morton_spread_nb(c1) << 1) | morton_spread_nb(c2)
            )
            idx[n] = sentinel if floor and outside_box_nb(pf, n, box_lo, box_hi) else j
            nclip += k0 | k1 | k2
            nbad += nonfinite3_nb(x, y, z)
    keep = codes_row.shape[0] == N
    s = 0
    nlow = 0
    nhigh = 0
    for n in range(N):
        q = np.int64(flat[idx[n]])
        if keep:
            codes_row[n] = q
        s += q
        nlow += q == 0
        nhigh += q == top_code
    return s, nclip, nlow, nhigh, nbad


#: :func:`lookup_particle_nb` compiled as a function of its own (not inlined), for the threaded
#: kernel: the body of a numba parallel region is compiled with fewer guarantees about its
#: arrays, which costs the quantizing loop (timings in the commit log and ``bench_cim``).
lookup_particle_call_nb = build_as(lookup_particle_nb, "lookup_particle_call_nb", error_model="numpy")


@njit(cache=True, error_model="numpy")
def lookup_log_likelihood_nb(
    rows,
    idx,
    loglik,
    nonfinite,
    lo,
    inv_tile,
    ntiles,
    max_code,
    flat,
    base_of_bank,
    top_code,
    floor,
    box_lo,
    box_hi,
    sentinel,
    a,
    b,
):
    """Log-likelihoods of a group of particles by the table path (the CIM backend's compiled entry point).

    ``rows (G, 3N)`` holds each particle's N points interleaved, ``idx (N,)`` is scratch;
    writes ``loglik (G,)``: ``a * code sum + N * b`` (``a`` per code, ``b`` per pixel, as
    ``ProgrammedArray.log_likelihood``) and ``nonfinite (G,)``: points with a non-finite
    coordinate.  The arguments after ``nonfinite`` are those of :func:`lookup_particle_nb`
    and the affine map.  A group per call keeps the call's own cost (the arrays' reference
    counts) off each particle.
    """
    N = idx.shape[0]
    for g in range(rows.shape[0]):
        s, nclip, nlow, nhigh, nbad = lookup_particle_nb(
            rows[g],
            lo,
            inv_tile,
            ntiles,
            max_code,
            flat,
            base_of_bank,
            top_code,
            floor,
            box_lo,
            box_hi,
            sentinel,
            idx,
            idx[:0],
        )
        loglik[g] = s * a + N * b
        nonfinite[g] = nbad


@njit(cache=True, parallel=True, error_model="numpy")
def lookup_kernel(
    points,
    lo,
    inv_tile,
    ntiles,
    max_code,
    flat,
    base_of_bank,
    top_code,
    floor,
    box_lo,
    box_hi,
    sentinel,
    want_codes,
    n_chunks,
    codes,
    code_sum,
    dac_clipped,
    low_rail,
    high_rail,
    nonfinite,
):
    """Lookup-table path: DAC-quantize, index the bank's table, sum codes per particle.

    ``flat`` is every built table end to end (each in Morton order), ``base_of_bank[b]``
    the offset of bank ``b``'s table (all banks the points touch must be built).  Writes
    ``code_sum (K,)`` (the log-likelihood buffers of Fig. 2), ``dac_clipped (K,)``, the
    counts of codes on the ADC's rails per particle (``low_rail``: 0, ``high_rail``:
    ``top_code``), the points with a non-finite coordinate per particle (``nonfinite``,
    :func:`nonfinite3_nb`) and, when ``want_codes``, the per-pixel ``codes (K, N)``.
    With ``floor``, points outside ``[box_lo, box_hi]`` read code 0 (sums and rails
    counted after the floor) from ``flat[sentinel]``.

    Takes the particle filter's ``(K, N, 3)`` C-contiguous points (float32 or float64) as
    they are.  Threaded over chunks of particles, each with its own index row (reused
    across its particles); per particle (:func:`lookup_particle_nb`), one pass quantizes
    the coordinates straight from the interleaved row and forms the table offsets (this
    loop vectorizes; faster than first de-interleaving into three rows, docs/measurements.md), one
    gathers, floors and sums.  With one tile per axis the bank arithmetic is skipped (same
    codes: the tile index is then always 0).
    """
    K = points.shape[0]
    N = points.shape[1]
    for ch in prange(n_chunks):
        idx = np.empty(N, dtype=np.int64)
        none = np.empty(0, dtype=np.uint16)
        for k in range(ch * K // n_chunks, (ch + 1) * K // n_chunks):
            row = codes[k] if want_codes else none
            s, nclip, nlow, nhigh, nbad = lookup_particle_call_nb(
                points[k].reshape(3 * N),
                lo,
                inv_tile,
                ntiles,
                max_code,
                flat,
                base_of_bank,
                top_code,
                floor,
                box_lo,
                box_hi,
                sentinel,
                idx,
                row,
            )
            code_sum[k] = s
            dac_clipped[k] = nclip
            nonfinite[k] = nbad
            low_rail[k] = nlow
            high_rail[k] = nhigh


#: :func:`lookup_kernel` built without threads, for calls run on one thread (no thread pool to wake).
lookup_kernel_serial = build_as(lookup_kernel, "lookup_kernel_serial", error_model="numpy")
