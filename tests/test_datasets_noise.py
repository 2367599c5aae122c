"""cimloc.datasets.noise: the Kinect v1 axial noise model by hand, its statistics, quantization, range and dropouts."""

import numpy as np
import pytest

from cimloc.datasets import DatasetError, kinect_axial_sigma, kinect_noise


def test_axial_sigma_is_nguyen_et_al():
    z = np.array([0.5, 1.5, 3.5])
    assert kinect_axial_sigma(z) == pytest.approx(0.0012 + 0.0019 * (z - 0.4) ** 2, rel=1e-15)
    assert kinect_axial_sigma(z) == pytest.approx([0.001219, 0.0034990, 0.0194590], rel=1e-6)


def test_kinect_noise_statistics_and_seed():
    depth = np.full((200, 200), 2.0, np.float32)
    a = kinect_noise(depth, 5)
    assert np.array_equal(a, kinect_noise(depth, np.random.default_rng(5)))
    assert not np.array_equal(a, kinect_noise(depth, 6))
    ok = a > 0
    assert 0.98 < ok.mean() < 1.0  # 1 % dropouts
    assert np.std(a[ok]) == pytest.approx(kinect_axial_sigma(2.0), rel=0.1)
    mm = a[ok] * 1000
    assert np.allclose(mm, np.round(mm), atol=1e-3)  # quantized to 1 mm
    far = kinect_noise(np.array([[0.3, 9.0, 0.0, 3.0]], np.float32), 0, dropout=0.0)
    assert far[0, :3].tolist() == [0, 0, 0] and far[0, 3] > 2.9


def test_dropout_rate_and_bad_settings():
    depth = np.full((300, 300), 1.0, np.float32)
    a = kinect_noise(depth, 1, dropout=0.25)
    assert (a == 0).mean() == pytest.approx(0.25, abs=0.01)
    assert np.all(kinect_noise(depth, 1, dropout=1.0) == 0)
    assert kinect_noise(np.zeros((4, 4)), 0, dropout=0.0).max() == 0  # no surface stays no return
    with pytest.raises(DatasetError) as e:
        kinect_noise(depth, 0, dropout=1.5)
    assert e.value.field == "dropout"
    with pytest.raises(DatasetError):
        kinect_noise(depth, 0, min_range_m=2.0, max_range_m=1.0)
