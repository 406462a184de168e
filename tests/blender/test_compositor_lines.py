"""The "Expressive Lines (Compositor)" group against the Python lines core.

For every line kind (and two of them on the GPU device too, the code the
viewport compositor runs), the group's profiles (offset, height, curvature,
validity) on small analytic frames are compared with ``lines.features``,
``lines.singularity`` and ``lines.extract_profiles`` on the same inputs,
and its ink layer with ``core.line_gather.ink`` of the NumPy profiles (the
gather forms of hysteresis and brush stamping).
Tolerances: the same pixels have a profile (at most 0.5 % of them differ,
where a cubic's maximum sits on the sampled range's edge), skeleton
positions within 0.05 px (99 % within 0.01 px; the issue asks 0.5 px:
float32 rounding grows where a cubic's maximum is ill-conditioned),
heights within 1e-3 of their range (99 % within 1e-4), curvatures within
1e-2 (99 % within 1e-3), ink alpha within 1e-2 (it follows the offsets) on
all but 0.5 % of the pixels (a skeleton on a pixel boundary picks the other
pixel). A two-pixel frame border is left out
(the compositor and NumPy treat the edge differently). Blender 5.x only:
4.5's compositor has no bilinear displacement, and the group refuses to
build there with a message that says so.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.compositor import groups
from expressive_addon.blender.nodes import node_builder
from expressive_addon.core import brushes, descriptor, line_gather, line_layers, line_metrics, lines  # noqa: E402

W, H = 64, 48
B = (slice(2, -2),) * 2


def _scene_maps():
    """A sphere in front of a wavy plane: silhouettes, creases of shading,
    ridges and valleys, and a luminance pattern."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    # wavy plane z = 0.6 sin(x / 5) cos(y / 7) at depth 20
    x, y = xx + 0.5 - W / 2, -(yy + 0.5 - H / 2)
    zx = 0.6 / 5 * np.cos(x / 5) * np.cos(y / 7)
    zy = -0.6 / 7 * np.sin(x / 5) * np.sin(y / 7)
    n = np.stack([-zx, -zy, np.ones_like(zx)], 2)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    depth = 200 - 0.6 * np.sin(x / 5) * np.cos(y / 7)
    # a sphere of radius 12 px in front, at the left
    X, Y = (x + 12) / 12.0, (y - 2) / 12.0
    r2 = X ** 2 + Y ** 2
    hit = r2 < 1
    Z = np.sqrt(np.clip(1 - r2, 0, 1))
    n[hit] = np.stack([X, Y, Z], 2)[hit]
    depth = np.where(hit, 100 - 12 * Z, depth).astype(np.float32)
    depth[:, -6:] = 1e10                      # background on the right
    n[:, -6:] = 0
    lum = (0.5 + 0.4 * np.sign(np.sin(xx / 6.0 + yy / 9.0))).astype(np.float32)
    img = np.stack([lum, lum, lum, np.ones_like(lum)], 2)
    return n.astype(np.float32), depth, img


def _reference(kind, n, depth, img, iterations, samples):
    dinf = np.where((depth > 0) & (depth < 1e9), depth, np.inf)
    desc = descriptor.compute(n, dinf, iterations=4, foreshortening=0.4)
    if kind == "contour":      # strength relative to the scene's size, as the layers use it
        h, th = lines.features(kind, depth=dinf, iterations=iterations)
        h = h / np.float32(line_layers.contour_depth_scale(dinf))
    elif kind == "surface_edge":
        h, th = lines.features(kind, normal=n, depth=dinf, iterations=iterations)
    elif kind == "luminance_edge":     # the render's display-encoded luminance, as the stage reads it
        h, th = lines.features(kind, luminance=lines.display_luminance(img),
                               iterations=iterations)
    else:
        h, th = lines.features(kind, descriptor=desc, iterations=iterations)
    gam = lines.singularity(th, depth=dinf)
    return desc, lines.extract_profiles(h, th, gam, samples=samples)


@pytest.mark.skipif(compat.IS_5, reason="the 4.5 refusal")
def test_lines_group_refuses_4_5_clearly():
    with pytest.raises(RuntimeError, match="5.x"):
        groups.ensure_lines_group("contour")


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
@pytest.mark.parametrize("kind,iterations,device", [
    ("contour", 0, 'CPU'), ("contour", 3, 'CPU'), ("surface_edge", 2, 'CPU'),
    ("luminance_edge", 2, 'CPU'), ("ridge", 0, 'CPU'), ("valley", 0, 'CPU'), ("inflection", 2, 'CPU'),
    ("contour", 3, 'GPU'), ("ridge", 0, 'GPU'),      # 'GPU': what the viewport compositor runs
    ("contour", 40, 'CPU'), ("surface_edge", 40, 'GPU')])   # the multiscale levels (core.multiscale)
def test_profiles_and_ink_match_numpy(kind, iterations, device):
    n, depth, img = _scene_maps()
    k = 4
    desc, p = _reference(kind, n, depth, img, iterations, k)
    inputs = {"Normal": n, "Depth": depth, "Image": img, "k1": desc.k1, "k2": desc.k2,
              "Direction 1": np.dstack([desc.dir1, np.zeros((H, W), np.float32)]),
              "Mean": desc.mean, "Conductance": desc.conductance, "Silhouette": desc.silhouette,
              "Valid": desc.valid.astype(np.float32)}
    outs = ["Offset", "Height", "Curvature", "Profile Valid"]
    res = ce.evaluate(groups.LINES, inputs, outs, size=(W, H), camera=True, device=device,
                      params=groups.lines_params(kind, k, iterations, shape=(H, W)),
                      values={"Iterations": float(iterations), "Size": 2.5})
    pv = res["Profile Valid"] > 0.5
    both = pv & p.valid
    differ = (pv != p.valid)[B]
    assert p.valid[B].sum() > 50, kind
    assert differ.sum() <= max(2, 0.005 * differ.size), (kind, differ.sum())
    inner = np.zeros_like(both)
    inner[B] = True
    both &= inner
    doff = np.abs(res["Offset"] - p.offset)[both]
    hr = max(float(np.abs(p.height).max()), 1e-6)
    dh = np.abs(res["Height"] - p.height)[both] / hr
    cr = max(float(np.abs(p.curvature).max()), 1e-6)
    dc = np.abs(res["Curvature"] - p.curvature)[both] / cr
    assert doff.max() < 0.05 and np.percentile(doff, 99) < 1e-2
    assert dh.max() < 1e-3 and np.percentile(dh, 99) < 1e-4
    assert dc.max() < 1e-2 and np.percentile(dc, 99) < 1e-3


def _mostly_within(err, tol=1e-2, share=0.005, border=2):
    e = err[(slice(border, -border),) * 2]
    return e.max() <= 1.0 and (e > tol).mean() <= share


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
@pytest.mark.parametrize("device", ['CPU', 'GPU'])     # 'GPU': what the viewport compositor runs
def test_ink_layer_is_gathered_ink_and_lays_over_the_image(device):
    n, depth, img = _scene_maps()
    desc, p = _reference("contour", n, depth, img, 0, 4)
    res = ce.evaluate(groups.LINES, {"Depth": depth, "Image": img, "Silhouette": desc.silhouette}, ["Layer.A", "Layer.R", "Image.G"],
                      size=(W, H), camera=True, device=device, params=groups.lines_params("contour", 4, 0),
                      values={"Size": 2.5, "Threshold": 0.0005, "Colour": [1.0, 0.0, 0.0, 1.0],
                              "Opacity": 0.8, "Minimum Length": 8.0, "Reference Height": float(H)})
    ref, _seed = line_gather.ink(p, 2.5, threshold=0.0005, opacity=0.8, min_length=8.0)
    assert ref.max() > 0.75 and (ref > 0.5).sum() > 100
    assert _mostly_within(np.abs(res["Layer.A"] - ref))
    assert _mostly_within(np.abs(res["Layer.R"] - ref))          # premultiplied red ink
    # green over the image: image * (1 - alpha) + 0
    assert _mostly_within(np.abs(res["Image.G"] - img[..., 1] * (1 - ref)))
    # every pixel the NumPy renderer inks from the kept profiles is within a pixel of the
    # compositor's ink (which also draws where the splat ink breaks, between pixels at silhouettes)
    import dataclasses
    keep = line_gather.kept(p, 0.0005, 0.0, 8.0)
    splat = brushes.render(dataclasses.replace(p, valid=p.valid & keep), "ink", size=2.5,
                           ink_width=1.0, min_height=0.0005)[..., 3]
    a, b = ref > 0.5, splat > 0.5
    near = line_metrics.dilate(a, 1)
    assert b.sum() > 100 and (near & b).sum() / b.sum() > 0.98


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
def test_ramp_colour_follows_the_profile_height():
    """Ramp colours as brushes.render: Low to High over the profile height."""
    n, depth, img = _scene_maps()
    desc, p = _reference("contour", n, depth, img, 0, 4)
    lo, hi = 0.002, 0.02
    low, high = np.array([1.0, 0.5, 0.0]), np.array([0.0, 0.2, 1.0])
    res = ce.evaluate(groups.LINES, {"Depth": depth, "Image": img, "Silhouette": desc.silhouette},
                      ["Layer.R", "Layer.B", "Layer.A"], size=(W, H), camera=True,
                      params=groups.lines_params("contour", 4, 0, "ramp"),
                      values={"Size": 2.5, "Ramp Low Colour": list(low) + [1.0],
                              "Ramp High Colour": list(high) + [1.0], "Ramp Low": lo, "Ramp High": hi,
                              "Minimum Length": 8.0, "Reference Height": float(H)})
    alpha, seed = line_gather.ink(p, 2.5, min_length=8.0)
    t = np.clip((seed[2] - lo) / (hi - lo), 0, 1)     # the height of the nearest skeleton's line
    for ch, key in ((0, "Layer.R"), (2, "Layer.B")):
        ref = (low[ch] + (high[ch] - low[ch]) * t) * alpha
        assert _mostly_within(np.abs(res[key] - ref))
    drawn = alpha > 0.5
    assert (t[drawn] < 0.3).any() and (t[drawn] > 0.7).any()     # both ends of the ramp show


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
def test_airbrush_ramp_colour_is_its_skeleton_height():
    """An airbrush's pixels without a profile of their own (its spread from
    the nearest skeleton point) take the ramp colour of the height at that
    skeleton point, not the Low colour of an empty profile."""
    n, depth, img = _scene_maps()
    desc, p = _reference("contour", n, depth, img, 0, 4)
    lo, hi = 0.002, 0.02
    res = ce.evaluate(groups.LINES, {"Depth": depth, "Image": img, "Silhouette": desc.silhouette},
                      ["Layer.R", "Layer.B", "Layer.A"], size=(W, H), camera=True,
                      params=groups.lines_params("contour", 4, 0, "ramp", "airbrush", size=4.0),
                      values={"Size": 4.0, "Ramp Low Colour": [1.0, 0.0, 0.0, 1.0],
                              "Ramp High Colour": [0.0, 0.0, 1.0, 1.0], "Ramp Low": lo, "Ramp High": hi,
                              "Sigma Scale": 0.3, "Minimum Length": 8.0, "Reference Height": float(H)})
    a = res["Layer.A"]
    fringe = (a > 0.1) & ~p.valid
    fringe[:3] = fringe[-3:] = False
    fringe[:, :3] = fringe[:, -3:] = False
    assert fringe.sum() > 20
    t = res["Layer.B"][fringe] / a[fringe]          # 0: the Low colour, 1: the High
    assert (t > 0.5).mean() > 0.2


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
@pytest.mark.parametrize("mode", ["pencil", "airbrush"])
def test_pencil_and_airbrush_are_gathered(mode):
    """Pencil weights as line_gather.pencil (eq. 8.1's cross-section weight at
    the distance to the nearest kept skeleton point, with that line's
    height), airbrush weights as line_gather.airbrush (the same, with the
    seed carrying its profile's width). Both are close to the splatting
    renderer (mean difference under 0.2 where either draws); the airbrush
    nearer than the own-profile gather it replaces, which was cut where the
    profiles end."""
    n, depth, img = _scene_maps()
    desc, p = _reference("ridge", n, depth, img, 0, 4)
    hs = float(np.percentile(p.height[p.valid], 90))
    width = 2 * line_gather.pencil_reach(3.0, 1.2) if mode == "pencil" else 3.0
    res = ce.evaluate(groups.LINES, {"Depth": depth, "Image": img, "Silhouette": desc.silhouette,
                                     "k1": desc.k1, "Direction 1": np.dstack([desc.dir1, np.zeros((H, W), np.float32)]),
                                     "Valid": desc.valid.astype(np.float32)},
                      ["Layer.A"], size=(W, H), camera=True,
                      params=groups.lines_params("ridge", 4, 0, "fixed", mode, size=width),
                      values={"Size": 3.0, "Height Scale": hs, "Softness": 1.2, "Sigma Scale": 0.15,
                              "Minimum Length": 8.0, "Reference Height": float(H)})
    kw = dict(height_scale=hs, pencil_sigma=1.2, sigma_scale=0.15)
    keep = line_gather.kept(p, 0.0, 0.0, 8.0)
    if mode == "pencil":
        ref, _seed = line_gather.pencil(p, 3.0, min_length=8.0, height_scale=hs, pencil_sigma=1.2)
    else:
        ref, _seed = line_gather.airbrush(p, 3.0, min_length=8.0, sigma_scale=0.15)
        own = brushes.profile_gathered(p, mode, 3.0, **kw) * keep      # the old, own-profile form
    assert ref.max() > 0.5
    # the frame's edge differs (see the module doc); a pencil line spreads that difference
    # as far as it reaches (4 px), so its border is that much wider; and where two seeds are
    # about as near, float rounding may pick the other line, whose height sets the weight
    border = 2 + int(np.ceil(line_gather.pencil_reach(3.0, 1.2) if mode == "pencil" else 2.0))
    assert _mostly_within(np.abs(res["Layer.A"] - ref), share=0.01, border=border)
    import dataclasses
    splat = brushes.render(dataclasses.replace(p, valid=p.valid & keep), mode, size=3.0, **kw)[..., 3]
    on = (ref > 0.3) | (splat > 0.3)
    assert np.abs(ref - splat)[on].mean() < 0.2
    if mode == "airbrush":      # from the nearest skeleton point, nearer the splat than the own profile
        on_own = (own > 0.3) | (splat > 0.3)
        print("airbrush vs splat: spread %.3f, own profile %.3f" % (
            np.abs(ref - splat)[on].mean(), np.abs(own - splat)[on_own].mean()))
        assert np.abs(ref - splat)[on].mean() < np.abs(own - splat)[on_own].mean()


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
def test_interruptions_and_paper_follow_the_surface():
    """Amount 0 leaves the layer as it is, and interruptions break lines: some
    line pixels lose most of their ink, others keep it, none gains any. (The
    noise is read at the skeleton point's surface position, by construction.)"""
    n, depth, img = _scene_maps()
    desc, p = _reference("contour", n, depth, img, 0, 4)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    pos = np.dstack([xx * 0.05, -yy * 0.05, depth * 0.01]).astype(np.float32)   # a surface position
    base = {"Depth": depth, "Image": img, "Silhouette": desc.silhouette, "Position": pos}
    vals = {"Size": 2.5, "Noise Scale": 0.3}
    plain = ce.evaluate(groups.LINES, base, ["Layer.A"], size=(W, H), camera=True,
                        params=groups.lines_params("contour", 4, 0), values=vals)["Layer.A"]
    zero = ce.evaluate(groups.LINES, base, ["Layer.A"], size=(W, H), camera=True,
                       params=groups.lines_params("contour", 4, 0),
                       values=dict(vals, Interruptions=0.0, Paper=0.0))["Layer.A"]
    broken = ce.evaluate(groups.LINES, base, ["Layer.A"], size=(W, H), camera=True,
                         params=groups.lines_params("contour", 4, 0),
                         values=dict(vals, Interruptions=1.0))["Layer.A"]
    assert np.array_equal(plain, zero)
    ink = plain > 0.5
    ratio = broken[ink] / plain[ink]
    assert (ratio < 0.4).mean() > 0.1 and (ratio > 0.6).mean() > 0.1
    assert np.all(broken <= plain + 1e-6)


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
def test_luminance_is_display_encoded_as_the_python_stage_reads_it():
    """The group's luminance edges are those of lines.display_luminance (the
    sRGB-encoded channels' mean), not of the scene-linear mean: a step from
    0.02 to 0.2 in linear light (0.15 to 0.48 encoded) has the encoded
    height. Before, the group read the linear values (a third of that height
    here; on the scan demo the Watercolour Wash layer drew 0.09 of the Python
    stage's pixels, issue 19)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    lin = np.where(xx < W // 2, 0.02, 0.2).astype(np.float32)
    img = np.dstack([lin, lin * 0.5, lin, np.ones_like(lin)])
    depth = np.full((H, W), 10.0, np.float32)
    res = ce.evaluate(groups.LINES, {"Depth": depth, "Image": img}, ["Height", "Profile Valid"],
                      size=(W, H), camera=True, params=groups.lines_params("luminance_edge", 4, 0),
                      values={"Iterations": 0.0})
    h, th = lines.features("luminance_edge", luminance=lines.display_luminance(img))
    p = lines.extract_profiles(h, th, lines.singularity(th), samples=4)
    both = (res["Profile Valid"] > 0.5) & p.valid
    assert both[B].sum() >= 2 * (H - 4)          # the two pixels either side of the step
    assert np.abs(res["Height"] - p.height)[both].max() < 1e-3 * p.height.max()
    hl, _ = lines.features("luminance_edge", luminance=img[..., :3])
    assert hl.max() < 0.5 * h.max()            # the linear reading: the old, weaker edge


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
def test_paper_scales_the_pencil_sum_before_it_saturates():
    """As in the Python stage (brushes.render: interruptions scale each
    brush's weight, paper the summed image, before the tone map), the
    group's paper and interruptions scale the pencil's sum before min(1, .):
    the core of a strong line, whose sum is many times 1, stays opaque under
    paper grain; a weak line's fringe is scaled. Before, they scaled the
    clipped alpha, so a saturated line was greyed by the grain (the scan
    demo's Pencil sketch layers drew fewer opaque pixels than the Python
    stage, issue 19)."""
    n, depth, img = _scene_maps()
    desc, p = _reference("ridge", n, depth, img, 0, 4)
    hs = float(np.percentile(p.height[p.valid], 5))         # a strong line: sums far over 1
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    pos = np.dstack([xx * 0.05, -yy * 0.05, depth * 0.01]).astype(np.float32)
    base = {"Depth": depth, "Image": img, "Silhouette": desc.silhouette, "Position": pos,
            "k1": desc.k1, "Direction 1": np.dstack([desc.dir1, np.zeros((H, W), np.float32)]),
            "Valid": desc.valid.astype(np.float32)}
    vals = {"Size": 3.0, "Height Scale": hs, "Softness": 1.0, "Minimum Length": 0.0,
            "Noise Scale": 0.3, "Reference Height": float(H)}
    params = groups.lines_params("ridge", 4, 0, "fixed", "pencil", size=2 * line_gather.pencil_reach(3.0, 1.0),
                                 min_length=0.0)
    plain = ce.evaluate(groups.LINES, base, ["Layer.A"], size=(W, H), camera=True, params=params,
                        values=vals)["Layer.A"]
    paper = ce.evaluate(groups.LINES, base, ["Layer.A"], size=(W, H), camera=True, params=params,
                        values=dict(vals, Paper=0.5))["Layer.A"]
    core = plain[B] > 0.999
    assert core.sum() > 20
    assert (paper[B][core] > 0.999).mean() > 0.9
    assert np.all(paper <= plain + 1e-6)
    assert (paper[B][(plain[B] > 0.05) & (plain[B] < 0.3)] < plain[B][(plain[B] > 0.05) & (plain[B] < 0.3)] - 1e-3).any()
    # the Python stage does the same on these profiles
    splat = brushes.render(p, "pencil", size=3.0, height_scale=hs, pencil_sigma=1.0)[..., 3]
    grain = brushes.render(p, "pencil", size=3.0, height_scale=hs, pencil_sigma=1.0, paper=0.5,
                           anchor=pos, noise_scale=0.3)[..., 3]
    sat = splat[B] > 0.999
    assert sat.sum() > 20 and (grain[B][sat] > 0.999).mean() > 0.9


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
def test_noisy_sphere_contour_is_one_clean_line_through_the_group():
    """The scan-like failure of issue 19 through the group itself: a sphere with
    bumpy depth against the sky, the default contour layer's values, gives one
    line across the silhouette (double_lines <= 2 %), no fragment and the whole
    outline; the per-pixel ink of the group before (brushes.profile_ink of the
    same profiles) doubled 70 % of it."""
    from noisy_scenes import contour_profiles, noisy_sphere
    depth = noisy_sphere()
    Hs, Ws = depth.shape
    spec = line_layers.LayerSpec(kind="contour", size=4.0)
    ref_h = spec.reference_height
    thr, strong = spec.threshold * ref_h, max(spec.strong, spec.threshold) * ref_h
    res = ce.evaluate(groups.LINES, {"Depth": np.where(np.isfinite(depth), depth, 1e10)}, ["Layer.A"],
                      size=(Ws, Hs), params=groups.lines_params("contour", 4, 0, shape=(Hs, Ws),
                                                                min_length=spec.min_length, size=4.0),
                      values={"Size": 4.0, "Threshold": thr, "Strong": strong,
                              "Minimum Length": spec.min_length, "Reference Height": float(Hs)})
    alpha = res["Layer.A"]
    assert line_metrics.silhouette_coverage(alpha, depth) > 0.95
    assert line_metrics.fragments(alpha).count == 0
    assert line_metrics.double_lines(alpha, depth) <= 0.02
    old = brushes.profile_ink(contour_profiles(depth), 4.0, threshold=thr)
    assert line_metrics.double_lines(old, depth) > 0.5


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
def test_line_layer_node_budget():
    """What a layer costs the compositor (issue 18): a spreading pass reads its
    four neighbours once each and scores each seed once (45 nodes; it took 88),
    a layer without paper or interruptions has no noise, and a whole 1080p
    layer, pencil ridges with five spreading passes included, stays under
    1,300 evaluated nodes (1,500 to 1,650 before)."""
    for kind, mode, size, min_length, noise in (("contour", "ink", 3.0, 8, False),
                                                 ("ridge", "pencil", 6.0, 20, True),
                                                 ("surface_edge", "ink", 2.0, 8, False)):
        steps = 50 if kind == "surface_edge" else 0
        params = groups.lines_params(kind, 4, steps, "fixed", mode, (1080, 1920), min_length=min_length,
                                     size=size, noise=noise)
        tree = groups.lines_group(params)
        passes = [n.node_tree for n in tree.nodes
                  if getattr(n, "node_tree", None) is not None and "Ink Spread" in n.node_tree.name]
        assert len(passes) == params["spread_passes"] > 0
        for g in passes:
            assert sum(n.bl_idname == 'CompositorNodeTranslate' for n in g.nodes) == 4
            assert node_builder.evaluated_nodes(g) <= 45
        noises = sum(n.bl_idname == 'ShaderNodeTexNoise' for n in tree.nodes)
        assert noises == (2 if noise else 0)
        assert node_builder.evaluated_nodes(tree) < 1300, (kind, node_builder.evaluated_nodes(tree))


@pytest.mark.skipif(not compat.IS_5, reason="Blender 5.x compositor")
def test_curvature_heights_are_per_pixel_at_100_percent():
    """Ridge heights are curvatures per pixel of the frame at 100 %, as the
    Python stage measures them (FrameInputs.pixel_scale): a 50 % preview of
    the group's Reference Height halves the frame's per-pixel curvature back,
    a 200 % render (Reference Ratio 2) doubles it, so the same lines pass the
    same threshold at every percentage (issue 18, item 5)."""
    n, depth, img = _scene_maps()
    desc, p = _reference("ridge", n, depth, img, 0, 4)
    inputs = {"Normal": n, "Depth": depth, "Image": img, "k1": desc.k1, "k2": desc.k2,
              "Direction 1": np.dstack([desc.dir1, np.zeros((H, W), np.float32)]),
              "Mean": desc.mean, "Conductance": desc.conductance, "Silhouette": desc.silhouette,
              "Valid": desc.valid.astype(np.float32)}
    for ref_h, ratio, factor in ((0.0, 1.0, 1.0), (2.0 * H, 1.0, 0.5), (float(H), 2.0, 2.0)):
        res = ce.evaluate(groups.LINES, inputs, ["Height", "Profile Valid"], size=(W, H), camera=True,
                          params=groups.lines_params("ridge", 4, 0, shape=(H, W)),
                          values={"Reference Height": ref_h, "Reference Ratio": ratio})
        both = (res["Profile Valid"] > 0.5) & p.valid
        inner = np.zeros_like(both)
        inner[B] = True
        both &= inner
        assert both.sum() > 50
        hr = float(np.abs(p.height).max())
        assert np.abs(res["Height"] - factor * p.height)[both].max() < 1e-3 * hr, factor
