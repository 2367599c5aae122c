"""The data and plots of Fig. 4: model score against EM iteration (4b) and against M (4c).

:func:`fig4` fits HMGM and GMM on one point cloud (the paper uses an RGB-D Scenes v2
room; we use scene 03) and writes ``fig4b.csv``, ``fig4c.csv``, ``fig4b.png`` and
``fig4c.png`` into a folder (built aside and moved into place only when complete).
The model score is the mean log-likelihood per point (eq. 13, see
:func:`cimloc.maps.em.model_score`), in log(1/m^3), for both models a proper
density, so the curves are comparable.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from cimloc.fileio import write_json, write_text
from cimloc.maps.gmm import GMM
from cimloc.maps.hmgm import HMGM
from cimloc.outdirs import atomic_dir
from cimloc.progress import progress

__all__ = ["fig4", "plot_fig4"]

DEFAULT_COMPONENTS = (16, 32, 64, 128, 256, 512, 1024)


def _fit_both(points, m, sigma, alpha, max_iter, tol, seed):
    from cimloc.maps.init import kmeans_pp_means

    means0 = kmeans_pp_means(points, m, np.random.default_rng(seed))
    out = {}
    for name, model in (
        ("hmgm", HMGM(m, sigma, alpha, max_iter=max_iter, tol=tol, init=means0, random_state=seed)),
        ("gmm", GMM(m, "full", max_iter=max_iter, tol=tol, init=means0, random_state=seed)),
    ):
        t0 = time.perf_counter()
        model.fit(points, desc=f"{name} M={m}")
        out[name] = (model, time.perf_counter() - t0)
    return out


def fig4(
    points,
    out_dir: str | os.PathLike,
    *,
    sigma=0.0125,
    alpha=0.05,
    trace_components: int = 256,
    components=DEFAULT_COMPONENTS,
    max_iter: int = 100,
    tol: float = 1e-5,
    seed: int = 0,
    plot: bool = True,
    overwrite: bool = False,
) -> dict:
    """Compute (and plot) the Fig. 4b/4c data on ``points`` (P, 3), metres.

    Parameters
    ----------
    points : (P, 3) array
    out_dir : folder to write (replaced atomically when complete; checked before the fits)
    sigma, alpha : HMGM widths (m), the paper's mode (default: e^-2 half-width 5 cm)
    trace_components : M of the Fig. 4b traces
    components : the M of Fig. 4c
    max_iter, tol, seed : EM settings; both models start from the same k-means++ means
    overwrite : write into a folder holding other files (:func:`cimloc.outdirs.atomic_dir`)

    Returns
    -------
    dict with ``fig4b`` (iteration, hmgm, gmm lists), ``fig4c`` (rows per M) and settings;
    also written as ``fig4.json``.
    """
    from cimloc.outdirs import check_output_dir

    check_output_dir(out_dir, overwrite=overwrite)
    X = np.asarray(points, dtype=np.float64)
    traces = _fit_both(X, trace_components, sigma, alpha, max_iter, tol, seed)
    th = np.concatenate([[traces["hmgm"][0].initial_score_], traces["hmgm"][0].trace_])
    tg = np.concatenate([[traces["gmm"][0].initial_score_], traces["gmm"][0].trace_])
    n = max(th.size, tg.size)

    def pad(t):  # converged runs stay at their score
        return np.concatenate([t, np.full(n - t.size, t[-1])])

    th, tg = pad(th), pad(tg)
    rows_b = ["iteration,hmgm_model_score,gmm_model_score"] + [
        f"{i},{a:.10g},{b:.10g}" for i, (a, b) in enumerate(zip(th, tg))
    ]
    rows_c, table = (
        ["components,hmgm_model_score,gmm_model_score,hmgm_iterations,gmm_iterations,hmgm_fit_s,gmm_fit_s"],
        [],
    )
    for m in progress(list(components), desc="Fig. 4c"):
        if m > X.shape[0]:
            continue
        res = traces if m == trace_components else _fit_both(X, m, sigma, alpha, max_iter, tol, seed)
        (h, hs), (g, gs) = res["hmgm"], res["gmm"]
        rec = {
            "components": int(m),
            "hmgm": float(h.trace_[-1]),
            "gmm": float(g.trace_[-1]),
            "hmgm_iterations": h.n_iter_,
            "gmm_iterations": g.n_iter_,
            "hmgm_fit_s": hs,
            "gmm_fit_s": gs,
        }
        table.append(rec)
        rows_c.append(
            ",".join(
                f"{rec[k]:.10g}" if isinstance(rec[k], float) else str(rec[k])
                for k in ("components", "hmgm", "gmm", "hmgm_iterations", "gmm_iterations", "hmgm_fit_s", "gmm_fit_s")
            )
        )
    result = {
        "n_points": int(X.shape[0]),
        "sigma_m": sigma,
        "alpha_m": alpha,
        "seed": seed,
        "trace_components": trace_components,
        "max_iter": max_iter,
        "tol": tol,
        "fig4b": {"iteration": list(range(n)), "hmgm": th.tolist(), "gmm": tg.tolist()},
        "fig4c": table,
    }
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        write_text(tmp / "fig4b.csv", "\n".join(rows_b) + "\n")
        write_text(tmp / "fig4c.csv", "\n".join(rows_c) + "\n")
        write_json(tmp / "fig4.json", result)
        if plot:
            plot_fig4(result, tmp)
    return result


def plot_fig4(result: dict, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``fig4b.png`` (score vs EM iteration) and ``fig4c.png`` (score vs M) from :func:`fig4`'s dict."""
    from cimloc.plotting import pyplot

    plt = pyplot()

    out = Path(out_dir)
    paths = []
    b = result["fig4b"]
    fig, ax = plt.subplots(figsize=(4.5, 3.2), dpi=150)
    ax.plot(b["iteration"], b["hmgm"], label="HMGM", color="tab:red")
    ax.plot(b["iteration"], b["gmm"], label="GMM", color="tab:blue")
    ax.set_xlabel("EM iteration")
    ax.set_ylabel("model score (mean log-likelihood)")
    ax.set_title(f"Fig. 4b: M = {result['trace_components']}")
    ax.legend()
    fig.tight_layout()
    paths.append(out / "fig4b.png")
    fig.savefig(paths[-1])
    plt.close(fig)
    c = result["fig4c"]
    fig, ax = plt.subplots(figsize=(4.5, 3.2), dpi=150)
    ms = [r["components"] for r in c]
    ax.semilogx(ms, [r["hmgm"] for r in c], "o-", label="HMGM", color="tab:red", base=2)
    ax.semilogx(ms, [r["gmm"] for r in c], "s-", label="GMM", color="tab:blue", base=2)
    ax.set_xlabel("mixture components M")
    ax.set_ylabel("model score (mean log-likelihood)")
    ax.set_title("Fig. 4c")
    ax.legend()
    fig.tight_layout()
    paths.append(out / "fig4c.png")
    fig.savefig(paths[-1])
    plt.close(fig)
    return paths
