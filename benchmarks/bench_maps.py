"""Map fitting and scoring against scikit-learn's GaussianMixture, side by side in one run.

Data: 100,000 points sampled from the surfaces of the procedural room (seed 0) with 3 mm
noise; 256 components; the same initial means (seeded k-means++) and initial
weights/covariances for both implementations.  scikit-learn's full 50-iteration fit
takes minutes on a 2-core machine, so it is timed for ``SK_ITERS`` iterations and its
time scaled per iteration to 50 (said in each row's params); the model scores are
compared after the same ``SK_ITERS`` iterations.

Our GMM and HMGM fits (the same points, components, initial means and iterations) run
alternately ``FIT_REPEATS`` times and each is timed by its median, so that a load change on
the shared machine hits both; each row carries the one-minute load average, the single
times and the process CPU seconds (scikit-learn's too, scaled like its time, and the ratio
of CPU seconds, which a busy machine disturbs less than the wall-clock one).

Targets (issue 15, item 5): our full-covariance GMM fit at least 50 times faster than
scikit-learn's, the HMGM fit no slower than our GMM fit, both at an equal or better model
score (the GMM against scikit-learn's after the same iterations from the same start).  The
HMGM is fitted twice in the same alternation: with the exact E-step (``hmgm_fit_100k_256``)
and with ``HMGM(fit_rtol=FIT_RTOL)`` (``hmgm_fit_100k_256_rtol``: the E-step drops terms below
1e-6 of a point's density), whose row also gives its exact model score against the exact fit's.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from benchmarks.harness import load_average, median_time, row

N_POINTS, N_COMP, ITERS, SK_ITERS = 100_000, 256, 50, 5
FIT_REPEATS = 3
FIT_RTOL = 1e-6  # the HMGM E-step tolerance of the rtol row (cimloc.maps.HMGM fit_rtol)
SIGMA, ALPHA = 0.0125, 0.05  # HMGM widths (m): e^-2 half-width 5 cm, shape ratio of the 0.6 V card


def _points() -> np.ndarray:
    from cimloc.datasets import procedural_scene, sample_mesh_surface

    rng = np.random.default_rng(0)
    scene = procedural_scene(0, n_frames=2, n_points=1000)
    cloud = sample_mesh_surface(scene.mesh, N_POINTS, rng)
    return cloud.points + rng.normal(0.0, 0.003, cloud.points.shape)


def _once(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _alternating(fns: dict, repeats: int):
    """Run the callables of ``fns`` in turn ``repeats`` times: per name (median s, times, CPU s, last result)."""
    times = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    out = {}
    for _ in range(repeats):
        for k, fn in fns.items():
            c0 = time.process_time()
            dt, out[k] = _once(fn)
            cpu[k].append(time.process_time() - c0)
            times[k].append(dt)
    return {k: (float(np.median(times[k])), times[k], cpu[k], out[k]) for k in fns}


def rows() -> list[dict]:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    from cimloc.maps import GMM, HMGM
    from cimloc.maps.gmm import parameters_from_means
    from cimloc.maps.init import kmeans_pp_means

    X = _points()
    means0 = kmeans_pp_means(X, N_COMP, np.random.default_rng(1))
    w0, mu0, c0 = parameters_from_means(X, means0, np.ones(len(X)))
    GMM(8, max_iter=2).fit(X[:2000])  # compile (cached) outside the timings
    HMGM(8, SIGMA, ALPHA, max_iter=2).fit(X[:2000])

    def sk(iters):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            return GaussianMixture(
                N_COMP,
                covariance_type="full",
                max_iter=iters,
                tol=0,
                weights_init=w0,
                means_init=mu0,
                precisions_init=np.linalg.inv(c0),
            ).fit(X)

    out = []
    load0 = load_average()
    # seeded: re-seeding of emptied components draws from random_state, so the scores repeat;
    # likelihood_rtol 0: the scores compared below are the exact sums (the fits do not use it)
    fits = _alternating(
        {
            "gmm": lambda: GMM(N_COMP, "full", max_iter=ITERS, tol=0, init=means0, random_state=0).fit(X),
            "hmgm": lambda: HMGM(
                N_COMP, SIGMA, ALPHA, max_iter=ITERS, tol=0, init=means0, random_state=0, likelihood_rtol=0.0
            ).fit(X),
            "hmgm_rtol": lambda: HMGM(
                N_COMP,
                SIGMA,
                ALPHA,
                max_iter=ITERS,
                tol=0,
                init=means0,
                random_state=0,
                fit_rtol=FIT_RTOL,
                likelihood_rtol=0.0,
            ).fit(X),
        },
        FIT_REPEATS,
    )
    load_fits = load_average()
    gmm_s, gmm_times, gmm_cpu, gmm = fits["gmm"]
    hmgm_s, hmgm_times, hmgm_cpu, hmgm = fits["hmgm"]
    rtol_s, rtol_times, rtol_cpu, hmgm_rtol = fits["hmgm_rtol"]
    sk_cpu0 = time.process_time()
    sk_s, sk_model = _once(lambda: sk(SK_ITERS))
    sk_cpu = time.process_time() - sk_cpu0
    ours_short = GMM(N_COMP, "full", max_iter=SK_ITERS, tol=0, init=means0, random_state=0).fit(X)
    s_ours, s_sk = ours_short.score(X), sk_model.score(X)
    out.append(
        row(
            "gmm_fit_full_100k_256",
            gmm_s,
            "sklearn GaussianMixture(full)",
            sk_s * ITERS / SK_ITERS,
            n_points=N_POINTS,
            n_components=N_COMP,
            iterations=ITERS,
            sklearn_timed_iterations=SK_ITERS,
            sklearn_time_scaled_per_iteration=True,
            sklearn_measured_s=sk_s,
            score_ours_at_5=s_ours,
            score_sklearn_at_5=s_sk,
            score_rel_diff=abs(s_ours - s_sk) / abs(s_sk),
            score_ours_minus_sklearn_at_5=s_ours - s_sk,
            score_ours_at_50=float(gmm.trace_[-1]),
            load_avg_1min=load_average(),
            ours_times_s=gmm_times,
            ours_cpu_s=gmm_cpu,
            sklearn_cpu_s=sk_cpu,
            sklearn_cpu_scaled_s=sk_cpu * ITERS / SK_ITERS,
            cpu_ratio=float(sk_cpu * ITERS / SK_ITERS / np.median(gmm_cpu)),
            target="ratio >= 50 and score_ours_at_5 >= score_sklearn_at_5 up to rounding (score_rel_diff <= 1e-9)",
            repeats=FIT_REPEATS,
        )
    )
    out.append(
        row(
            "hmgm_fit_100k_256",
            hmgm_s,
            "cimloc GMM(full), same data and iterations",
            gmm_s,
            n_points=N_POINTS,
            n_components=N_COMP,
            iterations=ITERS,
            sigma_m=SIGMA,
            alpha_m=ALPHA,
            score_hmgm=float(hmgm.trace_[-1]),
            score_gmm=float(gmm.trace_[-1]),
            hmgm_times_s=hmgm_times,
            gmm_times_s=gmm_times,
            hmgm_cpu_s=hmgm_cpu,
            gmm_cpu_s=gmm_cpu,
            cpu_ratio=float(np.median(gmm_cpu) / np.median(hmgm_cpu)),
            hmgm_backoffs=int(hmgm.n_backoffs_),
            load_avg_1min_before=load0,
            load_avg_1min_after=load_fits,
            target="ratio >= 1 (HMGM fit no slower than our GMM fit)",
            repeats=FIT_REPEATS,
            alternated=True,
        )
    )
    out.append(
        row(
            "hmgm_fit_100k_256_rtol",
            rtol_s,
            "cimloc GMM(full), same data and iterations",
            gmm_s,
            n_points=N_POINTS,
            n_components=N_COMP,
            iterations=ITERS,
            fit_rtol=FIT_RTOL,
            score_hmgm_rtol_exact=float(hmgm_rtol.score(X)),
            score_hmgm_exact=float(hmgm.score(X)),
            score_hmgm_rtol_trace=float(hmgm_rtol.trace_[-1]),
            score_gmm=float(gmm.trace_[-1]),
            exact_hmgm_s=hmgm_s,
            hmgm_rtol_times_s=rtol_times,
            gmm_times_s=gmm_times,
            hmgm_rtol_cpu_s=rtol_cpu,
            cpu_ratio=float(np.median(gmm_cpu) / np.median(rtol_cpu)),
            hmgm_backoffs=int(hmgm_rtol.n_backoffs_),
            load_avg_1min_before=load0,
            load_avg_1min_after=load_fits,
            target="ratio >= 1 and score_hmgm_rtol_exact >= score_hmgm_exact (the exact E-step's fit) up to 1e-9",
            repeats=FIT_REPEATS,
            alternated=True,
        )
    )

    pc = N_POINTS * N_COMP
    ours_ss = median_time(lambda: gmm.score_samples(X), repeats=5)
    sk_ss = median_time(lambda: sk_model.score_samples(X), repeats=3)
    out.append(
        row(
            "gmm_score_samples_100k_256",
            ours_ss,
            "sklearn GaussianMixture.score_samples",
            sk_ss,
            point_components=pc,
            ours_pc_per_s=pc / ours_ss,
            sklearn_pc_per_s=pc / sk_ss,
            target="ratio >= 20",
            repeats=5,
            load_avg_1min=load_average(),
        )
    )
    hm_ss = median_time(lambda: hmgm.score_samples(X), repeats=5)
    out.append(
        row(
            "hmgm_score_samples_100k_256",
            hm_ss,
            "sklearn GaussianMixture.score_samples",
            sk_ss,
            point_components=pc,
            ours_pc_per_s=pc / hm_ss,
            sklearn_pc_per_s=pc / sk_ss,
            target="ratio >= 20",
            repeats=5,
            load_avg_1min=load_average(),
        )
    )

    rng = np.random.default_rng(2)
    K, N = 100, 3072
    P = (X[rng.integers(0, N_POINTS, N)][None] + rng.normal(0, 0.05, (K, 1, 3))).astype(np.float64)
    ll_s = median_time(lambda: hmgm.log_likelihood_sum(P), repeats=5)
    gl_s = median_time(lambda: gmm.log_likelihood_sum(P), repeats=5)
    out.append(
        row(
            "hmgm_log_likelihood_sum_100x3072_256",
            ll_s,
            "cimloc GMM log_likelihood_sum",
            gl_s,
            particles=K,
            points=N,
            n_components=N_COMP,
            target="float baseline of localization",
            load_avg_1min=load_average(),
            repeats=5,
        )
    )
    return out
