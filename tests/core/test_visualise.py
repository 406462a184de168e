import numpy as np
import pytest

from expressive_addon.core import visualise


def test_normal_rgb_maps_axes_and_background():
    n = np.zeros((2, 2, 3), np.float32)
    n[0, 0] = (0, 0, 1)
    n[0, 1] = (1, 0, 0)
    n[1, 0] = (0, -1, 0)
    cov = np.array([[True, True], [True, False]])
    rgb = visualise.normal_rgb(n, cov)
    assert np.allclose(rgb[0, 0], (0.5, 0.5, 1.0))
    assert np.allclose(rgb[0, 1], (1.0, 0.5, 0.5))
    assert np.allclose(rgb[1, 0], (0.5, 0.0, 0.5))
    assert np.allclose(rgb[1, 1], 0.0)


def test_depth_grey_near_is_white_and_background_black():
    d = np.array([[1.0, 2.0], [3.0, np.inf]], np.float32)
    g = visualise.depth_grey(d)
    assert g[0, 0] == pytest.approx(1.0) and g[1, 0] == pytest.approx(0.15)
    assert g[0, 1] == pytest.approx(0.575) and g[1, 1] == 0.0
    assert (visualise.depth_grey(np.full((3, 3), np.inf, np.float32)) == 0).all()


def test_linear_to_srgb_known_values():
    v = visualise.linear_to_srgb(np.array([0.0, 0.0031308, 0.18, 1.0, 2.0]))
    assert np.allclose(v, [0.0, 0.04045, 0.4614, 1.0, 1.0], atol=1e-3)


def test_bad_shapes():
    with pytest.raises(ValueError):
        visualise.normal_rgb(np.zeros((2, 2)))
    with pytest.raises(ValueError):
        visualise.depth_grey(np.zeros((2, 2, 3)))
