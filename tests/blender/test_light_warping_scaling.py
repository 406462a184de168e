"""Light Warping + Radiance Scaling (thesis fig. 5.26): the "Expressive Light Warping +
Radiance Scaling" group against its NumPy composition, core.warping.light_warping_shade
then core.scaling.sigma on the luminance of the result (pre-filtered form, eq. 5.6).

Renders: 48x36, Cycles CPU with OSL, 1 sample, N = 32 environment directions, read per
pixel through an emission probe under raw_output settings (as test_light_warping)."""

import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.shading import materials
from expressive_addon.blender.nodes import node_builder
from expressive_addon.blender.passes_io import passes
from expressive_addon.core import scaling, warping  # noqa: E402

from bpy_scenes import emission_probe, raw_output  # noqa: E402

GROUP = "Expressive Light Warping + Radiance Scaling"
LW_GROUP = "Expressive Light Warping"
DEFINITION = os.path.join(node_builder.DEFINITIONS_DIR, "expressive_light_warping_scaling.json")
SETTINGS = descriptor_frames.DescriptorSettings(foreshortening=1.0, iterations=2, units='WORLD')
N_SAMPLES = 32
SIZE = (48, 36)
LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)   # the group's luminance (Rec. 709)

SKY = dict(zenith=(1.0, 0.9, 0.7, 1.0), horizon=(0.3, 0.4, 0.6, 1.0), ground=(0.02, 0.05, 0.1, 1.0))
SKY_INPUTS = {"Sky Zenith": SKY["zenith"], "Sky Horizon": SKY["horizon"], "Sky Ground": SKY["ground"]}

#: Relative to the brightest pixel, over every pixel where the descriptor is valid (812
#: ORTHO, 584 PERSP). Both sides are float32: Light Warping's sums of N terms (alone they
#: match to max 6e-6, test_light_warping), then a few operations whose slope (d sigma /
#: d delta, up to ~e^(gamma kappa) = 4.7 here) amplifies that rounding. Measured on 4.5.15
#: and 5.2.3, ORTHO and PERSP: median 1.2e-7 to 1.5e-7, max 9.2e-6 to 1.06e-5.
TOL_MEDIAN, TOL_MAX = 1e-5, 1e-4


# --------------------------------------------------------------------------
# Helpers (the same conventions as test_light_warping)

def osl_scene(sphere_scene, projection='ORTHO'):
    """The sphere seen from +X (camera up = world +Z): the gradient sky lights its top
    half, so dim and bright pixels both lie inside (where the descriptor's H is not 0)."""
    scene = sphere_scene(projection, 'CYCLES', size=SIZE, rotated=True)
    scene.cycles.device = 'CPU'
    scene.cycles.shading_system = True
    raw_output(scene)
    return scene


def descriptor_of(scene):
    p = passes.render_passes(scene, samples=1)
    desc = descriptor_frames.compute(p, SETTINGS)
    descriptor_frames.store_images(desc)
    node_builder.bind_images()
    return p, desc


def world_to_camera(p, d_world):
    rot = np.asarray(p.camera.matrix_world, np.float64)[:3, :3]
    return (np.asarray(d_world, np.float64) @ rot).astype(np.float32)


def sky(d, zenith, horizon, ground):
    z = d[:, 2:3]
    zen, hor, gnd = (np.asarray(c[:3], np.float32) for c in (zenith, horizon, ground))
    return np.where(z >= 0, hor + (zen - hor) * z, hor + (gnd - hor) * (-z)).astype(np.float32)


def view_directions(p):
    if p.camera.projection == 'ORTHO':
        return np.array([0.0, 0.0, 1.0], np.float32)
    w_full, h_full = p.camera.full_size
    x0, y0, w, h = p.camera.region
    pm = p.camera.projection_matrix
    X, Y = np.meshgrid(((np.arange(x0, x0 + w) + 0.5) / w_full * 2 - 1) / pm[0, 0],
                       (1 - (np.arange(y0, y0 + h) + 0.5) / h_full * 2) / pm[1, 1])
    d = np.dstack([-X, -Y, np.ones_like(X)])
    return (d / np.linalg.norm(d, axis=2, keepdims=True)).astype(np.float32)


def render_output(scene, sphere, output, inputs, name, group=GROUP):
    emission_probe(sphere, node_builder.ensure_group(group), output, inputs, name=name)
    return passes.render_passes(scene, samples=1).beauty


def light_warping_reference(p, desc, inputs, radiance_world):
    """core.warping.light_warping_shade for the group inputs, per channel of Diffuse."""
    dirs = world_to_camera(p, warping.fibonacci_sphere(inputs["Samples"]))
    e = view_directions(p)
    rd = inputs["Diffuse"]
    out = np.zeros(p.shape + (3,), np.float32)
    for c in range(3):
        out[..., c] = warping.light_warping_shade(
            p.normal, e, desc.dir1, desc.k1, desc.k2, dirs, radiance_world[:, c],
            inputs["Warping"], rd=rd[c], rs=inputs["Specular"],
            nu=inputs["Shininess U"], nv=inputs["Shininess V"],
            gamma=inputs.get("Cartoon Contrast", 0.0))
    return out


def reference(p, desc, inputs, radiance_world):
    """The NumPy composition: L' of Light Warping, then sigma(tanh(scale H), lum(L') / L*).

    Returns (scaled colour, sigma, L')."""
    lw = light_warping_reference(p, desc, inputs, radiance_world)
    delta = (lw @ LUMA) / np.float32(inputs["Brightest"])
    kappa = np.where(desc.valid, scaling.curvature_mapping_iso(desc.mean, inputs["Curvature Scale"]), 0.0)
    sig = scaling.sigma(kappa, delta, inputs["Invariance"], inputs["Strength"])
    return lw * sig[..., None], sig, lw


def compare(got, want, mask):
    """(median, max) of |got - want| / max(want), over the masked pixels."""
    scale = float(np.max(want[mask]))
    err = np.abs(got[..., :3] - want)[mask] / scale
    return float(np.median(err)), float(np.max(err))


BASE = dict(SKY_INPUTS, **{"Warping": 1.5, "Samples": N_SAMPLES, "Cartoon Contrast": 0.0,
                           "Diffuse": (0.9, 0.6, 0.3, 1.0), "Specular": 0.2,
                           "Shininess U": 40.0, "Shininess V": 10.0,
                           "Invariance": 0.6, "Strength": 2.0, "Curvature Scale": 0.7})


# --------------------------------------------------------------------------
# Definition

def test_definition_composes_the_existing_groups():
    with open(DEFINITION, encoding="utf-8") as fh:
        defn = json.load(fh)
    assert defn["version"] == 1
    st = defn["style"]
    assert st["id"] == "LIGHT_WARPING_SCALING" and st["label"] == "Light Warping + Radiance Scaling"
    assert st["engines"] == ["CYCLES"] and st["description"]
    for item in defn["inputs"] + defn["outputs"]:
        assert item.get("description"), item["name"]
    # Composition, not a second shader: Light Warping, the Descriptor and the Scaling Function nested.
    nested = {spec.get("group") for spec in defn["nodes"].values()}
    assert {LW_GROUP, "Expressive Descriptor", "Expressive Scaling Function"} <= nested
    assert not any(spec.get("type") == 'ShaderNodeScript' for spec in defn["nodes"].values())
    # Every Light Warping input is offered (same name, type and default unless glossier).
    defs = node_builder.load_definitions()
    ours = {i["name"]: i for i in defn["inputs"]}
    for item in defs[LW_GROUP]["inputs"]:
        assert item["name"] in ours and ours[item["name"]]["type"] == item["type"], item["name"]
    assert {"Brightest", "Invariance", "Strength", "Curvature Scale"} <= set(ours)
    tree = node_builder.ensure_group(GROUP, defs)
    assert tree.nodes["lw"].node_tree == node_builder.find_group(LW_GROUP)
    assert "LIGHT_WARPING_SCALING" in [sid for sid, _n, _s in materials.styles()]


def test_style_reports_osl_problems(sphere_scene):
    scene = sphere_scene('ORTHO', 'EEVEE', size=(16, 12))
    assert any("EEVEE" in m for m in materials.style_problems(scene, "LIGHT_WARPING_SCALING", True))
    scene.render.engine = 'CYCLES'
    scene.cycles.shading_system = False
    assert any("Open Shading Language is off" in m
               for m in materials.style_problems(scene, "LIGHT_WARPING_SCALING", True))


# --------------------------------------------------------------------------
# Renders against NumPy

@pytest.mark.render
@pytest.mark.parametrize("projection", ['ORTHO', 'PERSP'])
def test_render_matches_numpy_composition(sphere_scene, projection):
    scene = osl_scene(sphere_scene, projection)
    sphere = scene.objects["Sphere"]
    p, desc = descriptor_of(scene)
    mask = desc.valid & p.coverage
    assert mask.sum() > 400
    rad = sky(warping.fibonacci_sphere(N_SAMPLES), **SKY)
    # L* at the 90th percentile of the unscaled luminance: delta spans both sides of the
    # invariance point and the brightest 10% saturate at delta = 1 (the clamp is exercised).
    lw_plain = light_warping_reference(p, desc, dict(BASE, Brightest=1.0), rad)
    inputs = dict(BASE, Brightest=float(np.percentile((lw_plain @ LUMA)[mask], 90)))
    want, sig, lw = reference(p, desc, inputs, rad)
    assert sig[mask].min() < 0.9 and sig[mask].max() > 1.3   # the scaling does something

    got = render_output(scene, sphere, "Colour", inputs, "LWRS")
    med, mx = compare(got, want, mask)
    assert med < TOL_MEDIAN and mx < TOL_MAX, (med, mx)
    assert compare(got, lw, mask)[0] > 100 * TOL_MAX   # not plain Light Warping
    # The factor itself, and the unscaled radiance beside it.
    scale = render_output(scene, sphere, "Scale", inputs, "LWRS scale")[..., 0]
    assert np.max(np.abs(scale - sig)[mask] / sig[mask]) < TOL_MAX
    unscaled = render_output(scene, sphere, "Light Warping", inputs, "LWRS lw")
    assert compare(unscaled, lw, mask)[1] < TOL_MAX
    assert render_output(scene, sphere, "OSL Missing", inputs, "LWRS osl")[..., 0][mask].max() == 0.0


@pytest.mark.render
def test_strength_zero_is_plain_light_warping(sphere_scene):
    scene = osl_scene(sphere_scene)
    sphere = scene.objects["Sphere"]
    p, desc = descriptor_of(scene)
    mask = desc.valid & p.coverage
    inputs = dict(BASE, Brightest=0.3, Strength=0.0)
    lw_inputs = {k: v for k, v in inputs.items()
                 if k not in ("Brightest", "Invariance", "Strength", "Curvature Scale")}
    plain = render_output(scene, sphere, "Colour", lw_inputs, "LW", group=LW_GROUP)
    got = render_output(scene, sphere, "Colour", inputs, "LWRS gamma 0")
    assert np.array_equal(got[..., :3][mask], plain[..., :3][mask])
    scale = render_output(scene, sphere, "Scale", inputs, "LWRS gamma 0 scale")[..., 0]
    assert np.all(scale[mask] == 1.0)
    # The Shader output (an emission of Colour) renders the same as Light Warping's OSL closure.
    def closure(group, values, name):
        mat = bpy.data.materials.new(name)
        nt = compat.ensure_node_tree(mat)
        nt.nodes.clear()
        g = nt.nodes.new('ShaderNodeGroup')
        g.node_tree = node_builder.ensure_group(group)
        for k, v in values.items():
            g.inputs[k].default_value = v
        out = nt.nodes.new('ShaderNodeOutputMaterial')
        nt.links.new(g.outputs["Shader"], out.inputs["Surface"])
        sphere.data.materials[0] = mat
        return passes.render_passes(scene, samples=1).beauty[..., :3]
    a = closure(GROUP, inputs, "LWRS closure")
    b = closure(LW_GROUP, lw_inputs, "LW closure")
    assert np.max(np.abs(a - b)[mask]) < 1e-6


@pytest.mark.render
@pytest.mark.parametrize("where", ['SVM', 'EEVEE'])
def test_no_osl_shows_light_warpings_magenta_checker(sphere_scene, where):
    scene = sphere_scene('ORTHO', 'EEVEE' if where == 'EEVEE' else 'CYCLES', size=SIZE)
    if where == 'SVM':
        scene.cycles.shading_system = False
    raw_output(scene)
    sphere = scene.objects["Sphere"]
    [mat] = materials.apply_style(sphere, "LIGHT_WARPING_SCALING")
    p = passes.render_passes(scene, samples=1)
    rgb = p.beauty[..., :3][p.coverage]
    magenta = (rgb[:, 0] > 0.9) & (rgb[:, 2] > 0.9) & (rgb[:, 1] < 0.05)
    dark = np.all(rgb < 0.1, axis=1)
    assert np.all(magenta | dark) and 0.2 < magenta.mean() < 0.8   # unscaled: full magenta
    materials.restore(sphere)
    missing = render_output(scene, sphere, "OSL Missing", {}, "LWRS missing")[..., 0][p.coverage]
    assert np.all(missing == 1.0)
    scale = render_output(scene, sphere, "Scale", {}, "LWRS missing scale")[..., 0][p.coverage]
    assert np.all(np.abs(scale - 1.0) < 1e-3)   # EEVEE's film is half float
