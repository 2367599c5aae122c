"""cimloc.device.columns: programmed columns in ngspice (per-copy inputs, 3-D peaks); ngspice runs for real."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.device.analyses import dc_sweep_1d, peak_of
from cimloc.device.columns import column_currents, column_peaks
from cimloc.device.errors import DeviceInputError
from cimloc.device.spice import InverterSpec, SpiceDeck, inverter_netlist

SPEC = InverterSpec()


def test_offsets_put_each_copy_at_its_own_point():
    net = inverter_netlist(SPEC, ["op"], delvtos=np.zeros((2, 6)), offsets=[[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]])
    assert "VOX_0 x_0 x dc 0.1" in net and "VOZ_1 z_1 z dc 0" in net
    assert any(ln.startswith("MN_Y_0 n1_0 y_0 ") for ln in net.splitlines())
    with pytest.raises(DeviceInputError, match="offsets"):
        inverter_netlist(SPEC, ["op"], delvtos=np.zeros((2, 6)), offsets=[[0.1, 0.2, 0.3]])
    # the same columns at the same points through the shared sources, one point per run
    rng = np.random.default_rng(0)
    d = np.array([[0.05, -0.1, 0.0, 0.05, -0.1, 0.0], [0.0, 0.1, -0.05, 0.02, 0.1, -0.05]])
    pts = rng.uniform(0.2, 0.8, (2, 3, 3))
    got = column_currents(SPEC, d, pts)
    for c in range(2):
        for p in range(3):
            deck = SpiceDeck(SPEC.with_delvto(d[c]))
            deck.set_inputs(pts[c, p])
            name = deck.op()
            assert got[c, p] == pytest.approx(deck.run()[name][0, 1], rel=1e-6)


def test_runs_split_and_in_parallel_give_the_currents_of_one_run(monkeypatch):
    import cimloc.device.columns as columns

    rng = np.random.default_rng(1)
    d = rng.uniform(-0.1, 0.1, (3, 6))
    pts = rng.uniform(0.2, 0.8, (3, 4, 3))
    one = column_currents(SPEC, d, pts, workers=1)  # 12 points, one run
    monkeypatch.setattr(columns, "OP_COPIES", 5)  # three runs: 5, 5 and 2 copies
    np.testing.assert_array_equal(column_currents(SPEC, d, pts, workers=1), column_currents(SPEC, d, pts, workers=3))
    # another split is another set of Newton iterations: within ngspice's RELTOL (1e-3)
    np.testing.assert_allclose(column_currents(SPEC, d, pts, workers=2), one, rtol=2e-3)


def test_3d_peak_is_where_every_input_sweep_through_it_peaks():
    d = np.array([[0.0] * 6, [0.2, -0.1, 0.05, 0.2, -0.1, 0.05]])
    pk, ip = column_peaks(SPEC, d, [[0.5, 0.5, 0.5], [0.7, 0.4, 0.5]])
    for c in range(2):
        for a, name in enumerate("XYZ"):
            s = dc_sweep_1d(SPEC.with_delvto(d[c]), name, pk[c, a] - 0.1, pk[c, a] + 0.1, 0.002, fixed_V=pk[c])
            mu, i_max = peak_of(s.v_V, s.i_A)
            assert mu == pytest.approx(pk[c, a], abs=2e-3)  # 1-D peak through the 3-D peak
            assert i_max == pytest.approx(ip[c], rel=2e-3)
    # programming a pair moves the 3-D peak by about D, whatever the other pairs do
    assert pk[1] - pk[0] == pytest.approx(1.09 * np.array([0.2, -0.1, 0.05]), abs=0.01)
