"""The "Expressive Descriptor (Compositor)" group against core.descriptor.compute.

Fields are compared pixel for pixel on analytic normal and depth maps (fed
as images) on both compositor devices, and on a real render whose camera
is rotated (the camera-space transform inside the tree) and on the relief
and wavy demos. Tolerances: the
curvatures within 2e-5 of a range of about 0.07 (float32 rounding of two
different operation orders), the weights within 1e-4; directions agree up
to sign (|dot| > 0.999) where the tensor is anisotropic (k1 - k2 above 10 %
of max |k|: elsewhere the direction is undefined). On Blender 4.5 the
compositor has no edge-replicating Translate, and on both lines a one-pixel border is
left out of the comparison (the compositor and NumPy replicate the edge differently).
"""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from bpy_scenes import add_camera, add_light, add_sphere, reset  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.nodes import node_builder
from expressive_addon.blender.passes_io import passes
from expressive_addon.blender.compositor import groups
from expressive_addon.core import descriptor, multiscale  # noqa: E402

GROUP = "Expressive Descriptor (Compositor)"
FIELDS = ["k1", "k2", "Mean", "Valid", "Silhouette", "Crease", "Conductance",
          "Direction 1.x", "Direction 1.y"]
BORDER = 1


def _sphere_maps(W=48, H=40, r=15.0):
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    X = (xx + 0.5 - W / 2) / r
    Y = -(yy + 0.5 - H / 2) / r
    r2 = X ** 2 + Y ** 2
    hit = r2 < 1
    Z = np.sqrt(np.clip(1 - r2, 0, 1))
    n = np.stack([X, Y, Z], 2) * hit[..., None]
    depth = np.where(hit, 5 - Z, 1e10).astype(np.float32)
    return n.astype(np.float32), depth, hit


def _saddle_maps(W=48, H=40):
    """z = (x^2 - y^2) / 60 on a plane, with a crease-free box edge."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    x = xx + 0.5 - W / 2
    y = -(yy + 0.5 - H / 2)
    zx, zy = x / 30.0, -y / 30.0
    n = np.stack([-zx, -zy, np.ones_like(zx)], 2)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    depth = (100 - (x ** 2 - y ** 2) / 60.0).astype(np.float32)   # no silhouette: |grad log d| < 0.01
    # an island: 3 px of background around it, so the frame's border plays no part
    depth[:3], depth[-3:], depth[:, :3], depth[:, -3:] = 1e10, 1e10, 1e10, 1e10
    return n.astype(np.float32), depth


def _params(N, shape):
    """The group's build parameters for N steps on a frame of ``shape``: the
    multiscale plan on 5.x, the explicit steps on 4.5."""
    return groups.descriptor_params(N, shape=shape)


def _reference(n, depth, **kw):
    """core.descriptor.compute with the diffusion the group runs on this
    Blender line: the same multiscale plan (5.x), or the explicit steps (4.5)."""
    d = np.where((depth > 0) & (depth < 1e9), depth, np.inf)
    if "method" not in kw and "plan" not in kw:
        if groups.pyramid_supported():
            kw["plan"] = multiscale.plan(kw.get("iterations", 0), shape=d.shape)
        else:
            kw["method"] = "explicit"
            kw.pop("time_scale", None)
    ref = descriptor.compute(n, d, **kw)
    return {"k1": ref.k1, "k2": ref.k2, "Mean": ref.mean, "Valid": ref.valid.astype(np.float32),
            "Silhouette": ref.silhouette, "Crease": ref.crease, "Conductance": ref.conductance,
            "Direction 1.x": ref.dir1[..., 0], "Direction 1.y": ref.dir1[..., 1], "_ref": ref}


def _compare(res, ref, border=BORDER):
    s = (slice(border, -border or None),) * 2
    kmax = max(float(np.abs(ref["k1"]).max()), 1e-6)
    for k in ("k1", "k2", "Mean"):
        err = np.abs(res[k] - ref[k])[s].max()
        assert err < 2e-5 + 3e-4 * kmax, (k, err, kmax)
    for k in ("Valid", "Silhouette", "Crease", "Conductance"):
        err = np.abs(res[k] - ref[k])[s].max()
        assert err < 1e-4, (k, err)
    r = ref["_ref"]
    aniso = ((r.k1 - r.k2) > 0.1 * kmax) & r.valid
    inner = np.zeros_like(aniso)
    inner[s] = True
    aniso &= inner
    assert aniso.sum() > 20
    dot = np.abs(res["Direction 1.x"] * r.dir1[..., 0] + res["Direction 1.y"] * r.dir1[..., 1])
    assert dot[aniso].min() > 0.999


@pytest.mark.parametrize("device", ["CPU", "GPU"])
def test_sphere_fields_match_numpy(device):
    n, depth, hit = _sphere_maps()
    N = 6
    res = ce.evaluate(GROUP, {"Normal": n, "Depth": depth}, FIELDS, size=(48, 40), device=device,
                      values={"Iterations": float(N), "Foreshortening": 0.4},
                      params=_params(N, (40, 48)), camera=True)
    ref = _reference(n, depth, iterations=N, foreshortening=0.4)
    _compare(res, ref)
    # the sphere is convex: both curvatures positive inside, zero on background
    inside = ref["_ref"].valid & (ref["Conductance"] > 0.99)
    assert (res["k2"][inside] > 0).all()
    assert np.abs(res["k1"][~hit]).max() < 1e-6


def test_saddle_with_importance_and_crease_matches_numpy():
    n, depth = _saddle_maps()
    # a crease: the right third of the image turns by 60 degrees
    n2 = n.copy()
    n2[:, 32:] = np.array([0.75, 0.0, 0.66], np.float32) / np.linalg.norm([0.75, 0, 0.66])
    imp = np.zeros(depth.shape, np.float32)
    imp[:, :24] = 1.0
    imp[:, 24:] = 0.5
    N = 8
    res = ce.evaluate(GROUP, {"Normal": n2, "Depth": depth, "Importance": imp}, FIELDS, size=(48, 40),
                      values={"Iterations": float(N), "Foreshortening": 1.0},
                      params=_params(N, (40, 48)), camera=True)
    ref = _reference(n2, depth, iterations=N, foreshortening=1.0, importance=imp)
    _compare(res, ref)
    assert ref["Crease"].max() == 1.0 and res["Crease"].max() > 0.999
    # a saddle: k1 > 0 > k2 away from the crease
    left = (slice(8, -8), slice(8, 20))
    assert (res["k1"][left] > 0).all() and (res["k2"][left] < 0).all()


def test_reference_height_rescales_the_steps():
    """A frame half the Reference Height asks for a quarter of Iterations:
    the same features as 100 %, only smaller (issue 10, resolution). On 5.x
    the group's levels are gated to that time, as core.multiscale's
    time_scale; on 4.5 every explicit step is shortened."""
    n, depth, _ = _sphere_maps()
    N = 4 if not groups.pyramid_supported() else 40
    res = ce.evaluate(GROUP, {"Normal": n, "Depth": depth}, FIELDS, size=(48, 40),
                      values={"Iterations": float(N), "Reference Height": 80.0},
                      params=_params(N, (80, 96)), camera=True)
    if groups.pyramid_supported():
        ref = _reference(n, depth, iterations=N, time_scale=0.25,
                         plan=multiscale.plan(N, shape=(80, 96)))
    else:       # 4 x N at twice our height: N steps here
        res = ce.evaluate(GROUP, {"Normal": n, "Depth": depth}, FIELDS, size=(48, 40),
                          values={"Iterations": float(4 * N), "Reference Height": 80.0},
                          params=_params(N, (40, 48)), camera=True)
        ref = _reference(n, depth, iterations=N, method="explicit")
    _compare(res, ref)


@pytest.mark.skipif(not groups.pyramid_supported(), reason="the multiscale groups need 5.x's Scale node")
@pytest.mark.parametrize("device,size", [("CPU", (96, 80)), ("GPU", (96, 80)), ("CPU", (97, 75))])
def test_multiscale_levels_match_numpy(device, size):
    """Two levels and a coarsest one (40 steps): the compositor's pyramid
    computes core.multiscale's numbers on both devices, on even sides and
    on odd ones (where Blender's resampling is translated back)."""
    W, H = size
    n, depth, hit = _sphere_maps(W, H, r=0.4 * H)
    n = n.copy()
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    n[..., 0] += 0.05 * np.sin(xx / 3.0) * hit          # detail for the diffusion to remove
    n /= np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-9)
    n *= hit[..., None]
    N = 40
    pl = multiscale.plan(N, shape=(H, W))
    assert pl.levels == 2
    res = ce.evaluate(GROUP, {"Normal": n, "Depth": depth}, FIELDS, size=(W, H), device=device,
                      values={"Iterations": float(N), "Foreshortening": 0.4},
                      params=_params(N, (H, W)), camera=True)
    ref = _reference(n, depth, iterations=N, foreshortening=0.4)
    _compare(res, ref)
    # and it diffused: far from the explicit 0-step field
    raw = _reference(n, depth, iterations=0, foreshortening=0.4, method="explicit")
    assert np.abs(raw["k1"] - ref["k1"])[hit].max() > 0.02


def _count_nodes(tree, seen=None):
    total = 0
    for node in tree.nodes:
        total += 1
        if getattr(node, "node_tree", None) is not None:
            total += _count_nodes(node.node_tree)
    return total


@pytest.mark.skipif(not groups.pyramid_supported(), reason="the multiscale groups need 5.x's Scale node")
def test_node_count_stays_flat_as_the_scale_grows():
    """The evaluated nodes of the descriptor at 0.25 % to 3 % of an 8K frame's
    height: bounded, growing with log(scale) only, where the explicit group
    grew with (scale x height)^2."""
    from expressive_addon.blender.nodes import node_builder
    counts = []
    for scale in (0.0025, 0.01, 0.03):
        H, W = 4320, 7680
        N = descriptor.iterations_for_scale(scale, H)
        tree = node_builder.ensure_group(GROUP, params=_params(N, (H, W)))
        counts.append((N, node_builder.evaluated_nodes(tree)))
    assert counts[-1][0] > 30000
    assert all(c < 1500 for _, c in counts), counts
    assert counts[-1][1] < 2 * counts[0][1], counts


def _rendered_parity(sc, N=5, foreshortening=0.4, size=(48, 36)):
    """Render Layers Normal (world space) and Depth into the group, against the
    NumPy descriptor of the passes the Python path reads from the same render."""
    W, H = size
    sc.render.engine = 'CYCLES'
    sc.cycles.samples = 1
    sc.cycles.filter_width = 0.01
    sc.render.resolution_x, sc.render.resolution_y = W, H
    sc.render.resolution_percentage = 100
    ref_passes = passes.render_passes(sc, samples=1)
    ref = _reference(ref_passes.normal, np.where(np.isfinite(ref_passes.depth), ref_passes.depth, 1e10),
                     iterations=N, foreshortening=foreshortening)
    vl = sc.view_layers[0]
    vl.use_pass_normal = True
    vl.use_pass_z = True
    ce.exr_output(sc)
    tree, out, _ = compat.ensure_compositor_tree(sc)
    rl = next(nd for nd in tree.nodes if nd.bl_idname == 'CompositorNodeRLayers')
    node = tree.nodes.new('CompositorNodeGroup')
    node.node_tree = node_builder.ensure_group(GROUP, params=_params(N, (H, W)))
    tree.links.new(rl.outputs["Normal"], node.inputs["Normal"])
    tree.links.new(rl.outputs["Depth"], node.inputs["Depth"])
    node.inputs["Iterations"].default_value = N
    node.inputs["Foreshortening"].default_value = foreshortening
    sep = tree.nodes.new('ShaderNodeSeparateXYZ')
    tree.links.new(node.outputs["Direction 1"], sep.inputs[0])
    src = [node.outputs[k] for k in FIELDS[:7]] + [sep.outputs[0], sep.outputs[1]]
    planes = ce.render_channels(sc, tree, out.inputs[0], src)
    res = dict(zip(FIELDS, planes))
    _compare(res, ref)
    return ref


def test_rendered_sphere_rotated_camera_matches_numpy():
    """The camera transform inside the tree (5.x: Active Camera; 4.5: drivers)
    gives the camera-space normals that the NumPy path reads from its passes."""
    sc = reset()
    add_camera(sc, 'ORTHO', location=(5, 0, 0), rotation=(math.pi / 2, 0, math.pi / 2))
    add_sphere(sc)
    add_light(sc)
    ref = _rendered_parity(sc)
    assert ref["_ref"].valid.sum() > 300


@pytest.mark.parametrize("demo", ["relief", "wavy"])
def test_rendered_demo_scenes_match_numpy(demo):
    """The relief and wavy demos (perspective cameras, a tablet with engraved
    letters, a wavy height field), small: the same fields as NumPy."""
    from demo_blend import build_demos
    sc = reset()
    getattr(build_demos, "build_" + demo)(sc)
    ref = _rendered_parity(sc, N=6, size=(64, 48))
    assert ref["_ref"].valid.sum() > 1000
    assert np.abs(ref["k1"]).max() > 0.02          # curved detail to compare


def test_importance_from_depth_group_matches_numpy():
    from expressive_addon.core import importance
    n, depth, hit = _sphere_maps()
    res = ce.evaluate("Expressive Importance From Depth (Compositor)", {"Depth": depth}, ["Importance"],
                      size=(48, 40), values={"Focus Distance": 4.5, "Falloff": 0.4})
    ref = importance.from_depth(np.where(hit, depth, np.inf), 4.5, 0.4)
    assert ref.max() == 1.0 and ref[hit].min() < 0.2
    assert np.abs(res["Importance"] - ref).max() < 1e-5
