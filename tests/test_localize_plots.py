"""The run figures (Fig. 8-9 style): the files are PNGs of the stated size, the plotted lines are the
poses' positions and angles (checked against SciPy's Euler angles), the ground-truth angle is drawn on
the estimate's branch, and a path that cannot be written is a WriteError that leaves nothing behind."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cimloc.errors import WriteError
from cimloc.localize.plots import plot_errors, plot_trajectory
from cimloc.plotting import pyplot

F = 12


def _poses(seed, yaw0):
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (F, 1, 1))
    yaw = yaw0 + np.linspace(0.0, 0.3, F)
    T[:, :3, :3] = Rotation.from_euler("ZYX", np.c_[yaw, 0.05 * rng.normal(size=(F, 2))]).as_matrix()
    T[:, :3, 3] = np.cumsum(rng.normal(0, 0.05, (F, 3)), axis=0)
    return T


@pytest.fixture
def figures(monkeypatch):
    """The figures the functions close, kept open to read their lines."""
    plt = pyplot()
    kept = []
    monkeypatch.setattr(plt, "close", kept.append)
    yield kept
    monkeypatch.undo()
    for fig in kept:
        plt.close(fig)


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_trajectory_figure_draws_the_positions_in_both_views(tmp_path, figures):
    T_est, T_gt = _poses(0, 0.2), _poses(1, 0.2)
    cloud = np.random.default_rng(2).uniform(-1, 1, (500, 3))
    out = tmp_path / "traj.png"
    plot_trajectory(out, T_est, T_gt, title="run", cloud=cloud)
    assert _png_size(out) == (1000, 450)  # 10 x 4.5 in at 100 dpi
    (fig,) = figures
    top, side = fig.axes
    for ax, (a, b) in ((top, (0, 2)), (side, (0, 1))):
        gt_line, est_line = ax.lines[0], ax.lines[1]
        np.testing.assert_array_equal(gt_line.get_xydata(), T_gt[:, :3, 3][:, [a, b]])
        np.testing.assert_array_equal(est_line.get_xydata(), T_est[:, :3, 3][:, [a, b]])
        assert len(ax.collections[0].get_offsets()) == 500  # the whole (small) cloud
    assert fig._suptitle.get_text() == "run"
    plot_trajectory(tmp_path / "bare.png", T_est, None)  # no ground truth, no cloud
    assert len(figures[1].axes[0].lines) == 2  # the estimate and its start


def test_error_figure_draws_bounds_estimate_and_the_ground_truth_on_the_estimates_branch(tmp_path, figures):
    T_est = _poses(3, np.pi - 0.1)  # the yaw crosses +pi
    T_gt = _poses(4, -np.pi + 0.05)  # ... and the ground truth's is near -pi
    lo = np.full((F, 6), -0.1)
    hi = np.full((F, 6), 0.1)
    pos_err = np.linalg.norm(T_est[:, :3, 3] - T_gt[:, :3, 3], axis=1)
    rot_err = np.linspace(0.0, 3.0, F)
    out = tmp_path / "err.png"
    plot_errors(out, pos_err, rot_err, lo, hi, T_est, T_gt, title="t", converged_frame=4)
    assert _png_size(out) == (990, 810)  # 11 x 9 in at 90 dpi
    (fig,) = figures
    axes = np.array(fig.axes).reshape(4, 2)
    est = Rotation.from_matrix(T_est[:, :3, :3]).as_euler("ZYX")  # (yaw, pitch, roll)
    gt = Rotation.from_matrix(T_gt[:, :3, :3]).as_euler("ZYX")
    yaw_ax = axes[2, 1]  # axis 5 (yaw): row 5 % 3, column 5 // 3
    est_yaw = yaw_ax.lines[0].get_ydata() * np.pi / 180.0
    gt_yaw = yaw_ax.lines[1].get_ydata() * np.pi / 180.0
    np.testing.assert_allclose(np.exp(1j * est_yaw), np.exp(1j * est[:, 0]), atol=1e-9)
    np.testing.assert_allclose(np.exp(1j * gt_yaw), np.exp(1j * gt[:, 0]), atol=1e-9)  # the same angle ...
    assert np.all(np.abs(gt_yaw - est_yaw) < np.pi)  # ... drawn within half a turn of the estimate
    np.testing.assert_array_equal(axes[0, 0].lines[1].get_ydata(), T_gt[:, 0, 3])  # x in metres
    np.testing.assert_array_equal(axes[3, 0].lines[0].get_ydata(), pos_err)
    assert axes[3, 0].lines[-1].get_xdata()[0] == 4  # the convergence marker
    np.testing.assert_array_equal(axes[3, 1].lines[0].get_ydata(), rot_err)
    band = axes[1, 0].collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() == pytest.approx(-0.1) and band.max() == pytest.approx(0.1)


def test_an_unwritable_path_is_a_write_error_and_nothing_is_left(tmp_path, figures):
    T = _poses(5, 0.0)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(WriteError) as e:
        plot_trajectory(blocker / "traj.png", T, T)
    assert str(blocker) in str(e.value)
    with pytest.raises(WriteError, match="is a folder"):
        plot_errors(tmp_path, None, None, np.zeros((F, 6)), np.zeros((F, 6)), T, None)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
