"""Line layers (core.line_layers): specs, one layer per line definition, composition."""

import numpy as np
import pytest

from expressive_addon.core import camera, descriptor, line_layers
from expressive_addon.core.line_layers import FrameInputs, LayerSpec, compose, render_layer


def sphere_frame(n=96, r=30.0, plane=True):
    """Orthographic unit-less sphere of radius r px over a far plane (or background)."""
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    x = col + 0.5 - n / 2
    y = n / 2 - (row + 0.5)
    rho2 = x * x + y * y
    inside = rho2 < r * r
    nz = np.sqrt(np.clip(1 - rho2 / (r * r), 0, 1))
    normal = np.where(inside[..., None], np.stack((x / r, y / r, nz), -1), 0)
    depth = np.where(inside, 100.0 - r * nz, np.inf)
    if plane:
        normal[~inside] = (0, 0, 1)
        depth[~inside] = 140.0
    return normal.astype(np.float32), depth.astype(np.float32), np.sqrt(rho2), inside


def test_contour_layer_draws_the_silhouette_only():
    normal, depth, rho, inside = sphere_frame()
    inp = FrameInputs(normal=normal, depth=depth)
    out = render_layer(LayerSpec(kind="contour", mode="ink", size=2.0), inp)
    a = out[..., 3]
    assert out.shape == (96, 96, 4) and out.dtype == np.float32
    drawn = a > 0.5
    assert drawn.sum() > 2 * np.pi * 30 * 0.8            # the whole circle
    assert np.abs(rho[drawn] - 30).max() < 2.5           # on the silhouette
    # A flat plane alone gives no line.
    flat = FrameInputs(normal=np.broadcast_to(np.float32([0, 0, 1]), (64, 64, 3)).copy(),
                       depth=np.full((64, 64), 5.0, np.float32))
    for kind in ("contour", "surface_edge"):
        assert render_layer(LayerSpec(kind=kind), flat)[..., 3].max() == 0


def test_opacity_colour_and_compose_order():
    normal, depth, _, _ = sphere_frame()
    inp = FrameInputs(normal=normal, depth=depth)
    red = render_layer(LayerSpec(kind="contour", color=(1, 0, 0), opacity=0.5, size=2.0), inp)
    a = red[..., 3]
    full = render_layer(LayerSpec(kind="contour", color=(1, 0, 0), size=2.0), inp)[..., 3]
    assert full.max() > 0.95 and np.allclose(a, 0.5 * full) and np.isclose(a.max(), 0.5, atol=0.03)
    on = a > 0
    assert np.allclose(red[on, 0], a[on]) and np.allclose(red[on, 1:3], 0)   # premultiplied red
    blue = render_layer(LayerSpec(kind="contour", color=(0, 0, 1), size=2.0), inp)
    bg = np.full((96, 96, 3), 0.25, np.float32)
    top_blue = compose([red, blue], "RENDER", color=bg)
    top_red = compose([blue, red], "RENDER", color=bg)
    px = np.unravel_index(np.argmax(blue[..., 3] * (a > 0.4)), a.shape)
    ab, ar = blue[px][3], red[px][3]                     # anti-aliased: not exactly 1 and 0.5
    assert ab > 0.98 and abs(ar - 0.5) < 0.03
    over = lambda top, bottom: top[:3] + (1 - top[3]) * bottom        # premultiplied over
    assert np.allclose(top_blue[px], np.r_[over(blue[px], over(red[px], 0.25)), 1], atol=1e-6)
    assert np.allclose(top_red[px], np.r_[over(red[px], over(blue[px], 0.25)), 1], atol=1e-6)
    assert top_blue[px][2] > 0.97 and abs(top_red[px][0] - 0.5) < 0.03
    assert np.allclose(top_blue[0, 0], (0.25, 0.25, 0.25, 1))   # background kept
    paper = compose([blue], "PAPER", paper_color=(1, 1, 0.9))
    assert np.allclose(paper[0, 0], (1, 1, 0.9, 1))
    clear = compose([red], "TRANSPARENT")
    assert clear[0, 0, 3] == 0
    assert np.allclose(clear[px], (1, 0, 0, ar), atol=1e-6)    # straight alpha out


def test_ridge_layer_from_a_lazy_descriptor_and_valleys_elsewhere():
    # Height field with a ridge along x = 0 and a valley along x = 20 (px).
    n = 80
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    x = col - 30
    h = 6 * np.exp(-x * x / 50) - 6 * np.exp(-(x - 24) ** 2 / 50)
    gx = np.gradient(h, axis=1)
    normal = np.stack((-gx, np.zeros_like(gx), np.ones_like(gx)), -1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    depth = np.full((n, n), 50.0) - h
    calls = []

    def lazy():
        calls.append(1)
        return descriptor.compute(normal.astype(np.float32), depth.astype(np.float32),
                                  foreshortening=0.0, iterations=2)

    inp = FrameInputs(normal=normal.astype(np.float32), depth=depth.astype(np.float32),
                      descriptor=lazy)
    # threshold 0.1 / 0.2 keeps the bump's ridge and the dip's valley, not the
    # weaker shoulders between them (a convex rim at x ~ 45, concave foot at x ~ 39).
    ridge = render_layer(LayerSpec(kind="ridge", height_scale=0.2, threshold=0.5, size=2.0), inp)
    valley = render_layer(LayerSpec(kind="valley", height_scale=0.2, threshold=0.5, size=2.0), inp)
    assert len(calls) == 1                                  # computed once for both layers
    cr = np.flatnonzero(ridge[10:-10, 5:-5, 3].max(axis=0) > 0.5) + 5
    cv = np.flatnonzero(valley[10:-10, 5:-5, 3].max(axis=0) > 0.5) + 5
    assert cr.size and np.abs(cr - 30).max() <= 1.5
    assert cv.size and np.abs(cv - 54).max() <= 1.5


def test_pencil_threshold_and_height_scale():
    normal, depth, _, _ = sphere_frame()
    inp = FrameInputs(normal=normal, depth=depth)
    # (strong=0: no hysteresis, so the faint line is drawn, faintly)
    weak = render_layer(LayerSpec(kind="contour", mode="pencil", height_scale=10.0,
                                  threshold=0.0, strong=0.0, size=2.0), inp)
    strong = render_layer(LayerSpec(kind="contour", mode="pencil", height_scale=0.01,
                                    threshold=0.0, size=2.0), inp)
    assert 0 < weak[..., 3].max() < 0.5 < strong[..., 3].max()
    # Profiles below threshold * height_scale are not drawn.
    assert render_layer(LayerSpec(kind="contour", height_scale=10.0, threshold=0.5),
                        inp)[..., 3].max() == 0


def test_luminance_edges_on_a_plain_image():
    # An antialiased step edge centred on column 30.
    col = np.arange(60) + 0.5
    img = np.broadcast_to((0.5 + 0.5 * np.tanh((col - 30.5) / 1.5))[None, :, None],
                          (60, 60, 3)).astype(np.float32)
    inp = FrameInputs(luminance=img, color=img, video=True)
    out = render_layer(LayerSpec(kind="luminance_edge", size=2.0), inp)
    cols = np.flatnonzero(out[5:-5, 5:-5, 3].max(axis=0) > 0.5) + 5
    assert cols.size and np.all(np.abs(cols - 30) <= 1)
    comp = compose([out], "RENDER", color=img)
    assert comp.shape == (60, 60, 4) and np.allclose(comp[:, 40:], (1, 1, 1, 1), atol=1e-3)
    assert np.allclose(comp[:, 30, :3].max(), 0)              # black ink on the edge


def test_colour_from_render_and_ramp():
    normal, depth, _, _ = sphere_frame()
    colour = np.zeros((96, 96, 3), np.float32)
    colour[..., 1] = 0.8
    inp = FrameInputs(normal=normal, depth=depth, color=colour)
    out = render_layer(LayerSpec(kind="contour", color_source="RENDER", size=2.0), inp)
    on = out[..., 3] > 0.5
    assert np.allclose(out[on, 1] / out[on, 3], 0.8, atol=1e-5) and np.allclose(out[on, 0], 0)
    ramp = render_layer(LayerSpec(kind="contour", color_source="RAMP", ramp_low=(0, 0, 1),
                                  ramp_high=(1, 0, 0), size=2.0), inp)
    on = ramp[..., 3] > 0.5
    assert ramp[on, 0].max() > 0.5                         # strong contour is at the high end


def test_bad_specs_name_the_field():
    for d, fieldname in [({"kind": "ridges"}, "kind"), ({"size": -1}, "size"),
                         ({"opacity": 2}, "opacity"), ({"color": [1, 0]}, "color"),
                         ({"samples": 2.5}, "samples"), ({"threshold": float("nan")}, "threshold"),
                         ({"mode": "crayon"}, "mode"), ({"enabled": "yes"}, "enabled"),
                         ({"size": "3"}, "size"), ({"bogus": 1}, "bogus")]:
        with pytest.raises(ValueError, match=fieldname):
            LayerSpec.from_dict(d, where="preset.lines[0]")
    spec = LayerSpec.from_dict({"kind": "valley", "color": [0.1, 0.2, 0.3]})
    assert spec.color == (0.1, 0.2, 0.3)
    assert LayerSpec.from_dict(spec.to_dict()) == spec


def test_bad_frames_say_what_is_missing():
    normal, depth, _, _ = sphere_frame()
    with pytest.raises(ValueError, match="depth"):
        render_layer(LayerSpec(kind="contour"), FrameInputs(normal=normal))
    with pytest.raises(ValueError, match="normal"):
        render_layer(LayerSpec(kind="surface_edge"), FrameInputs(depth=depth))
    with pytest.raises(ValueError, match="descriptor"):
        render_layer(LayerSpec(kind="ridge"), FrameInputs(normal=normal, depth=depth))
    with pytest.raises(ValueError, match="larger than"):
        render_layer(LayerSpec(kind="contour", size=200.0), FrameInputs(depth=depth))
    # All background, and NaN in passes: empty or partial lines, no crash, finite output.
    bg = np.full((40, 40), np.inf, np.float32)
    assert render_layer(LayerSpec(kind="contour"), FrameInputs(depth=bg))[..., 3].max() == 0
    d = depth.copy()
    d[40:50, 40:50] = np.nan
    n = normal.copy()
    n[10:20, 10:20] = np.nan
    for kind in ("contour", "surface_edge"):
        out = render_layer(LayerSpec(kind=kind), FrameInputs(normal=n, depth=d))
        assert np.all(np.isfinite(out))


def test_unproject_inverts_the_projection():
    for proj in ("PERSP", "ORTHO"):
        P = camera.projection_matrix(proj, lens=50, sensor_width=36, sensor_height=24,
                                     sensor_fit='AUTO', ortho_scale=6, shift_x=0.1, shift_y=-0.05,
                                     clip_start=0.1, clip_end=100, width=64, height=48)
        M = np.eye(4)
        M[:3, 3] = (1, 2, 3)
        rng = np.random.default_rng(0)
        depth = rng.uniform(2, 9, (48, 64))
        world = camera.unproject(depth, proj, P, M, (64, 48), (0, 0, 64, 48))
        cam = world - (1, 2, 3)
        assert np.allclose(-cam[..., 2], depth, rtol=1e-6) and world.dtype == np.float32
        clip = np.concatenate((cam, np.ones(cam.shape[:2] + (1,))), -1) @ P.T
        ndc = clip[..., :2] / clip[..., 3:4]
        cols = (ndc[..., 0] + 1) / 2 * 64 - 0.5
        rows = (1 - ndc[..., 1]) / 2 * 48 - 0.5
        rr, cc = np.mgrid[0:48, 0:64]
        # float32 positions: a thousandth of a pixel
        assert np.allclose(cols, cc, atol=1e-3) and np.allclose(rows, rr, atol=1e-3)
    bg = camera.unproject(np.full((2, 2), np.inf), "PERSP", P, M, (64, 48), (0, 0, 2, 2))
    assert np.all(np.isnan(bg))


def test_noise_fields_reach_the_brush():
    normal, depth, _, _ = sphere_frame()
    inp = FrameInputs(normal=normal, depth=depth)
    base = render_layer(LayerSpec(kind="contour", color=(0.5, 0.2, 0.2), size=2.0), inp)
    jit = render_layer(LayerSpec(kind="contour", color=(0.5, 0.2, 0.2), size=2.0,
                                 color_jitter=0.8, noise_scale=6.0), inp)
    assert np.array_equal(base[..., 3], jit[..., 3])            # alpha and places kept
    assert np.abs(base[..., :3] - jit[..., :3]).max() > 0.05     # colours vary
    wob = render_layer(LayerSpec(kind="contour", size=2.0, wobble=2.0, noise_scale=6.0), inp)
    assert not np.array_equal(base[..., 3] > 0, wob[..., 3] > 0)
    for fp in ("soft", "rough"):
        assert render_layer(LayerSpec(kind="contour", size=3.0, footprint=fp), inp)[..., 3].max() > 0
    with pytest.raises(ValueError, match="samples"):
        LayerSpec.from_dict({"samples": 1})
    with pytest.raises(ValueError, match="wobble"):
        LayerSpec.from_dict({"wobble": -1.0})
