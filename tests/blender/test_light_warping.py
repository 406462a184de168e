"""Light Warping in Cycles OSL (node_groups/osl/expressive_light_warping.osl and the
"Expressive Light Warping" group) against the NumPy reference core.warping."""

import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.nodes import node_builder
from expressive_addon.blender.shading import osl_support
from expressive_addon.blender.passes_io import passes
from expressive_addon.core import warping  # noqa: E402

from bpy_scenes import emission_probe, raw_output  # noqa: E402

GROUP = "Expressive Light Warping"
OSL = os.path.join(node_builder.DEFINITIONS_DIR, "osl", "expressive_light_warping.osl")
SETTINGS = descriptor_frames.DescriptorSettings(foreshortening=1.0, iterations=2, units='WORLD')
N_SAMPLES = 32
SIZE = (48, 36)


def test_osl_source_compiles_and_every_parameter_has_metadata():
    code, params = osl_support.compile_file(OSL)
    assert code.startswith("OpenShadingLanguage")
    by_name = {p.name: p for p in params}
    for name in ("k1", "k2", "Direction", "Alpha", "Gamma", "Samples", "Occlusion",
                 "Emission", "Radiance", "AO", "GradientSky", "Available"):
        assert name in by_name, name
    assert by_name["Emission"].isclosure and by_name["Emission"].isoutput
    for p in params:
        meta = {m.name: m.value for m in p.metadata}
        assert meta.get("help"), "%s has no help" % p.name
        numeric = p.type.basetype in (p.type.basetype.INT, p.type.basetype.FLOAT)
        if not p.isoutput and numeric:
            assert "min" in meta and "max" in meta, "%s has no min/max" % p.name
    samples = {m.name: m.value for m in by_name["Samples"].metadata}
    assert (samples["min"], samples["max"]) == (16, 256)


def test_group_wraps_an_internal_compiled_script():
    tree = node_builder.ensure_group(GROUP)
    with open(os.path.join(node_builder.DEFINITIONS_DIR, "expressive_light_warping.json")) as fh:
        defn = json.load(fh)
    style = defn["style"]
    assert style["id"] == "LIGHT_WARPING" and style["engines"] == ["CYCLES"] and style["description"]
    node = tree.nodes["warp"]
    assert node.bl_idname == 'ShaderNodeScript' and node.mode == 'INTERNAL'
    assert node.bytecode.startswith("OpenShadingLanguage") and node.bytecode_hash
    assert node.script.as_string().strip() == osl_support.expected_source(OSL).strip()
    assert node.script.as_string().startswith(compat.osl_prelude())
    assert osl_support.script_is_current(node, OSL) and not osl_support.stale_problems()
    # A script compiled by the other Blender line (other prelude) is reported, then refreshed.
    node.script.from_string(osl_support.expected_source(OSL).replace(
        "EXPRESSIVE_TEXTURE_T_UP %d" % compat.OSL_TEXTURE_T_UP,
        "EXPRESSIVE_TEXTURE_T_UP %d" % (1 - compat.OSL_TEXTURE_T_UP), 1))
    assert "another Blender version" in osl_support.stale_problems()[0]
    assert osl_support.refresh_light_warping(tree) and not osl_support.stale_problems()
    assert {"k1", "k2", "Direction", "Alpha"} <= {s.identifier for s in node.inputs}
    # A rebuild (version upgrade) keeps the environment file set on the group.
    osl_support.set_environment("/nowhere/sky.exr", tree)
    tree[node_builder.VERSION_KEY] = 0
    tree = node_builder.ensure_group(GROUP)
    assert tree.nodes["warp"].inputs["Environment"].default_value == "/nowhere/sky.exr"
    osl_support.set_environment("", tree)
    assert osl_support.environment(tree) == ""


# --------------------------------------------------------------------------
# Renders against NumPy

def osl_scene(sphere_scene, projection='ORTHO'):
    scene = sphere_scene(projection, 'CYCLES', size=SIZE)
    scene.cycles.device = 'CPU'
    scene.cycles.shading_system = True
    raw_output(scene)
    return scene


def descriptor_of(scene):
    p = passes.render_passes(scene, samples=1)
    desc = descriptor_frames.compute(p, SETTINGS)
    descriptor_frames.store_images(desc)
    return p, desc


def world_to_camera(p, d_world):
    rot = np.asarray(p.camera.matrix_world, np.float64)[:3, :3]
    return (np.asarray(d_world, np.float64) @ rot).astype(np.float32)   # rot^T d, row-wise


def sky(d, zenith, horizon, ground):
    """The shader's gradient sky at world directions d (N, 3)."""
    z = d[:, 2:3]
    zen, hor, gnd = (np.asarray(c[:3], np.float32) for c in (zenith, horizon, ground))
    return np.where(z >= 0, hor + (zen - hor) * z, hor + (gnd - hor) * (-z)).astype(np.float32)


def render_output(scene, sphere, output, inputs, name):
    emission_probe(sphere, node_builder.ensure_group(GROUP), output, inputs, name=name)
    return passes.render_passes(scene, samples=1).beauty


def view_directions(p):
    """Camera-space unit vectors toward the camera, per pixel (H, W, 3)."""
    if p.camera.projection == 'ORTHO':
        return np.array([0.0, 0.0, 1.0], np.float32)
    w_full, h_full = p.camera.full_size
    x0, y0, w, h = p.camera.region
    pm = p.camera.projection_matrix
    X, Y = np.meshgrid(((np.arange(x0, x0 + w) + 0.5) / w_full * 2 - 1) / pm[0, 0],
                       (1 - (np.arange(y0, y0 + h) + 0.5) / h_full * 2) / pm[1, 1])
    d = np.dstack([-X, -Y, np.ones_like(X)])
    return (d / np.linalg.norm(d, axis=2, keepdims=True)).astype(np.float32)


def reference(p, desc, inputs, radiance_world):
    """core.warping.light_warping_shade for the group inputs, per colour channel of Diffuse."""
    dirs = world_to_camera(p, warping.fibonacci_sphere(inputs["Samples"]))
    e = view_directions(p)
    rd = inputs.get("Diffuse", (0.8, 0.8, 0.8, 1.0))
    out = np.zeros(p.shape + (3,), np.float32)
    for c in range(3):
        out[..., c] = warping.light_warping_shade(
            p.normal, e, desc.dir1, desc.k1, desc.k2, dirs, radiance_world[:, c],
            inputs["Warping"], rd=rd[c], rs=inputs.get("Specular", 0.04),
            nu=inputs.get("Shininess U", 20.0), nv=inputs.get("Shininess V", 20.0),
            gamma=inputs.get("Cartoon Contrast", 0.0))
    return out


def compare(got, want, mask):
    """(median, max) of |got - want| / max(want), over the masked pixels."""
    scale = float(np.max(want[mask]))
    err = np.abs(got[..., :3] - want)[mask] / scale
    return float(np.median(err)), float(np.max(err))


SKY = dict(zenith=(1.0, 0.9, 0.7, 1.0), horizon=(0.3, 0.4, 0.6, 1.0), ground=(0.02, 0.05, 0.1, 1.0))
SKY_INPUTS = {"Sky Zenith": SKY["zenith"], "Sky Horizon": SKY["horizon"], "Sky Ground": SKY["ground"]}

#: Relative to the brightest pixel. Both sides are float32 sums of N_SAMPLES terms with
#: the same formulas; measured on 4.5.15 and 5.2.3 (812 pixels): median 4e-7, max 6e-6.
TOL_MEDIAN, TOL_MAX = 1e-5, 1e-4


@pytest.mark.render
def test_unwarped_render_is_plain_shading(sphere_scene):
    scene = osl_scene(sphere_scene)
    sphere = scene.objects["Sphere"]
    p, desc = descriptor_of(scene)
    inputs = dict(SKY_INPUTS, **{"Warping": 0.0, "Samples": N_SAMPLES})
    got = render_output(scene, sphere, "Colour", inputs, "LW plain")
    mask = desc.valid & p.coverage
    assert mask.sum() > 500
    fib = warping.fibonacci_sphere(N_SAMPLES)
    rad = sky(fib, **SKY)
    want = reference(p, desc, inputs, rad)
    med, mx = compare(got, want, mask)
    assert med < TOL_MEDIAN and mx < TOL_MAX, (med, mx)
    # lam = 1: the plain (unwarped) reflection sum, written out here without core's warp.
    dirs = world_to_camera(p, fib)
    n = p.normal[..., None, :]
    cos = np.maximum(np.sum(n * dirs, -1), 0.0)
    rho = warping.ashikhmin_shirley(n, dirs[None, None], np.array([0, 0, 1], np.float32), 0.8, 0.04, 20.0)
    plain = np.einsum("hwn,nc->hwc", rho * cos * (4 * np.pi / N_SAMPLES), rad)
    med, mx = compare(got, plain, mask)
    assert med < TOL_MEDIAN and mx < TOL_MAX, (med, mx)
    # The Shader output (the OSL emission closure) renders the Colour output unchanged.
    mat = bpy.data.materials.new("LW closure")
    nt = compat.ensure_node_tree(mat)
    nt.nodes.clear()
    g = nt.nodes.new('ShaderNodeGroup')
    g.node_tree = node_builder.ensure_group(GROUP)
    for k, v in inputs.items():
        g.inputs[k].default_value = v
    out = nt.nodes.new('ShaderNodeOutputMaterial')
    nt.links.new(g.outputs["Shader"], out.inputs["Surface"])
    sphere.data.materials[0] = mat
    closure = passes.render_passes(scene, samples=1).beauty
    assert np.max(np.abs(closure[..., :3] - got[..., :3])[mask]) < 1e-6


@pytest.mark.render
@pytest.mark.parametrize("projection", ['ORTHO', 'PERSP'])
def test_warped_render_matches_numpy(sphere_scene, projection):
    scene = osl_scene(sphere_scene, projection)
    sphere = scene.objects["Sphere"]
    p, desc = descriptor_of(scene)
    mask = desc.valid & p.coverage
    rad = sky(warping.fibonacci_sphere(N_SAMPLES), **SKY)
    inputs = dict(SKY_INPUTS, **{"Warping": 1.5, "Samples": N_SAMPLES, "Cartoon Contrast": 0.5,
                                 "Diffuse": (0.9, 0.6, 0.3, 1.0), "Specular": 0.1,
                                 "Shininess U": 40.0, "Shininess V": 5.0})
    got = render_output(scene, sphere, "Colour", inputs, "LW warped")
    want = reference(p, desc, inputs, rad)
    med, mx = compare(got, want, mask)
    assert med < TOL_MEDIAN and mx < TOL_MAX, (med, mx)
    # The warping is not a no-op here.
    plain = reference(p, desc, dict(inputs, **{"Warping": 0.0}), rad)
    assert compare(got, plain, mask)[0] > 100 * TOL_MAX
    # Warped AO (Occlusion off: V = 1) against core.warping.warped_ambient_occlusion.
    ao = render_output(scene, sphere, "Warped AO", inputs, "LW AO")[..., 0]
    want_ao = warping.warped_ambient_occlusion(
        p.normal, desc.dir1, desc.k1, desc.k2, 1.5,
        dirs=world_to_camera(p, warping.fibonacci_sphere(N_SAMPLES)))
    assert np.max(np.abs(ao - want_ao)[mask]) < 1e-4
    assert render_output(scene, sphere, "Gradient Sky", inputs, "LW sky")[..., 0][mask].min() == 1.0


def green(u):
    return 0.5 + 0.4 * np.cos(2 * np.pi * u)


def blue(u):
    """Odd in u (a mirrored lookup shows), flat at the seam u = 0 = 1 (Blender 5.x
    clamps there instead of wrapping: compat.OSL_TEXTURE_BLACK_BORDER)."""
    return 0.5 + 0.8 * np.sin(2 * np.pi * u) * np.sin(np.pi * u) ** 2


def write_environment(path, w=64, h=32):
    """A smooth equirectangular test image and the function it samples (world directions)."""
    s = (np.arange(w) + 0.5) / w                     # u, left to right
    t = (np.arange(h) + 0.5) / h                     # OIIO t: top row first
    S, T = np.meshgrid(s, t)
    img = np.dstack([1 - T, green(S), blue(S)])
    _write_rgb(path, img)

    def radiance(d):
        u = -np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi) + 0.5   # Blender's Environment Texture
        v = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])) / np.pi + 0.5
        return np.stack([v, green(u), blue(u)], -1).astype(np.float32)
    return radiance


def _write_rgb(path, img):
    oiio = compat.import_oiio()
    h, w, c = img.shape
    out = oiio.ImageOutput.create(path)
    assert out.open(path, oiio.ImageSpec(w, h, c, "float"))
    assert out.write_image(np.ascontiguousarray(img, np.float32))
    out.close()


@pytest.mark.render
def test_environment_file_matches_numpy(sphere_scene, tmp_path):
    scene = osl_scene(sphere_scene)
    sphere = scene.objects["Sphere"]
    p, desc = descriptor_of(scene)
    mask = desc.valid & p.coverage
    path = str(tmp_path / "env.exr")
    radiance = write_environment(path)
    group = node_builder.ensure_group(GROUP)
    assert osl_support.set_environment(path, group) == path
    try:
        inputs = {"Warping": 1.5, "Samples": N_SAMPLES, "Blur": 0.0, "Environment Strength": 2.0}
        got = render_output(scene, sphere, "Colour", inputs, "LW env")
        rad = 2.0 * radiance(warping.fibonacci_sphere(N_SAMPLES))
        want = reference(p, desc, inputs, rad)
        med, mx = compare(got, want, mask)
        # Bilinear lookups of a 64x32 image of a smooth function vs the function itself:
        # measured median 7e-5 (4.5) / 3e-5 (5.2), max 9e-4 / 7e-4.
        assert med < 5e-4 and mx < 5e-3, (med, mx)
        # A mirrored lookup (wrong orientation) would be far off.
        flipped = reference(p, desc, inputs, 2.0 * radiance(warping.fibonacci_sphere(N_SAMPLES) * [1, -1, -1]))
        assert compare(got, flipped, mask)[0] > 10 * med
        assert render_output(scene, sphere, "Gradient Sky", inputs, "LW sky")[..., 0][mask].max() == 0.0
        assert osl_support.environment_problems(scene) == []
        osl_support.set_environment(str(tmp_path / "missing.exr"), group)
        assert "not found" in osl_support.environment_problems(scene)[0]
        assert render_output(scene, sphere, "Gradient Sky", inputs, "LW sky 2")[..., 0][mask].min() == 1.0
    finally:
        osl_support.set_environment("", group)


@pytest.mark.render
def test_occlusion_traces_warped_rays(sphere_scene):
    scene = osl_scene(sphere_scene)
    sphere = scene.objects["Sphere"]
    p, desc = descriptor_of(scene)
    mask = desc.valid & p.coverage
    base = dict(SKY_INPUTS, **{"Warping": 0.0, "Samples": N_SAMPLES})
    free = render_output(scene, sphere, "Colour", base, "LW free")
    # A lone convex sphere at alpha = 0: every lit direction is unoccluded.
    traced = render_output(scene, sphere, "Colour", dict(base, Occlusion=True), "LW traced")
    assert compare(traced, free[..., :3], mask)[0] < 1e-4
    # A roof above the sphere (edge-on to the camera) shadows its upper part most.
    import bmesh
    me = bpy.data.meshes.new("Roof")
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=4.0)
    bm.to_mesh(me)
    bm.free()
    roof = bpy.data.objects.new("Roof", me)
    scene.collection.objects.link(roof)
    roof.location = (0, 1.05, 0)
    roof.rotation_euler = (np.pi / 2, 0, 0)
    ao_free = render_output(scene, sphere, "Warped AO", dict(base, Warping=1.5), "LW ao free")[..., 0]
    ao_roof = render_output(scene, sphere, "Warped AO", dict(base, Warping=1.5, Occlusion=True),
                            "LW ao roof")[..., 0]
    h, w = p.shape
    top = mask.copy()
    top[h // 3:] = False
    bottom = mask.copy()
    bottom[: 2 * h // 3] = False
    shadow = ao_free - ao_roof
    assert np.all(shadow[mask] > -1e-6)
    assert np.median(shadow[top]) > 0.1 and np.median(shadow[top]) > 3 * np.median(shadow[bottom]), (
        np.median(shadow[top]), np.median(shadow[bottom]))


@pytest.mark.render
@pytest.mark.parametrize("where", ['SVM', 'EEVEE'])
def test_no_osl_shows_a_magenta_checker(sphere_scene, where):
    scene = sphere_scene('ORTHO', 'EEVEE' if where == 'EEVEE' else 'CYCLES', size=SIZE)
    if where == 'SVM':
        scene.cycles.shading_system = False
    raw_output(scene)
    sphere = scene.objects["Sphere"]
    mat = bpy.data.materials.new("LW fallback")
    nt = compat.ensure_node_tree(mat)
    nt.nodes.clear()
    g = nt.nodes.new('ShaderNodeGroup')
    g.node_tree = node_builder.ensure_group(GROUP)
    out = nt.nodes.new('ShaderNodeOutputMaterial')
    nt.links.new(g.outputs["Shader"], out.inputs["Surface"])
    sphere.data.materials.append(mat)
    p = passes.render_passes(scene, samples=1)
    rgb = p.beauty[..., :3][p.coverage]
    magenta = (rgb[:, 0] > 0.9) & (rgb[:, 2] > 0.9) & (rgb[:, 1] < 0.05)
    dark = np.all(rgb < 0.1, axis=1)
    assert np.all(magenta | dark) and 0.2 < magenta.mean() < 0.8
    missing = render_output(scene, sphere, "OSL Missing", {}, "LW missing")[..., 0][p.coverage]
    assert np.all(missing == 1.0)
    assert any(("EEVEE" if where == 'EEVEE' else "Open Shading Language is off") in m
               for m in osl_support.check(scene))


def test_check_reports_what_stops_osl(sphere_scene, monkeypatch):
    scene = sphere_scene('ORTHO', 'CYCLES', size=SIZE)
    scene.cycles.device = 'CPU'
    scene.cycles.shading_system = True
    assert osl_support.check(scene) == []
    scene.cycles.shading_system = False
    (msg,) = osl_support.check(scene)
    assert msg.startswith(osl_support.NEEDS) and "Open Shading Language is off" in msg
    scene.cycles.shading_system = True
    scene.cycles.device = 'GPU'
    monkeypatch.setattr(osl_support, "_compute_device_type", lambda: 'CUDA')
    (msg,) = osl_support.check(scene)
    assert "GPU with CUDA" in msg
    monkeypatch.setattr(osl_support, "_compute_device_type", lambda: 'OPTIX')
    assert osl_support.check(scene) == []
    scene.render.engine = compat.EEVEE
    (msg,) = osl_support.check(scene)
    assert msg.startswith(osl_support.NEEDS) and "EEVEE" in msg
