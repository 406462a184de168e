"""Temporal coherence of the lines on the turntable, beside Freestyle.

Frame t's line image is warped onto frame t+1 with Blender's Vector pass
(Cycles, motion blur off; the warp, the residual and the convention are in
``expressive_addon/core/line_metrics.py``, checked here on a translating cube)
and compared with frame t+1's own line image:

* residual = sum |warp(L_t) - L_t+1| / sum (warp(L_t) + L_t+1), on line alpha:
  0 for identical images, 1 for lines that do not overlap (1 - Dice overlap
  for binary lines). It depends on line width: a 1-pixel slip costs more,
  relative to the line, the thinner the line.
* chamfer = symmetric mean distance in pixels between the line pixels
  (alpha > 0.5) of the two images: about width-independent.

Both are printed for the whole frame and for the moving region (Suzanne and
its outline: pixels whose Vector pass moves, dilated by 3 pixels; the static
pedestal, whose lines are coherent for any method, dilutes the whole-frame
numbers). Baselines: no warp (L_t against L_t+1) and an unrelated image (L_t
mirrored left-right). Run with ``pytest -s`` to see the table.

Lines here: our occluding contours (ink; every maximum of |grad depth|, and
again without the depth steps under about 1 %) and apparent ridges (pencil), from
the frame's depth and normal passes through the core API; Freestyle's default
line set (silhouettes, borders, creases; 3-pixel black lines) rendered as its
own pass in the same render.
"""


import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import lines_flow as lf  # noqa: E402
from bpy_scenes import add_camera, reset  # noqa: E402
from demo_blend import build_demos as bd  # noqa: E402
from demo_blend import render_gallery  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.core import line_metrics as lm  # noqa: E402

SIZE = (320, 240)
FRAMES = (1, 2, 3)   # two consecutive pairs: 1 -> 2 and 2 -> 3
SAMPLES = 4


def freestyle_available():
    return bool(getattr(bpy.app.build_options, "freestyle", False))


def render_frame(scene, frame, folder, *, freestyle=False, size=SIZE, samples=SAMPLES):
    """Render ``frame`` of ``scene`` from a temporary copy with Cycles into one
    multilayer EXR (Combined, Normal, Depth, Vector, and Freestyle as its own
    pass when asked), as the gallery and ``benchmarks/line_quality.py`` do.
    Returns (Passes, vector (H, W, 4), freestyle alpha or None)."""
    p, vector, fs = render_gallery.render_with_freestyle(
        scene, frame, folder, resolution=size, percentage=100, samples=samples,
        freestyle=freestyle)
    return p, vector, None if fs is None else fs[..., 3]


@pytest.fixture(scope="module")
def turntable(tmp_path_factory):
    """Frames 1-3 of the turntable demo at 320x240: passes, vectors, Freestyle alpha."""
    folder = tmp_path_factory.mktemp("turntable")
    scene = reset()
    bd.build_turntable(scene)
    out = {}
    for f in FRAMES:
        p, vec, fs = render_frame(scene, f, folder, freestyle=freestyle_available())
        out[f] = {"passes": p, "vector": vec, "freestyle": fs}
    return out


def pairs():
    return list(zip(FRAMES[:-1], FRAMES[1:]))


# --------------------------------------------------------------------------
# the helpers themselves (no render)


def test_vector_convention_on_a_synthetic_move():
    """A square that moves 3 pixels right and 2 up from t to t+1 has, in
    frame t+1's Vector pass, X = -3 and Y = -2 (pos(t) - pos(t+1), y up):
    warping frame t with it gives frame t+1 exactly, except where the square
    uncovered the background (zero vectors there keep frame t's content: a
    disocclusion, which no backward warp can fill)."""
    prev = np.zeros((30, 30), np.float32)
    prev[10:16, 8:14] = 1
    nxt = np.zeros_like(prev)
    nxt[8:14, 11:17] = 1
    vec = np.zeros((30, 30, 4), np.float32)
    vec[nxt > 0] = (-3, -2, 0, 0)
    w = lm.warp_previous(prev, vec)
    uncovered = (prev > 0) & (nxt == 0)
    assert np.array_equal(w[~uncovered], nxt[~uncovered])
    assert (w[uncovered] == 1).all()
    # The opposite sign would read the wrong place.
    assert not np.array_equal(lm.warp_previous(prev, -vec)[nxt > 0], nxt[nxt > 0])


def test_vector_pass_convention(tmp_path):
    """A cube moving 0.3 then 0.6 units right (and 0.15, 0.3 up) per frame
    under an orthographic camera (64 px over 3 units): frame 2's Vector pass
    reads X, Y = pos(1) - pos(2) and Z, W = pos(2) - pos(3), in pixels, y up."""
    scene = reset()
    add_camera(scene, 'ORTHO', location=(0, 0, 5), ortho_scale=3.0)
    bpy.ops.mesh.primitive_cube_add(size=0.8)
    cube = bpy.context.active_object
    for frame, (x, y) in ((1, (-0.6, -0.3)), (2, (-0.3, -0.15)), (3, (0.3, 0.15))):
        cube.location = (x, y, 0)
        cube.keyframe_insert("location", frame=frame)
    compat.set_keyframe_interpolation(cube, 'LINEAR')
    p, vec, _ = render_frame(scene, 2, tmp_path, size=(64, 48), samples=1)
    px = 64 / 3.0
    inner = p.coverage.copy()
    for _ in range(2):
        inner[1:-1, 1:-1] &= inner[:-2, 1:-1] & inner[2:, 1:-1] & inner[1:-1, :-2] & inner[1:-1, 2:]
    assert inner.sum() > 50
    got = np.median(vec[inner], axis=0)
    want = np.array([-0.3, -0.15, -0.6, -0.3]) * px
    print("\nVector pass on the moving cube (px): got", np.round(got, 3), "expected", np.round(want, 3))
    assert np.allclose(got, want, atol=0.05), (got, want)
    assert np.abs(vec[~lm.dilate(p.coverage, 2)]).max() == 0   # background does not move


@pytest.mark.render
def test_vector_warp_predicts_the_next_beauty(turntable):
    """Warping frame t's beauty by frame t+1's vectors (this convention)
    predicts frame t+1 better than no warp and than any other sign choice."""
    for t, t1 in pairs():
        a = turntable[t]["passes"].beauty[..., :3]
        b = turntable[t1]["passes"].beauty[..., :3]
        vec = turntable[t1]["vector"]
        err = {}
        for sx in (1, -1):
            for sy in (1, -1):
                v = vec.copy()
                v[..., 0] *= sx
                v[..., 1] *= sy
                err[(sx, sy)] = float(np.abs(lm.warp_previous(a, v) - b).mean())
        none = float(np.abs(a - b).mean())
        print("\nbeauty %d -> %d: mean |error| no warp %.4f, warped %.4f, other signs %s"
              % (t, t1, none, err[(1, 1)], {k: round(e, 4) for k, e in err.items() if k != (1, 1)}))
        assert err[(1, 1)] < 0.85 * none
        assert err[(1, 1)] < min(e for k, e in err.items() if k != (1, 1))


# --------------------------------------------------------------------------
# line coherence, ours and Freestyle's


OURS = ("contour", "contour >= 1% step", "contour+ridge")


def _our_images(turntable):
    """Per frame, our line alpha: contours (ink, every maximum of |grad d|),
    the same without the depth steps under about 1 % (``CONTOUR_MIN_STEP``:
    silhouettes only, no facet kinks), and contours over ridges (the ridge
    pencil's height scale is the first frame's, kept for the next ones)."""
    out, scale = {}, None
    for f in FRAMES:
        p = turntable[f]["passes"]
        rgba, parts, scale = lf.our_lines(p.normal, p.depth, ridge_scale=scale)
        strict = lf.contour_layer(p.depth, min_step=lf.CONTOUR_MIN_STEP)
        out[f] = {"contour": parts["contour"][..., 3], "contour >= 1% step": strict[..., 3],
                  "contour+ridge": rgba[..., 3]}
    return out


def _measure(images, turntable):
    """Mean over the frame pairs of residual and chamfer, warped and baselines,
    on the whole frame and on the moving region."""
    rows = []
    for t, t1 in pairs():
        vec = turntable[t1]["vector"]
        a, b = images[t], images[t1]
        w = lm.warp_previous(a, vec)
        m = lm.moving_region(vec)
        rows.append([lm.residual(w, b), lm.residual(a, b), lm.residual(a[:, ::-1], b),
                     lm.chamfer(w, b), lm.chamfer(a, b),
                     lm.residual(w * m, b * m), lm.chamfer(w * m, b * m)])
    r = np.mean(rows, axis=0)
    keys = ("residual", "residual_nowarp", "residual_unrelated", "chamfer", "chamfer_nowarp",
            "residual_moving", "chamfer_moving")
    return dict(zip(keys, r.tolist())), float(np.mean([images[f].mean() for f in FRAMES]))


HEADER = ("%-24s %6s | %8s %8s %9s | %8s %8s | %8s %8s"
          % ("lines", "cover", "resid", "no warp", "unrelated", "chamfer", "no warp",
             "resid mv", "chamf mv"))


def _row(name, m, cover):
    return ("%-24s %6.3f | %8.3f %8.3f %9.3f | %7.2fpx %7.2fpx | %8.3f %7.2fpx"
            % (name, cover, m["residual"], m["residual_nowarp"], m["residual_unrelated"],
               m["chamfer"], m["chamfer_nowarp"], m["residual_moving"], m["chamfer_moving"]))


@pytest.mark.render
def test_our_lines_are_coherent(turntable):
    ours = _our_images(turntable)
    print("\nturntable frames %s at %dx%d, Cycles %d samples; mean over the pairs"
          % (FRAMES, SIZE[0], SIZE[1], SAMPLES))
    print(HEADER)
    for kind in OURS:
        imgs = {f: ours[f][kind] for f in FRAMES}
        m, cover = _measure(imgs, turntable)
        print(_row("ours " + kind, m, cover))
        assert 0.01 < cover < 0.3, "the line image is empty or floods the frame"
        # Lines follow the surface: warping explains much of the change.
        assert m["residual"] < 0.85 * m["residual_nowarp"], m
        assert m["residual"] < 0.75 * m["residual_unrelated"], m
        assert m["chamfer"] < 0.7 * m["chamfer_nowarp"], m
        assert m["chamfer"] < 1.0, m   # less than a pixel of slip on average


@pytest.mark.render
def test_coherence_beside_freestyle(turntable):
    if not freestyle_available():
        pytest.skip("Freestyle is not built into this bpy module "
                    "(bpy.app.build_options.freestyle is False): no Freestyle comparison")
    fs = {f: turntable[f]["freestyle"] for f in FRAMES}
    for f in FRAMES:
        assert fs[f] is not None and fs[f].max() > 0.5 and 0.01 < fs[f].mean() < 0.3, \
            "Freestyle rendered no lines on frame %d" % f
    ours = _our_images(turntable)
    m_fs, c_fs = _measure(fs, turntable)
    m = {kind: _measure({f: ours[f][kind] for f in FRAMES}, turntable) for kind in OURS}
    print("\ncoherence on turntable frames %s at %dx%d (Blender %s); mean over the pairs"
          % (FRAMES, SIZE[0], SIZE[1], bpy.app.version_string))
    print(HEADER)
    for kind in OURS:
        print(_row("ours " + kind, *m[kind]))
    print(_row("Freestyle (default)", m_fs, c_fs))
    for kind in OURS:
        mo = m[kind][0]
        print("ours %s / Freestyle: residual %.2f, chamfer %.2f (moving region: %.2f, %.2f)"
              % (kind, mo["residual"] / m_fs["residual"], mo["chamfer"] / m_fs["chamfer"],
                 mo["residual_moving"] / m_fs["residual_moving"],
                 mo["chamfer_moving"] / m_fs["chamfer_moving"]))
    # Freestyle's lines, drawn along mesh edges, are coherent too.
    assert m_fs["residual"] < 0.85 * m_fs["residual_nowarp"], m_fs
    # Measured on 4.5.15 and 5.2.3 (frames 1-3): our ink contours' residual
    # is Freestyle's within 1 % and their chamfer about 0.67 of it; with the
    # 1 % step threshold the residual is about 1.25 x Freestyle's (lines
    # that hover at the threshold blink) and the chamfer about 0.95 x. The
    # bounds leave room for sampling noise, not for a regression (dashed or
    # flickering lines).
    mc, ms = m["contour"][0], m["contour >= 1% step"][0]
    assert mc["residual"] <= 1.2 * m_fs["residual"], (mc, m_fs)
    assert mc["chamfer"] <= 1.2 * m_fs["chamfer"], (mc, m_fs)
    assert ms["residual"] <= 1.45 * m_fs["residual"], (ms, m_fs)
    assert ms["chamfer"] <= 1.2 * m_fs["chamfer"], (ms, m_fs)
