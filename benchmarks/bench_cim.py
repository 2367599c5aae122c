"""CIM emulation speed: the bit-exact lookup-table path against the direct column-by-column path.

Workload: the real RGB-D Scenes v2 scene 03 (``../shared/data``), an HMGM of 256 components
fitted in the physically consistent width mode and programmed onto the ``fgcim45`` array
with a 512-column budget (8-bit DACs, 8-bit log-ADC, sigma(V_TH) = 10 mV so every column
differs); one depth frame splatted from the cloud at the first pose, 3072 of its pixels
back-projected for 100 particles scattered around it (5 cm, 2 degrees).

Rows:

- ``cim_lut_loglik``: per-particle log-likelihood of 100 x 3072 points by the lookup
  table, against the direct path in the same run (the two are checked equal), timed after
  the call site's thread choice has ended its first trial (the steady state; the params
  carry the calls that took and the choice, and one- and two-thread times), median of 101
  calls so that a later trial does not decide it.  Target:
  at most 0.5 ms on 2 idle cores, 1.33 ms on one (the chip's own frame time for ~185
  pixels), and at least 100x the direct path.
- ``cim_lut_physical_limit``: the same lookup on one thread against the table reads alone (a
  kernel gathering the same table offsets, :mod:`benchmarks.memory`): the physical limit of
  this access pattern on this machine; ``ratio`` (limit / ours) says how close the kernel
  is.  The params carry the estimate from first principles: per point 12 bytes of
  coordinates streamed (float32 x, y, z) and one table byte gathered from a 16 MiB table
  (a 64-byte line when it misses), against the measured read bandwidth, the load-to-use
  latency of a chase through 16 MiB and the cost of independent random gathers; the
  gathers' working set (the distinct 64-byte lines and 4 KiB pages the workload's offsets
  touch: nearby particles see nearby codes, and the Morton order keeps them in few lines),
  and the quantization alone (the lookup's first loop, DAC codes and offsets without the
  gather: the arithmetic's own cost).  Measured on the 2-core EPYC at load 10-11, one
  thread: points streamed 0.33-0.48 ms; the gathers' working set 13,100 lines (0.8 MiB,
  481 pages: it stays in the 1 MiB L2), a plain serial gather of the offsets 0.11 ms (the
  threaded gather kernel of :mod:`benchmarks.memory` 0.37-0.46 ms); quantization alone
  0.34 ms; the lookup 0.5-0.6 ms (kernel) to 0.67 ms (the call): bound by reading and
  quantizing the points, not by the table.
- ``cim_lut_build``: building the table (2^24 ADC codes) for the 256-component map.
  Target: at most 10 s.  Baseline: the direct path over all 2^24 DAC code triples, timed on
  one x-code plane (65,536 triples) and scaled by 256.
"""

from __future__ import annotations

import os

import numba
import numpy as np

from benchmarks import memory
from benchmarks.harness import compare, load_average, median_time, row, timings
from cimloc.cim.converters import dac_code_nb, nonfinite3_nb
from cimloc.cim.table_kernels import morton_spread_nb

N_PARTICLES, N_PIXELS, N_COMPONENTS, N_COLUMNS = 100, 3072, 256, 512


def _setup():
    from cimloc.cim import load_preset, program_array
    from cimloc.cim.modes import fit_map
    from cimloc.datasets import read_point_cloud, read_rgbd_scenes_poses, render_cloud_depth
    from cimloc.device.card import load_card
    from cimloc.geometry import PinholeCamera, backproject, select_pixels, transform_points
    from cimloc.paths import shared_data_dir
    from cimloc.studies.workload import perturbed_poses

    d = shared_data_dir() / "rgbd-scenes-v2"
    cloud = read_point_cloud(d / "03_ascii.ply")
    poses = read_rgbd_scenes_poses(d / "03.pose")
    cfg = load_preset("fgcim45").with_overrides({"columns": N_COLUMNS, "variability.sigma_vth_V": 0.01})
    card = load_card(cfg.device_card)
    X = cloud.points
    rng = np.random.default_rng(0)
    sub = np.unique(np.concatenate([X.argmin(0), X.argmax(0), rng.choice(len(X), 4000, replace=False)]))
    # device widths at cfg's DAC scale over the whole box (the subset keeps the extreme points)
    hm = fit_map(X[sub], "hmgm", n_components=N_COMPONENTS, cim_mode="banked", config=cfg, card=card, max_iter=5)
    arr = program_array(hm, card, cfg, seed=0)
    cam = PinholeCamera.rgbd_scenes_v2()
    depth = render_cloud_depth(cloud, cam, poses[:1])[0]
    v, u = select_pixels(depth, mode="random", n=N_PIXELS, rng=np.random.default_rng(1))
    pts = transform_points(perturbed_poses(poses[0], N_PARTICLES, rng), backproject(depth, cam, v, u))
    return arr, np.ascontiguousarray(pts, dtype=np.float32)


def _thread_times(fn, repeats: int = 41) -> dict:
    """Median and minimum of ``fn`` with one thread and with all threads forced."""
    from cimloc import threads

    out = {}
    for n, label in ((1, "one_thread"), (numba.config.NUMBA_NUM_THREADS, "all_threads")):
        with threads.forced_threads(n):
            t = timings(fn, repeats)[0]
        out[f"{label}_s"] = float(np.median(t))
        out[f"{label}_min_s"] = float(np.min(t))
    return out


def _warm_choice(fn, max_calls: int = 400) -> dict:
    """Call ``fn`` until the thread choices it uses (:mod:`cimloc.threads`) are out of their first trial.

    A site's first calls are a trial that alternates one and two threads; a row timed inside it
    measures the trial, not what the site runs from then on.  Returns the calls it took, and
    per choice ``fn`` uses the thread count it then runs and the trials it has made.
    """
    from cimloc import threads

    before = {k: c.calls for k, c in threads._choices.items()}
    fn()
    used = [c for k, c in threads._choices.items() if c.calls != before.get(k, 0)]
    calls = 1
    while calls < max_calls and any(c.trial_left for c in used):
        fn()
        calls += 1
    return {
        "warmup_calls": calls,
        "chosen_threads": [c.current for c in used],
        "trials_before_timing": [c.trials for c in used],
    }


def _table_offsets(arr, pts) -> np.ndarray:
    """The table offsets the lookup reads for ``pts`` (NumPy: DAC codes, bank, Morton index)."""
    from cimloc.cim.converters import dac_locate
    from cimloc.cim.table_kernels import morton_index

    m = arr.mapping
    p = pts.reshape(-1, 3).astype(np.float64)
    loc = [dac_locate(p[:, a], m.lo_m[a], m.tile_m[a], int(m.tiles[a]), m.bits) for a in range(3)]
    bank = m.bank_index(np.stack([t for t, _, _ in loc], axis=-1))
    base = np.asarray(arr.lookup._base_of_bank())[bank]
    return np.ascontiguousarray(base + morton_index(*(c for _, c, _ in loc)), dtype=np.int64)


@numba.njit(cache=True, error_model="numpy")
def _quantize_only(points, lo, inv_tile, max_code, idx):  # pragma: no cover - compiled
    """The lookup's quantizing loop alone (one tile per axis): codes and Morton offsets, no gather."""
    K, N = points.shape[0], points.shape[1]
    tot = 0
    for k in range(K):
        pf = points[k].reshape(3 * N)
        nclip = 0
        for n in range(N):
            x = np.float64(pf[3 * n])
            y = np.float64(pf[3 * n + 1])
            z = np.float64(pf[3 * n + 2])
            c0, k0 = dac_code_nb(x, lo[0], inv_tile[0], max_code)
            c1, k1 = dac_code_nb(y, lo[1], inv_tile[1], max_code)
            c2, k2 = dac_code_nb(z, lo[2], inv_tile[2], max_code)
            idx[n] = (morton_spread_nb(c0) << 2) | (morton_spread_nb(c1) << 1) | morton_spread_nb(c2)
            nclip += (k0 | k1 | k2) + nonfinite3_nb(x, y, z)
        tot += nclip + idx[N // 2]
    return tot


def _quantize_s(arr, pts) -> float | None:
    """Best of 51 of :func:`_quantize_only` on the workload (None for a banked array)."""
    from cimloc.cim.evaluation import quantizer_args

    lo, inv_tile, tiles, max_code = quantizer_args(arr.mapping)
    if np.any(tiles != 1):
        return None
    idx = np.empty(pts.shape[1], dtype=np.int64)
    return float(timings(lambda: _quantize_only(pts, lo, inv_tile, max_code, idx), 51)[0].min())


def _limit_row(arr, pts) -> dict:
    from cimloc import threads

    idx = _table_offsets(arr, pts)
    table = arr.lookup._tables.reshape(-1)
    n = idx.size
    with threads.forced_threads(1):
        t = timings(lambda: arr.log_likelihood(pts, path="lut"), 51, warmup=0)[0]
    ours = float(np.min(t))
    gather = memory.gather_ns(table, idx, 1) * 1e-9 * n
    rand = memory.gather_ns(table, np.random.default_rng(0).integers(0, table.size, n), 1)
    bw = memory.stream_GBps(pts.nbytes, 1)
    chase = memory.chase_ns(table.nbytes)
    stream_s = pts.nbytes / (bw * 1e9)
    return row(
        "cim_lut_physical_limit",
        ours,
        "table reads alone: the same offsets gathered by a bare kernel (1 thread, best of 51)",
        gather,
        lookups=n,
        bytes_streamed_per_point=12,
        bytes_gathered_per_point=1,
        table_MiB=table.nbytes / 2**20,
        read_bandwidth_GBps_1thread=bw,
        chase_latency_ns_16MiB=chase,
        random_gather_ns_16MiB=rand,
        workload_gather_ns=gather / n * 1e9,
        stream_limit_s=stream_s,
        latency_bound_s_if_serial=chase * 1e-9 * n,
        limit_s=max(gather, stream_s),
        ours_ns_per_point=ours / n * 1e9,
        working_set_lines=int(np.unique(idx >> 6).size),
        working_set_pages_4KiB=int(np.unique(idx >> 12).size),
        quantize_only_s=_quantize_s(arr, pts),
        timing="minimum of 51 calls, one thread",
        load_average_1min=load_average(),
        target="ratio close to 1 (the kernel as fast as its table reads)",
    )


def rows() -> list[dict]:
    arr, pts = _setup()
    arr.build_tables()
    lut = arr.evaluate(pts, path="lut", return_codes=True)
    direct = arr.evaluate(pts, path="direct")
    exact = bool(np.array_equal(lut.codes, direct.codes))
    warm = _warm_choice(lambda: arr.log_likelihood(pts, path="lut"))  # time the steady state, not the first trial
    out = [
        compare(
            "cim_lut_loglik",
            lambda: arr.log_likelihood(pts, path="lut"),
            "direct path (column by column, same run)",
            lambda: arr.log_likelihood(pts, path="direct"),
            repeats=101,  # a later trial of the other choice (about 2 % of the calls) stays off the median
            baseline_repeats=1,
            particles=N_PARTICLES,
            pixels=N_PIXELS,
            components=N_COMPONENTS,
            physical_columns=arr.n_columns,
            dac_bits=8,
            adc_bits=8,
            bit_exact=exact,
            dac_clipped=int(lut.dac_clipped.sum()),
            cpu_s_per_call=timings(lambda: arr.log_likelihood(pts, path="lut"), 21)[1],  # all threads, beside wall time
            load_average_1min=load_average(),
            cpus=os.cpu_count(),
            target="ours_s <= 0.5e-3 on 2 idle cores (one_thread_s <= 1.33e-3) and ratio >= 100",
            **warm,
            **_thread_times(lambda: arr.log_likelihood(pts, path="lut")),
        ),
        _limit_row(arr, pts),
    ]

    def build():
        arr.lookup.clear()
        arr.build_tables()

    build_s = median_time(build, repeats=1, warmup=1)
    # baseline: the direct path over one x-code plane of DAC code triples, scaled to all 256 planes
    m = arr.mapping
    jk = np.stack(np.meshgrid(np.arange(256), np.arange(256), indexing="ij"), -1).reshape(-1, 2)
    codes = np.column_stack([np.full(len(jk), 128), jk]).astype(np.float64)
    plane = (m.lo_m + codes / 255.0 * m.tile_m)[None]
    plane_s = median_time(lambda: arr.evaluate(plane, path="direct"), repeats=1, warmup=1)
    assert np.array_equal(arr.evaluate(plane, path="direct").codes[0], arr.table_codes(0)[128].reshape(-1)), (
        "table plane differs from the direct path"
    )
    out.append(
        row(
            "cim_lut_build",
            build_s,
            "direct path over all 2^24 code triples (1/256 timed, x256)",
            plane_s * 256,
            components=N_COMPONENTS,
            physical_columns=arr.n_columns,
            entries=2**24,
            table_MiB=arr.table_bytes_per_bank / 2**20,
            load_average_1min=load_average(),
            target="ours_s <= 10",
        )
    )
    return out
