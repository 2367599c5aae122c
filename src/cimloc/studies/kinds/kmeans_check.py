"""``kmeans-check``: a cheap, real workload to check a cluster and the resume logic.

Each cell draws points from a known mixture of ``true_k`` isotropic blobs (seeded by the
cell), clusters them with k-means (``scipy.cluster.vq.kmeans2``, k-means++ seeding) for
the cell's ``k``, and reports the mean squared distance of the points to their centres
(the distortion, m^2) and, where ``k == true_k``, the error of the recovered centres.
The distortion falls with ``k`` and flattens at ``true_k``: an elbow that a test can
check, computed for real in a few tenths of a second.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from cimloc.studies.kinds.registry import SweepKind, parse_list, register_kind
from cimloc.studies.spec import Cell


def blob_centres(true_k: int, seed: int = 12345) -> np.ndarray:
    """``true_k`` fixed blob centres in a 4 m cube (m), the same for every cell of a sweep."""
    return np.random.default_rng(seed).uniform(0.0, 4.0, size=(true_k, 3))


#: What a cell reads when the settings lack it (blob count, points, blob spread in m, k-means restarts).
DEFAULTS: dict[str, Any] = {"true_k": 4, "n_points": 20000, "spread_m": 0.15, "rounds": 3}


def kmeans_cell(cell: Cell) -> list[dict[str, Any]]:
    """Cluster seeded blob data with k-means; distortion (m^2) and centre error (m)."""
    from scipy.cluster.vq import kmeans2  # here, not at import: `cimloc sweep --help` needs no SciPy
    from scipy.optimize import linear_sum_assignment

    k = int(cell.params["k"])
    s = {**DEFAULTS, **cell.settings}
    true_k, n_points, spread_m, rounds = int(s["true_k"]), int(s["n_points"]), float(s["spread_m"]), int(s["rounds"])
    rng = cell.rng()
    centres = blob_centres(true_k)
    labels = rng.integers(0, true_k, size=n_points)
    pts = centres[labels] + rng.normal(0.0, spread_m, size=(n_points, 3))
    best = None
    for _ in range(rounds):  # restarts: keep the lowest distortion
        found, lab = kmeans2(pts, k, minit="++", rng=rng, iter=20)
        d2 = float(np.mean(np.sum((pts - found[lab]) ** 2, axis=1)))
        if best is None or d2 < best[0]:
            best = (d2, found)
    distortion, found = best
    err = float("nan")
    if k == true_k:
        cost = np.linalg.norm(centres[:, None, :] - found[None, :, :], axis=2)
        r, c = linear_sum_assignment(cost)
        err = float(np.max(cost[r, c]))
    return [{"distortion_m2": distortion, "centre_error_m": err}]


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--k", default="1,2,4,8", help="numbers of clusters, comma separated")
    p.add_argument("--points", type=int, default=DEFAULTS["n_points"], help="points per cell")
    p.add_argument("--true-k", type=int, default=DEFAULTS["true_k"], help="number of blobs in the data")


def _build(args: argparse.Namespace):
    ks = parse_list(args.k, field="--k", convert=int)
    return {"k": ks}, {"true_k": args.true_k, "n_points": args.points}


KIND = register_kind(
    SweepKind(
        name="kmeans-check",
        summary="k-means on seeded blob data: a cheap check of the cluster and resume",
        cell=kmeans_cell,
        add_arguments=_add_arguments,
        build=_build,
        default_scenes=("none",),
        defaults=DEFAULTS,
    )
)
