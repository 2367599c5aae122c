"""Fig. 4 data and plots: CSV columns, monotone traces, PNGs written, nothing left half-done."""

import numpy as np

from cimloc.datasets import read_point_cloud
from cimloc.maps.figures import fig4


def test_fig4_writes_csv_json_and_pngs(scene03_ply, tmp_path):
    X = read_point_cloud(scene03_ply).points[::8]
    out = tmp_path / "fig4"
    res = fig4(X, out, trace_components=16, components=(8, 16), max_iter=15, seed=0)
    for name in ("fig4b.csv", "fig4c.csv", "fig4.json", "fig4b.png", "fig4c.png"):
        assert (out / name).stat().st_size > 0
    b = np.loadtxt(out / "fig4b.csv", delimiter=",", skiprows=1)
    assert b.shape[1] == 3 and b.shape[0] == len(res["fig4b"]["iteration"])
    assert np.all(np.diff(b[:, 1]) >= -1e-9) and np.all(np.diff(b[:, 2]) >= -1e-9)
    c = np.loadtxt(out / "fig4c.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(c[:, 0], [8, 16])
    assert c[1, 1] > c[0, 1] and c[1, 2] > c[0, 2]  # more components, better score
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
