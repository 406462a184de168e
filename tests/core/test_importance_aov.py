import numpy as np
import pytest

from expressive_addon.core import aov, descriptor, importance


def test_from_depth_focus_keeps_detail():
    d = np.array([[5.0, 6.0, 7.0, np.inf]], np.float32)
    imp = importance.from_depth(d, focus=5.0, falloff=2.0)
    assert imp[0, 0] == 0.0 and imp[0, 2] == pytest.approx(1.0) and imp[0, 3] == 0.0
    assert imp[0, 1] == pytest.approx(0.5)
    inv = importance.from_depth(d, focus=5.0, falloff=2.0, sharp_in_focus=False)
    assert inv[0, 0] == pytest.approx(1.0) and inv[0, 2] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="falloff"):
        importance.from_depth(d, 5.0, 0.0)


def test_from_point_is_zero_at_centre_and_one_far():
    imp = importance.from_point((10, 20), centre=(10.5, 5.5), radius=4)
    # (x, y-up) = (10.5, 5.5) is column 10, row 10 - 5.5 - 0.5 = 4.
    assert imp[4, 10] == 0.0 and imp[0, 0] == pytest.approx(1.0)


def test_descriptor_layers_round_trip():
    h, w = 8, 9
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    n = np.dstack([0.05 * (xx - 4), 0.05 * (4 - yy), np.ones_like(xx)])
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    dep = np.full((h, w), 10.0, np.float32)
    dep[0, 0] = np.inf
    desc = descriptor.compute(n, dep)
    layers = aov.descriptor_layers(desc)
    assert set(layers) >= {"k1", "k2", "dir1", "mean_curvature", "valid"}
    back = aov.descriptor_from_layers(layers)
    for f in aov.LAYER_NAMES:
        assert np.array_equal(getattr(back, f), getattr(desc, f)), f
    with pytest.raises(ValueError, match="missing"):
        aov.descriptor_from_layers({"k1": layers["k1"]})
