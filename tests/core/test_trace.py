"""Lines as vectors (issue 22): tracing the implicit-brush lines into strokes
(core.trace) and writing them as SVG (core.svg). No bpy. Frame coordinates:
x right, y down, pixel centres at +0.5."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from expressive_addon.core import brushes, lines, svg, trace
from expressive_addon.core.line_layers import FrameInputs, LayerSpec, profiles_of

from svg_raster import find_chromium, iou, rasterise


def aa_disk(n, R, cx, cy, ss=8):
    """Area coverage (ss x ss supersampled) of the disk of radius R at (cx, cy)."""
    o = (np.arange(ss) + 0.5) / ss
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    cov = np.zeros((n, n))
    for a in o:
        for b in o:
            cov += np.hypot(col + a - cx, row + b - cy) < R
    return (cov / ss / ss).astype(np.float32)


def wavy_profiles(n=161, s=4.0):
    """The wavy surface of fig. 7.2 (tests/core/test_lines.py): h = cos(r/s) / (1 + 0.2 r/s)."""
    c = (n - 1) / 2
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    x, y = col - c, c - row
    r = np.hypot(x, y)
    h = (np.cos(r / s) / (1 + 0.2 * r / s)).astype(np.float32)
    d = (np.stack((x, y), -1) / np.maximum(r, 1e-9)[..., None]).astype(np.float32)
    return lines.smooth_skeleton(lines.extract_profiles(h, d)), c


def ridge_field(n, lines_, sigma=1.5):
    """h = the max over straight ridges ``(angle, (x0, y0), amplitude(x, y))``
    of amplitude * exp(-d^2 / 2 sigma^2); theta the normal of the ridge that
    wins. Grid: x = column, y = row (down); theta in (x right, y up)."""
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    best = np.full((n, n), -1.0)
    theta = np.zeros((n, n, 2))
    for ang, (x0, y0), amp in lines_:
        nx, ny = -np.sin(ang), np.cos(ang)            # normal, x right, y up
        X, Y = col - x0, -(row - y0)
        dist = X * nx + Y * ny
        h = amp(col, row) * np.exp(-dist ** 2 / (2 * sigma ** 2))
        win = h > best
        best = np.where(win, h, best)
        sgn = np.sign(dist + 1e-9)[..., None]
        theta = np.where(win[..., None], np.stack((np.full_like(X, nx), np.full_like(X, ny)), -1) * sgn,
                         theta)
    h, th = best.astype(np.float32), theta.astype(np.float32)
    g = lines.singularity(th)
    return lines.smooth_skeleton(lines.extract_profiles(h, th, g))


def segment_profiles(n, segments, reach=1.0):
    """Exact profiles of straight segments ``((x0, y0), (x1, y1))`` in frame
    coordinates (x right, y down, pixel centres at +0.5): every pixel within
    ``reach`` px of a segment (the nearest one) has its skeleton point on it.
    Tests the tracer's merge rule apart from what the profile fit resolves
    (two ridges 3 px apart are one profile maximum at k = 4)."""
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    qx, qy = col + 0.5, row + 0.5
    best = np.full((n, n), np.inf)
    off = np.zeros((n, n))
    direction = np.zeros((n, n, 2))
    for (x0, y0), (x1, y1) in segments:
        L = np.hypot(x1 - x0, y1 - y0)
        tx, ty = (x1 - x0) / L, (y1 - y0) / L
        nx, ny = -ty, tx
        t = (qx - x0) * tx + (qy - y0) * ty
        dist = (qx - x0) * nx + (qy - y0) * ny
        win = (t >= 0) & (t <= L) & (np.abs(dist) <= reach) & (np.abs(dist) < best)
        best[win] = np.abs(dist[win])
        off[win] = -dist[win]                      # skeleton = pixel + offset * direction
        direction[win] = (nx, -ny)                 # direction in (x right, y up)
    valid = np.isfinite(best)
    f = np.float32
    return lines.Profiles(offset=off.astype(f), height=valid.astype(f),
                          curvature=-valid.astype(f), step=np.ones((n, n), f),
                          direction=direction.astype(f), valid=valid)


def dense(stroke, step=0.05):
    """Points every ``step`` px along a stroke's polyline."""
    p = stroke.points.astype(np.float64)
    if stroke.closed:
        p = np.concatenate((p, p[:1]))
    out = [p[:1]]
    for a, b in zip(p[:-1], p[1:]):
        k = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
        t = (np.arange(1, k + 1) / k)[:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out)


def distance_to_line(pts, ang, x0, y0):
    nx, ny = -np.sin(ang), np.cos(ang)
    return (pts[:, 0] - 0.5 - x0) * nx - (pts[:, 1] - 0.5 - y0) * ny


# ---------------------------------------------------------------------------
# geometry


def test_analytic_disk_contour_is_one_closed_path_on_the_circle():
    n, R, cx, cy = 128, 40.3, 64.2, 63.7
    lum = 1 - 0.8 * aa_disk(n, R, cx, cy)
    spec = LayerSpec(name="Edges", kind="luminance_edge", size=2.0, scale=0.0)
    layer = trace.trace_layer(spec, FrameInputs(luminance=lum))
    assert len(layer.strokes) == 1
    s = layer.strokes[0]
    assert s.closed and len(s) >= 12
    dv = np.hypot(s.points[:, 0] - cx, s.points[:, 1] - cy) - R
    assert np.sqrt(np.mean(dv ** 2)) < 0.1
    # between the vertices the polyline stays within the tolerance (chords sag inside)
    q = dense(s)
    dq = np.hypot(q[:, 0] - cx, q[:, 1] - cy) - R
    assert np.abs(dq).max() < trace.DEFAULT_TOLERANCE + 0.1
    # simplified: far fewer vertices than the ~250 pixels of line
    assert len(s) < 80


def test_point_sampled_depth_disk_contour_is_one_closed_path():
    """Depth is point-sampled (one depth per pixel), so the silhouette's
    skeleton is a staircase quantised to pixel edges; smoothing along the
    chain brings it back to about 0.1 px (documented limit: under 0.15)."""
    n, R, cx, cy = 128, 40.3, 64.2, 63.7
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    depth = np.where(np.hypot(col + 0.5 - cx, row + 0.5 - cy) < R, 5.0, np.inf).astype(np.float32)
    layer = trace.trace_layer(LayerSpec(kind="contour", size=2.0), FrameInputs(depth=depth))
    assert len(layer.strokes) == 1 and layer.strokes[0].closed
    s = layer.strokes[0]
    dv = np.hypot(s.points[:, 0] - cx, s.points[:, 1] - cy) - R
    assert np.sqrt(np.mean(dv ** 2)) < 0.15
    assert np.abs(dv).max() < 0.5


def test_wavy_ridge_rings_give_one_path_each_on_the_analytic_radii():
    p, c = wavy_profiles()
    strokes = trace.trace_profiles(p, width=2.0)
    rings = np.array([24.78, 50.04, 75.23])       # maxima of cos(r)/(1 + 0.2 r), x 4 px
    for R in rings:
        near = []
        for s in strokes:
            r = np.hypot(s.points[:, 0] - c - 0.5, s.points[:, 1] - c - 0.5)
            if np.all(np.abs(r - R) < 2):
                near.append((s, r))
        assert len(near) == 1, "ring %.2f: %d paths" % (R, len(near))
        s, r = near[0]
        assert s.closed
        assert np.abs(r - R).max() < 0.25
        assert s.length > 2 * np.pi * R * 0.97


def test_crossing_lines_each_stay_one_path_through_the_junction():
    n, x0, y0 = 121, 60.3, 60.7
    a1, a2 = 0.3, 1.7
    one = lambda col, row: np.ones_like(col)  # noqa: E731
    p = ridge_field(n, [(a1, (x0, y0), one), (a2, (x0, y0), one)])
    # the junction is singular: the raster has no line there, the tracing bridges it
    assert not p.valid[int(y0) - 1:int(y0) + 2, int(x0) - 1:int(x0) + 2].all()
    strokes = trace.trace_profiles(p, width=2.0, min_height=0.1)
    for ang in (a1, a2):
        on = [s for s in strokes if np.all(np.abs(distance_to_line(s.points, ang, x0, y0)) < 1.0)]
        assert len(on) == 1, "line at %.1f rad: %d paths" % (ang, len(on))
        pts = on[0].points
        t = (pts[:, 0] - 0.5 - x0) * np.cos(ang) - (pts[:, 1] - 0.5 - y0) * np.sin(ang)
        assert t.min() < -40 and t.max() > 40          # through the junction, both sides
    assert len(strokes) == 2


def _along(strokes, x0, y0, ang):
    c, s_ = np.cos(ang), np.sin(ang)
    return [(s.points[:, 0] - x0) * c + (s.points[:, 1] - y0) * s_ for s in strokes]


@pytest.mark.parametrize("gap", [1.0, 6.0])
def test_a_short_gap_along_a_straight_line_joins_into_one_path(gap):
    """The merge rule: ends that point at each other (within 30 degrees, tangents
    agreeing within 30 degrees) across up to 9 px join, so a line broken for
    ``gap`` px is one path that spans both pieces."""
    ang = 0.2
    c, s = np.cos(ang), np.sin(ang)
    x0, y0 = 8.3, 30.6
    a = ((x0, y0), (x0 + 50 * c, y0 + 50 * s))
    b = ((x0 + (50 + gap) * c, y0 + (50 + gap) * s), (x0 + 100 * c, y0 + 100 * s))
    p = segment_profiles(128, [a, b])
    assert len(trace.trace_profiles(p, width=2.0, settings=trace.TraceSettings(bridge=0, near=0)
                                    )) == (1 if gap <= 1 else 2)        # the gap is real
    strokes = trace.trace_profiles(p, width=2.0)
    assert len(strokes) == 1 and not strokes[0].closed
    t = _along(strokes, x0, y0, ang)[0]
    assert t.min() < 1 and t.max() > 99
    assert len(strokes[0]) == 2                 # and it is straight: its two ends


@pytest.mark.parametrize("layout", ["side_by_side", "overlapping", "end_to_end"])
def test_two_parallel_lines_3px_apart_do_not_join(layout):
    """Side by side, overlapping by 10 px, or one starting 6 px after the other
    ends (a 3 px side jog, which the rule refuses: an end must lie within
    max(1.5 px, gap / 4) of the other's tangent line), two parallel lines 3 px
    apart stay two paths."""
    ang = 0.2
    c, s = np.cos(ang), np.sin(ang)
    x0, y0 = 8.3, 30.6
    nx, ny = -s * 3.0, c * 3.0
    t0, t1 = {"side_by_side": ((0, 100), (0, 100)), "overlapping": ((0, 55), (45, 100)),
              "end_to_end": ((0, 47), (53, 100))}[layout]
    seg = lambda t, dx=0.0, dy=0.0: ((x0 + t[0] * c + dx, y0 + t[0] * s + dy),  # noqa: E731
                                     (x0 + t[1] * c + dx, y0 + t[1] * s + dy))
    p = segment_profiles(128, [seg(t0), seg(t1, nx, ny)])
    strokes = trace.trace_profiles(p, width=2.0)
    assert len(strokes) == 2
    for st, (lo, hi) in zip(sorted(strokes, key=lambda st: st.points[:, 1].mean()), (t0, t1)):
        t = _along([st], x0, y0, ang)[0]
        assert abs(t.min() - lo) < 1.5 and abs(t.max() - hi) < 1.5


def test_crossing_segments_stay_one_path_each_side_and_a_t_keeps_its_bar():
    """The same merge rule at junctions on exact skeletons: at a crossing with
    its centre 3 px missing on both lines, each line is one path through it;
    with a stem that stops 2 px short of a bar, the bar stays whole and the
    stem is its own path (a T needs two)."""
    cx, cy = 64.2, 63.7
    arms = []
    for ang in (0.3, 0.3 + 1.4):
        c, s = np.cos(ang), np.sin(ang)
        arms += [((cx - 50 * c, cy - 50 * s), (cx - 3 * c, cy - 3 * s)),
                 ((cx + 3 * c, cy + 3 * s), (cx + 50 * c, cy + 50 * s))]
    strokes = trace.trace_profiles(segment_profiles(128, arms), width=2.0)
    assert len(strokes) == 2
    for st in strokes:
        r = np.hypot(st.points[:, 0] - cx, st.points[:, 1] - cy)
        assert r.max() > 49 and len(st) == 2          # both arms, one straight path
    bar = ((14.0, 40.3), (114.0, 40.3))
    stem = ((64.3, 43.0), (64.3, 110.0))
    strokes = trace.trace_profiles(segment_profiles(128, [bar, stem]), width=2.0)
    assert len(strokes) == 2
    xs = sorted(np.ptp(st.points[:, 0]) for st in strokes)
    assert xs[1] > 98 and xs[0] < 1


def test_t_junction_keeps_the_bar_whole():
    n = 121
    one = lambda col, row: np.ones_like(col)  # noqa: E731
    stem = lambda col, row: (row > 60.7).astype(np.float64)  # noqa: E731  (below the bar only)
    p = ridge_field(n, [(0.0, (60.3, 60.7), one), (np.pi / 2, (60.3, 60.7), stem)])
    strokes = trace.trace_profiles(p, width=2.0, min_height=0.1)
    bar = [s for s in strokes if np.all(np.abs(distance_to_line(s.points, 0.0, 60.3, 60.7)) < 1.0)]
    assert len(bar) == 1
    assert bar[0].points[:, 0].min() < 10 and bar[0].points[:, 0].max() > 110
    assert len(strokes) <= 2


def test_straight_line_simplifies_to_its_two_ends():
    amp = lambda col, row: np.ones_like(col)  # noqa: E731
    p = ridge_field(64, [(0.2, (32.0, 32.4), amp)])
    strokes = trace.trace_profiles(p, width=2.0, min_height=0.1)
    assert len(strokes) == 1
    assert len(strokes[0]) == 2 and not strokes[0].closed


def test_width_follows_a_narrowing_profile():
    """Size Follows Strength: the brush narrows with the profile height; the
    per-vertex widths match within 10 %."""
    amp = lambda col, row: 1.0 - 0.6 * col / 127.0  # noqa: E731  (1 -> 0.4 along x)
    p = ridge_field(128, [(0.0, (64.0, 64.3), amp)], sigma=2.0)
    spec = LayerSpec(kind="ridge", size=6.0, scale_with_height=True, height_scale=1.0,
                     threshold=0.05)
    strokes = trace.trace_profiles(p, min_height=0.05,
                                   attributes=lambda idx: trace.brush_attributes(spec, p, idx))
    assert len(strokes) == 1
    s = strokes[0]
    assert len(s) >= 2 and s.points[:, 0].min() < 6 and s.points[:, 0].max() > 122
    # the brush's width along the line: 6 px x the profile height of the pixel
    # nearest the skeleton in each column (what the raster layer draws)
    cols = np.arange(8, 120)
    rows = np.argmin(np.where(p.valid, np.abs(p.offset), np.inf)[:, cols], axis=0)
    brush = 6.0 * np.clip(p.height[rows, cols], 0, 1)
    i = np.argsort(s.points[:, 0])
    w = np.interp(cols + 0.5, s.points[i, 0], s.width[i])    # the stroke's width there
    assert np.all(np.abs(w - brush) <= 0.1 * brush)
    assert brush[0] > 1.8 * brush[-1]                        # it does narrow
    # and the profile follows the analytic amplitude 1 -> 0.4 (the cubic fit of a
    # Gaussian peak sits a little under it)
    assert np.all(np.abs(brush / (6.0 * (1 - 0.6 * cols / 127.0)) - 0.93) < 0.07)


def test_pencil_opacity_and_ramp_colour_are_carried():
    amp = lambda col, row: 0.2 + 0.8 * col / 127.0  # noqa: E731
    p = ridge_field(128, [(0.0, (64.0, 64.3), amp)], sigma=2.0)
    spec = LayerSpec(kind="ridge", mode="pencil", size=3.0, height_scale=1.0, threshold=0.1,
                     color_source="RAMP", ramp_low=(1.0, 0.0, 0.0), ramp_high=(0.0, 0.0, 1.0))
    s, = trace.trace_profiles(p, min_height=0.1,
                              attributes=lambda idx: trace.brush_attributes(spec, p, idx))
    i = np.argsort(s.points[:, 0])
    lo, hi = i[0], i[-1]
    assert s.opacity[lo] < 0.4 and s.opacity[hi] > 0.8           # lambda = height / scale
    assert s.color[lo, 0] > 0.7 and s.color[hi, 2] > 0.85        # weak red -> strong blue
    assert np.all(s.width == np.float32(3.0))


# ---------------------------------------------------------------------------
# SVG


def _svg_tree(text):
    root = ET.fromstring(text.encode("utf-8"))
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert root.get("version") == "1.1"
    assert not [e for e in root.iter() if e.tag.endswith("script")]
    assert "<style" not in text and "javascript" not in text.lower()
    return root


@pytest.mark.parametrize("style", svg.STYLES)
def test_svg_parses_has_the_viewbox_and_matches_the_raster_in_chromium(tmp_path, style):
    if find_chromium() is None:
        pytest.fail("headless Chromium is needed to rasterise the SVG and was not found on PATH: "
                    "tools/setup_envs.sh installs the Debian package 'chromium'")
    p, c = wavy_profiles(161)
    H, W = p.offset.shape
    ras = brushes.render(p, "ink", size=3.0)
    layer = trace.LayerStrokes("Rings", (W, H), trace.trace_profiles(p, width=3.0))
    text = svg.document([layer], (W, H), style=style)
    root = _svg_tree(text)
    assert root.get("viewBox") == "0 0 %d %d" % (W, H)
    assert root.get("width") == "%dpx" % W and root.get("height") == "%dpx" % H
    groups = root.findall("{http://www.w3.org/2000/svg}g")
    assert len(groups) == 1 and len(groups[0]) >= 3
    path = tmp_path / "rings.svg"
    svg.write(path, text)
    img = rasterise(path, W, H)
    ink = (1 - img.mean(axis=2)) > 0.5
    ref = ras[..., 3] > 0.5
    assert ref.sum() > 2000
    assert iou(ink, ref) >= 0.85
    # an SVG drawn one pixel off would not match: the viewBox is the pixel grid
    assert iou(np.roll(ink, 2, axis=1), ref) < iou(ink, ref) - 0.2


def test_svg_of_several_layers_groups_and_colours():
    p, c = wavy_profiles(81)
    H, W = p.offset.shape
    red = trace.LayerStrokes("Ridges", (W, H), trace.trace_profiles(p, width=2.0, color=(1, 0, 0)),
                             opacity=0.5)
    pale = trace.LayerStrokes("Ridges", (W, H), trace.trace_profiles(p, width=4.0, opacity=0.25))
    text = svg.document([red, pale], (W, H), paper=(1.0, 1.0, 0.9), title="frame 1 <lines>")
    root = _svg_tree(text)
    ns = "{http://www.w3.org/2000/svg}"
    g = root.findall(ns + "g")
    assert [x.get("id") for x in g] == ["lines_Ridges", "lines_Ridges_2"]
    assert g[0].get("opacity") == "0.5"
    assert {e.get("stroke") for e in g[0]} == {"#ff0000"}
    assert {e.get("stroke-opacity") for e in g[1]} == {"0.25"}
    assert {e.get("stroke-width") for e in g[1]} == {"4"}
    assert root.find(ns + "rect").get("fill") == "#ffffe6"
    assert root.find(ns + "title").text == "frame 1 <lines>"


def test_variable_width_strokes_split_into_runs_in_stroke_style():
    amp = lambda col, row: 1.0 - 0.6 * col / 127.0  # noqa: E731
    p = ridge_field(128, [(0.0, (64.0, 64.3), amp)], sigma=2.0)
    spec = LayerSpec(kind="ridge", size=6.0, scale_with_height=True, height_scale=1.0)
    layer = trace.LayerStrokes("W", (128, 128), trace.trace_profiles(
        p, min_height=0.05, attributes=lambda idx: trace.brush_attributes(spec, p, idx)))
    root = _svg_tree(svg.document([layer], (128, 128)))
    widths = sorted(float(e.get("stroke-width")) for e in root.iter("{http://www.w3.org/2000/svg}path"))
    assert len(widths) >= 4 and widths[-1] > 1.5 * widths[0]
    outline = _svg_tree(svg.document([layer], (128, 128), style="outline"))
    assert len(list(outline.iter("{http://www.w3.org/2000/svg}path"))) == 1


# ---------------------------------------------------------------------------
# bad input and empty frames


def test_a_frame_without_lines_gives_no_strokes_and_an_empty_valid_svg(tmp_path):
    depth = np.full((40, 60), 3.0, np.float32)          # a flat wall: no contour
    layer = trace.trace_layer(LayerSpec(kind="contour"), FrameInputs(depth=depth))
    assert layer.strokes == [] and layer.size == (60, 40)
    text = svg.document([layer], layer.size)
    root = _svg_tree(text)
    assert root.get("viewBox") == "0 0 60 40"
    assert len(root.findall("{http://www.w3.org/2000/svg}g")) == 1
    assert not list(root.iter("{http://www.w3.org/2000/svg}path"))
    assert svg.document([], (60, 40)).count("<g") == 0
    empty = trace.trace_profiles(lines.extract_profiles(np.zeros((8, 8), np.float32),
                                                        np.zeros((8, 8, 2), np.float32)))
    assert empty == []


def test_bad_input_is_refused_by_name_and_files_are_kept(tmp_path):
    layer = trace.LayerStrokes("A", (10, 10), [])
    with pytest.raises(ValueError, match="10x10 frame, not 20x10"):
        svg.document([layer], (20, 10))
    with pytest.raises(ValueError, match="at least 1x1"):
        svg.document([], (0, 10))
    with pytest.raises(ValueError, match="style"):
        svg.layer_group(layer, style="dashed")
    with pytest.raises(ValueError, match="tolerance"):
        trace.trace_profiles(wavy_profiles(33)[0], settings=trace.TraceSettings(tolerance=-1))
    with pytest.raises(ValueError, match="needs depth|depth pass"):
        trace.trace_layer(LayerSpec(kind="contour"), FrameInputs(luminance=np.zeros((8, 8))))
    f = tmp_path / "mine.svg"
    f.write_text("the user's file")
    with pytest.raises(FileExistsError):
        svg.write(f, svg.document([], (4, 4)))
    assert f.read_text() == "the user's file"
    svg.write(f, svg.document([], (4, 4)), overwrite=True)
    assert f.read_text().startswith("<?xml")
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".tmp-")]


def test_trace_layer_uses_the_raster_layers_profiles():
    """The strokes come from the very profiles the raster layer draws
    (line_layers.profiles_of): a speck the hysteresis drops is not traced."""
    n = 96
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    depth = np.full((n, n), np.inf)
    depth[np.hypot(row - 45.2, col - 44.7) < 25.3] = 5.0   # a disk in front of the sky: a loop
    depth[np.hypot(row - 84.6, col - 84.4) < 4.5] = 5.0    # a small object: a speck
    spec = LayerSpec(kind="contour", size=2.0, min_length=30.0)
    inp = FrameInputs(depth=depth.astype(np.float32))
    layer = trace.trace_layer(spec, inp)
    p = profiles_of(spec, inp)
    assert len(layer.strokes) == 1 and layer.strokes[0].closed
    pts = layer.strokes[0].points
    assert pts[:, 0].min() > 17 and pts[:, 0].max() < 73
    assert not p.valid[80:, 80:].any()
    speckless = LayerSpec(kind="contour", size=2.0, min_length=0.0, strong=0.0)
    assert len(trace.trace_layer(speckless, inp).strokes) >= 2     # the speck is a line now


@pytest.mark.parametrize("background", [np.inf, 9.0])
def test_axis_aligned_silhouette_is_drawn_and_traces_one_closed_path(background):
    """An axis-aligned box against the sky (or a wall): the skeleton lies on the
    boundary between two pixels. profiles_of dropped the whole silhouette as a
    speck (the hysteresis length counts the pixels within 0.5 px of the
    skeleton, and the cubic fit alone puts such a skeleton 0.66 px from both):
    no raster line and no path. It now draws and traces as one closed path
    within 0.2 px of the box, and the 28 px speck of
    test_trace_layer_uses_the_raster_layers_profiles still goes at min_length 30."""
    n = 96
    depth = np.full((n, n), background, np.float32)
    depth[20:70, 15:80] = 5.0
    spec = LayerSpec(kind="contour", size=2.0)            # default min_length (8 px)
    inp = FrameInputs(depth=depth)
    from expressive_addon.core.line_layers import render_layer
    ink = render_layer(spec, inp)[..., 3] > 0.5
    assert ink.sum() > 350                                 # the rim, about 2 x 230 px
    layer = trace.trace_layer(spec, inp)
    assert len(layer.strokes) == 1 and layer.strokes[0].closed
    x, y = layer.strokes[0].points.T
    assert abs(x.min() - 15) < 0.2 and abs(x.max() - 80) < 0.2
    assert abs(y.min() - 20) < 0.2 and abs(y.max() - 70) < 0.2


def test_render_layer_reuses_the_profiles_the_tracing_reads():
    """One profiles_of per layer and frame serves the raster layer and the
    tracing: render_layer(profiles=) draws exactly what it draws alone."""
    from expressive_addon.core.line_layers import render_layer
    n = 64
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    depth = np.where(np.hypot(row - 30.2, col - 31.7) < 20.3, 5.0, np.inf).astype(np.float32)
    spec = LayerSpec(kind="contour", size=2.0)
    inp = FrameInputs(depth=depth)
    p = profiles_of(spec, inp)
    assert np.array_equal(render_layer(spec, inp, profiles=p), render_layer(spec, inp))
    assert len(trace.trace_layer(spec, inp, profiles=p).strokes) == 1


def test_kept_profiles_are_computed_once_for_the_raster_and_the_tracing(monkeypatch):
    """FrameInputs(keep_profiles=True): Render Lines and the render / lines
    commands with --svg draw the layer and trace it from one profiles_of."""
    from expressive_addon.core import line_layers
    n = 64
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    depth = np.where(np.hypot(row - 30.2, col - 31.7) < 20.3, 5.0, np.inf).astype(np.float32)
    spec = LayerSpec(kind="contour", size=2.0)
    calls = []
    real = lines.extract_profiles
    monkeypatch.setattr(lines, "extract_profiles", lambda *a, **k: calls.append(1) or real(*a, **k))
    alone = line_layers.render_layer(spec, FrameInputs(depth=depth))
    assert len(calls) == 1
    inp = FrameInputs(depth=depth, keep_profiles=True)
    rgba = line_layers.render_layer(spec, inp)
    layer = trace.trace_layer(spec, inp)
    assert len(calls) == 2                           # once for both
    assert np.array_equal(rgba, alone) and len(layer.strokes) == 1
    other = LayerSpec(kind="contour", size=2.0, threshold=0.5)   # another definition: its own
    line_layers.render_layer(other, inp)
    assert len(calls) == 3


def test_raster_min_paths_counts_what_a_tracing_needs():
    """The benchmark's lower bound on paths: max(1, ceil(skeleton ends / 2))
    per component, so a line, an L and a ring need 1, a T, a Y and a
    crossing 2, two separate lines 2."""
    n = 100
    row, col = np.mgrid[0:n, 0:n] + 0.5

    def draw(segs, w=1.6):
        m = np.zeros((n, n), bool)
        for (x0, y0), (x1, y1) in segs:
            dx, dy = x1 - x0, y1 - y0
            t = np.clip(((col - x0) * dx + (row - y0) * dy) / (dx * dx + dy * dy), 0, 1)
            m |= np.hypot(col - x0 - t * dx, row - y0 - t * dy) <= w
        return m.astype(np.float32)

    cases = {
        "line": ([((10, 10), (90, 60))], 1, 1),
        "L": ([((10, 20), (90, 20)), ((90, 20), (90, 90))], 1, 1),
        "T": ([((10, 20), (90, 20)), ((50, 20), (50, 90))], 2, 1),
        "Y": ([((10, 50), (50, 50)), ((50, 50), (90, 20)), ((50, 50), (90, 80))], 2, 1),
        "X": ([((10, 10), (90, 90)), ((10, 90), (90, 10))], 2, 1),
        "two": ([((10, 10), (90, 10)), ((10, 50), (90, 50))], 2, 2),
    }
    for name, (segs, bound, comps) in cases.items():
        for w in (1.0, 2.2):
            assert trace.raster_min_paths(draw(segs, w)) == (bound, comps), (name, w)
    ring = (np.abs(np.hypot(row - 50, col - 50) - 30) <= 1.5).astype(np.float32)
    assert trace.raster_min_paths(ring) == (1, 1)
    assert trace.raster_min_paths(np.zeros((8, 8), np.float32)) == (0, 0)


def test_spread_widens_each_stroke_by_its_points_scatter():
    """TraceSettings.spread (default 0: the brush's width exactly): the
    half-width grows by spread x the RMS distance of the stroke's skeleton
    points from the smoothed line, one value per stroke."""
    ang = 0.2
    c, s = np.cos(ang), np.sin(ang)
    p = segment_profiles(128, [((8.3, 30.6), (8.3 + 100 * c, 30.6 + 100 * s))])
    jitter = np.random.default_rng(1).uniform(-0.3, 0.3, p.offset.shape).astype(np.float32)
    p.offset = np.where(p.valid, p.offset + jitter, 0).astype(np.float32)
    plain, = trace.trace_profiles(p, width=2.0)
    assert np.all(plain.width == np.float32(2.0))
    wide, = trace.trace_profiles(p, width=2.0, settings=trace.TraceSettings(spread=1.0))
    assert np.ptp(wide.width) < 1e-5
    assert 2.0 + 2 * 0.1 < wide.width[0] < 2.0 + 2 * 0.2      # the jitter: 0.17 px RMS
