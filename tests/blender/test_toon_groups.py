"""Relief-map styles and the mean-curvature cartoon (thesis 5.1) as node groups,
rendered in Cycles and EEVEE and compared with core.toon.

One scene per engine (a unit sphere, orthographic, 64x48, 1 sample) and one
descriptor, whose curvatures are replaced by a synthetic field spanning the
whole relief-map domain (convex, concave, saddles, flat) so every part of the
maps is read. Each group is rendered once or twice through an emission probe
(raw output: the pixel is the emitted value) and compared on interior pixels
with core.toon fed the stored k1, k2, mean and the analytic n.l of the light.

Tolerances: Cycles is float32 throughout. EEVEE's film is half float (2^-11
relative) and it samples the descriptor images as half floats too (the lookup
then moves by a few 1e-4). n.l differs from the analytic sphere's by the
polygon approximation (the mesh is a 128 x 64 UV sphere): styles with steps in
n.l are compared with the reference bracketed over n.l +- NL_SLACK.
"""

import dataclasses

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames, object_curvature
from expressive_addon.blender.passes_io import images, passes
from expressive_addon.blender.nodes import node_builder
from expressive_addon.blender.shading import relief_maps
from expressive_addon.core import toon  # noqa: E402

from bpy_scenes import (  # noqa: E402
    add_camera, add_light, add_sphere, analytic_sphere, emission_probe, raw_output, reset)

TOON_GROUPS = ("Expressive Relief Map", "Expressive Pencil", "Expressive X-Toon",
               "Expressive Minimal", "Expressive Mean Curvature Cartoon")

LIGHT = np.array([0.8, 0.1, 0.7])
L_HAT = LIGHT / np.linalg.norm(LIGHT)
ALPHA = 1.0          # Curvature Scale of the screen-space lookups
ALPHA_OBJECT = 0.2   # ... of the object-space one: tanh(0.2) sits on the preset's ramp
SPAN = 2.5           # synthetic curvatures reach +-SPAN
NL_SLACK = 1e-3      # bounds |n.l(mesh) - n.l(analytic)| on interior pixels (measured: 5e-4)
TOL = {'CYCLES': 2e-5, 'EEVEE': 1.5e-3}   # absolute, on values in [0, 1]

PENCIL = {"Base Colour": (0.9, 0.8, 0.6, 1.0), "Detail Colour": (0.1, 0.2, 0.4, 1.0)}
XTOON_TINT = (1.0, 0.6, 0.3, 1.0)
CARTOON = {"Base Colour": (0.9, 0.6, 0.3, 1.0), "Ambient": 0.1, "Contrast": 0.6, "Levels": 4,
           "Sharpness": 12.0}
MINIMAL_THRESHOLD = 0.35


# --------------------------------------------------------------------------
# probes

def shader_probe(obj, group, inputs=None, name="Style"):
    """A material whose surface is the group's Shader output, as the Add Material operator wires it."""
    mat = bpy.data.materials.new(name)
    nt = compat.ensure_node_tree(mat)
    nt.nodes.clear()
    g = nt.nodes.new('ShaderNodeGroup')
    g.node_tree = group
    for key, value in (inputs or {}).items():
        g.inputs[key].default_value = value
    out = nt.nodes.new('ShaderNodeOutputMaterial')
    nt.links.new(g.outputs["Shader"], out.inputs["Surface"])
    obj.data.materials.clear()
    obj.data.materials.append(mat)
    return mat


def packed_probe(obj, channels, name="Packed"):
    """Emit up to three scalars at once as R, G, B: ``channels`` is a list of
    ``(group, output, inputs, component)``, component None for a float output or
    0-2 for one component of a colour or vector output."""
    mat = bpy.data.materials.new(name)
    nt = compat.ensure_node_tree(mat)
    nt.nodes.clear()
    rgb = nt.nodes.new('ShaderNodeCombineColor')
    for i, (group, output, inputs, comp) in enumerate(channels):
        g = nt.nodes.new('ShaderNodeGroup')
        g.node_tree = group
        for key, value in (inputs or {}).items():
            g.inputs[key].default_value = value
        src = g.outputs[output]
        if comp is not None:
            sep = nt.nodes.new('ShaderNodeSeparateXYZ')
            nt.links.new(src, sep.inputs[0])
            src = sep.outputs[comp]
        nt.links.new(src, rgb.inputs[i])
    em = nt.nodes.new('ShaderNodeEmission')
    out = nt.nodes.new('ShaderNodeOutputMaterial')
    nt.links.new(rgb.outputs[0], em.inputs['Color'])
    nt.links.new(em.outputs[0], out.inputs['Surface'])
    obj.data.materials.clear()
    obj.data.materials.append(mat)
    return mat


def synthetic(desc):
    """``desc`` with curvatures a field over the image: k = sorted(SPAN u, SPAN v), u, v in [-1, 1]."""
    H, W = desc.k1.shape
    rows, cols = np.nonzero(desc.valid)
    u = (np.arange(W) - cols.mean()) / (0.5 * (cols.max() - cols.min() + 1))
    v = (rows.mean() - np.arange(H)) / (0.5 * (rows.max() - rows.min() + 1))
    a, b = np.meshgrid(SPAN * u, SPAN * v)
    k1 = np.where(desc.valid, np.maximum(a, b), 0).astype(np.float32)
    k2 = np.where(desc.valid, np.minimum(a, b), 0).astype(np.float32)
    return dataclasses.replace(desc, k1=k1, k2=k2, mean=((k1 + k2) / 2).astype(np.float32),
                               gaussian=(k1 * k2).astype(np.float32))


# --------------------------------------------------------------------------
# one scene and its renders per engine

@pytest.fixture(scope="module", params=['CYCLES', 'EEVEE'])
def shots(request):
    engine = request.param
    scene = reset()
    add_camera(scene, 'ORTHO')
    sphere = add_sphere(scene)
    add_light(scene)
    scene.render.engine = compat.normalise_engine(engine)
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.render.resolution_percentage = 100
    raw_output(scene)

    settings = descriptor_frames.DescriptorSettings(foreshortening=1.0, iterations=0, units='WORLD')
    p = passes.render_passes(scene, samples=1)
    desc = synthetic(descriptor_frames.compute(p, settings))
    descriptor_frames.store_images(desc)
    relief_maps.ensure_presets(reset=True)
    object_curvature.write_attributes(sphere)
    groups = {name: node_builder.ensure_group(name) for name in TOON_GROUPS}
    light = {"Light Direction": tuple(LIGHT)}

    def render():
        return passes.render_passes(scene, samples=1).beauty[..., :3].copy()

    out = {"engine": engine}
    relief = groups["Expressive Relief Map"]
    packed_probe(sphere, [(relief, "Relief", {"Curvature Scale": ALPHA}, None),
                          (relief, "Relief", {"Curvature Scale": ALPHA_OBJECT, "Object Space": 1.0}, None),
                          (relief, "Shape Coordinates", {"Curvature Scale": ALPHA}, 1)])
    out["relief"] = render()
    shader_probe(sphere, groups["Expressive Pencil"], dict(PENCIL, **{"Curvature Scale": ALPHA}))
    out["pencil"] = render()
    xt = groups["Expressive X-Toon"]
    relief_maps.use_image("Expressive X-Toon", relief_maps.xtoon_image("hard"))
    shader_probe(sphere, xt, dict(light, **{"Curvature Scale": ALPHA, "Base Colour": XTOON_TINT}))
    out["xtoon_hard"] = render()
    relief_maps.use_image("Expressive X-Toon", relief_maps.xtoon_image("fade"))
    xin = dict(light, **{"Curvature Scale": ALPHA})
    packed_probe(sphere, [(xt, "Colour", xin, 0), (xt, "Alpha", xin, None), (xt, "Colour", xin, 2)])
    out["xtoon_fade"] = render()
    relief_maps.use_image("Expressive X-Toon", relief_maps.xtoon_image(relief_maps.DEFAULT_XTOON))
    mini = groups["Expressive Minimal"]
    shader_probe(sphere, mini, dict(light, **{"Curvature Scale": ALPHA}))
    out["minimal"] = render()
    min2 = dict(light, **{"Curvature Scale": ALPHA, "Threshold": MINIMAL_THRESHOLD})
    packed_probe(sphere, [(mini, "Intensity", min2, None), (mini, "Colour", min2, 0)])
    out["minimal_intensity"] = render()
    mcc = groups["Expressive Mean Curvature Cartoon"]
    cin = dict(CARTOON, **light, **{"Curvature Scale": ALPHA})
    shader_probe(sphere, mcc, cin)
    out["cartoon"] = render()
    emission_probe(sphere, mcc, "Contrasted Colour", cin, name="Probe L'")
    out["cartoon_contrasted"] = render()

    # What core.toon is fed: the stored descriptor and the analytic n.l.
    _t, n, hit = analytic_sphere(p)
    out["nl"] = np.clip(n @ L_HAT, 0, 1).astype(np.float32)
    out["inner"] = desc.valid & (desc.conductance == 1) & hit & (n[..., 2] > 0.25)
    out["desc"] = desc
    me = sphere.data
    out["object_k"] = [np.array([d.value for d in me.attributes[a].data])
                       for a in ("expressive_k1", "expressive_k2")]
    return out


def _r(shots, alpha=ALPHA, preset=relief_maps.DEFAULT_RELIEF):
    d = shots["desc"]
    return toon.relief_map_lookup(toon.relief_map_preset(preset), d.k1, d.k2, alpha)


def _bracket(fn, nl, slack=NL_SLACK):
    """(low, high) of ``fn(n.l)`` over n.l +- slack: fn is monotone in n.l."""
    a, b, c = fn(np.clip(nl - slack, 0, 1)), fn(nl), fn(np.clip(nl + slack, 0, 1))
    return np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)


def _check(got, want, tol, what, shots, median_tol=None):
    err = np.abs(got - want)
    print("%s %s: median %.2g, max %.2g (tol %.2g), %d pixel values"
          % (shots["engine"], what, np.median(err), err.max(), tol, err.size))
    assert err.max() < tol, what
    if median_tol is not None:
        assert np.median(err) < median_tol, what


def _check_bracket(got, low, high, tol, what, shots):
    out = np.maximum(low - got, got - high)
    print("%s %s: worst outside the n.l bracket %.2g (tol %.2g)" % (shots["engine"], what, out.max(), tol))
    assert out.max() < tol, what


# --------------------------------------------------------------------------
# renders against core.toon

@pytest.mark.render
def test_relief_map_lookup(shots):
    m, tol = shots["inner"], TOL[shots["engine"]]
    assert m.sum() > 400
    r = _r(shots)
    # The synthetic field reaches every kind of shape.
    assert r[m].min() < 0.01 and r[m].max() > 0.99 and ((r[m] > 0.2) & (r[m] < 0.8)).sum() > 30
    _check(shots["relief"][..., 0][m], r[m], tol, "relief r", shots)
    _s, t = toon.relief_uv(shots["desc"].k1, shots["desc"].k2, ALPHA)
    _check(shots["relief"][..., 2][m], t[m], tol, "shape coordinate t", shots)
    # Object space: the sphere's mesh attributes (~1 = 1/radius) through the same map.
    k1, k2 = shots["object_k"]
    preset = toon.relief_map_preset(relief_maps.DEFAULT_RELIEF)
    lo_hi = [toon.relief_map_lookup(preset, q, q, ALPHA_OBJECT) for q in (k2.min(), k1.max())]
    got = shots["relief"][..., 1][m]
    assert 0.2 < np.median(got) < 0.8          # on the ramp: the value means something
    assert min(lo_hi) - tol <= got.min() and got.max() <= max(lo_hi) + tol


@pytest.mark.render
def test_pencil(shots):
    m, tol = shots["inner"], TOL[shots["engine"]]
    want = toon.pencil(_r(shots), PENCIL["Base Colour"][:3], PENCIL["Detail Colour"][:3])
    _check(shots["pencil"][m], want[m], tol, "pencil colour", shots)


@pytest.mark.render
def test_xtoon_hard_steps_tinted(shots):
    m, tol = shots["inner"], TOL[shots["engine"]]
    tex = toon.xtoon_preset("hard")
    r = _r(shots)[m]
    low, high = _bracket(lambda nl: toon.xtoon(tex, nl, r)[..., :3] * np.float32(XTOON_TINT[:3]),
                         shots["nl"][m])
    got = shots["xtoon_hard"][m]
    _check_bracket(got, low, high, tol, "x-toon hard colour", shots)
    # Away from the steps the bracket is tight: the value itself matches.
    tight = (high - low).max(axis=1) < tol
    assert tight.sum() > 300
    _check(got[tight], low[tight], 2 * tol, "x-toon hard colour off the steps", shots)
    assert len(np.unique(np.round(got[:, 0], 2))) >= 3   # three tones, at least


@pytest.mark.render
def test_xtoon_fade_alpha(shots):
    m, tol = shots["inner"], TOL[shots["engine"]]
    tex = toon.xtoon_preset("fade")
    r = _r(shots)[m]
    low, high = _bracket(lambda nl: toon.xtoon(tex, nl, r), shots["nl"][m])
    got = shots["xtoon_fade"][m]
    _check_bracket(got[:, 0], low[:, 0], high[:, 0], tol, "x-toon fade colour", shots)
    _check_bracket(got[:, 2], low[:, 2], high[:, 2], tol, "x-toon fade colour (blue)", shots)
    # Alpha is 1 - r at the texel centres (r = 1 clamps to the top row's 0.5/64).
    _check(got[:, 1], low[:, 3], tol, "x-toon fade alpha", shots)
    np.testing.assert_allclose(low[:, 3], high[:, 3])
    assert got[:, 1].min() < 0.05 and got[:, 1].max() > 0.95


@pytest.mark.render
def test_minimal_black_white_flip(shots):
    m, tol = shots["inner"], TOL[shots["engine"]]
    r, nl = _r(shots)[m], shots["nl"][m]
    got = shots["minimal"][m]
    # Only black and white.
    assert np.all((np.abs(got) < tol) | (np.abs(got - 1) < tol))
    white = got[:, 0] > 0.5
    assert np.all(got[:, 0:1] == got)
    want = toon.minimal(r, nl) > 0.5
    intensity = toon.minimal_intensity(r, nl)
    # Pixels whose intensity is within reach of the threshold may go either way.
    sure = np.abs(intensity - 0.5) > NL_SLACK + tol
    assert np.array_equal(white[sure], want[sure])
    # The flip pattern: selected shapes (r ~ 1) are black in the light and
    # white in the shadow; the rest (r ~ 0) follows the light.
    lit, dark, sel, rest = nl > 0.6, nl < 0.4, r > 0.9, r < 0.1
    for cond, colour, what in ((lit & rest, True, "lit flat/saddle white"),
                               (dark & rest, False, "unlit flat/saddle black"),
                               (lit & sel, False, "lit detail black on white"),
                               (dark & sel, True, "unlit detail white on black")):
        assert cond.sum() >= 10, what
        assert np.all(white[cond] == colour), what
    print("%s minimal: %d of %d pixels decided, all match; %d white"
          % (shots["engine"], sure.sum(), sure.size, white.sum()))


@pytest.mark.render
def test_minimal_intensity_and_threshold(shots):
    m, tol = shots["inner"], TOL[shots["engine"]]
    r, nl = _r(shots)[m], shots["nl"][m]
    got = shots["minimal_intensity"][m]
    low, high = _bracket(lambda x: toon.minimal_intensity(r, x), nl)
    _check_bracket(got[:, 0], low, high, tol, "minimal intensity", shots)
    white = got[:, 1] > 0.5
    sure = (low > MINIMAL_THRESHOLD + tol) | (high < MINIMAL_THRESHOLD - tol)
    assert np.array_equal(white[sure], (low > MINIMAL_THRESHOLD)[sure])
    assert white.any() and not white.all()


def _cartoon_ref(shots, nl, H, quantise=True):
    c = CARTOON
    L = np.float32(c["Base Colour"][:3]) * (c["Ambient"] + (1 - c["Ambient"]) * nl)[..., None]
    Lp = toon.mean_curvature_cartoon(L, H[..., None], ALPHA, c["Contrast"])
    return toon.soft_quantise(Lp, c["Levels"], c["Sharpness"]) if quantise else Lp


@pytest.mark.render
def test_mean_curvature_cartoon(shots):
    m, tol = shots["inner"], TOL[shots["engine"]]
    nl, H = shots["nl"][m], shots["desc"].mean[m]
    # L' before quantisation: brighter on convex, darker on concave.
    low, high = _bracket(lambda x: _cartoon_ref(shots, x, H, quantise=False), nl)
    got = shots["cartoon_contrasted"][m]
    _check_bracket(got, low, high, 2 * tol, "cartoon L'", shots)
    # Q(L'): the soft quantisation jumps at bin centres; the bracket covers them.
    low, high = _bracket(lambda x: _cartoon_ref(shots, x, H), nl)
    got = shots["cartoon"][m]
    _check_bracket(got, low, high, 3 * tol, "cartoon Q(L')", shots)
    # At the analytic n.l itself, most pixels match to the polygon approximation.
    _check(got, _cartoon_ref(shots, nl, H), 1.0, "cartoon Q(L') at the analytic n.l", shots,
           median_tol=1e-3)
    # Contrast acts: at equal light, convex is brighter than concave.
    flat = _cartoon_ref(shots, nl, np.zeros_like(H), quantise=False)[:, 0]
    convex, concave = H > 0.5, H < -0.5
    assert np.all(shots["cartoon_contrasted"][m][convex, 0] >= flat[convex] - 2 * tol)
    assert np.all(shots["cartoon_contrasted"][m][concave, 0] <= flat[concave] + 2 * tol)


# --------------------------------------------------------------------------
# definitions and preset images (no render)

def test_definitions_follow_the_style_contract():
    defs = node_builder.load_definitions()
    for name in TOON_GROUPS:
        d = defs[name]
        assert d["version"] == 1
        st = d["style"]
        assert set(st) >= {"id", "label", "description", "engines"}
        assert set(st["engines"]) == {"BLENDER_EEVEE", "CYCLES"}
        ins = {s["name"]: s for s in d["inputs"]}
        outs = {s["name"]: s for s in d["outputs"]}
        assert "Object Space" in ins and outs["Shader"]["type"] == "NodeSocketShader"
        assert "Colour" in outs
        for s in d["inputs"]:
            assert s.get("description") and "default" in s, (name, s["name"])
            if s["type"] != "NodeSocketColor":
                assert "min" in s and "max" in s, (name, s["name"])
        tree = node_builder.ensure_group(name, defs)
        # The nested descriptor gets the group's Object Space, directly or through the relief map.
        nested = [n for n in tree.nodes if n.bl_idname == 'ShaderNodeGroup']
        assert nested and all(n.inputs["Object Space"].is_linked for n in nested)
        assert all(n.inputs["Object Space"].links[0].from_socket.name == "Object Space" for n in nested)
        # Colour is what the Shader output emits.
        emit = [n for n in tree.nodes if n.bl_idname == 'ShaderNodeEmission']
        assert len(emit) == 1
        out = next(n for n in tree.nodes if n.bl_idname == 'NodeGroupOutput')
        colour_src = out.inputs["Colour"].links[0].from_socket
        assert emit[0].inputs["Color"].links[0].from_socket == colour_src
    assert defs["Expressive X-Toon"]["outputs"][2]["name"] == "Alpha"


def test_preset_images_match_core():
    made = relief_maps.ensure_presets(reset=True)
    assert len(made) == len(toon.RELIEF_PRESETS) + len(toon.XTOON_PRESETS)
    for p in toon.RELIEF_PRESETS:
        img = bpy.data.images[relief_maps.relief_image_name(p)]
        assert img.get(images.OWNER_KEY) and img.is_float and img.colorspace_settings.name == 'Non-Color'
        assert img.packed_file is not None and img.use_fake_user
        a = images.image_to_array(img)
        np.testing.assert_array_equal(a[..., 0], toon.relief_map_preset(p))
        np.testing.assert_array_equal(a[..., 1], a[..., 0])
    for p in toon.XTOON_PRESETS:
        img = bpy.data.images[relief_maps.xtoon_image_name(p)]
        np.testing.assert_array_equal(images.image_to_array(img), toon.xtoon_preset(p))
    assert "Expressive Relief Map Convex" in made and "Expressive X-Toon Fade" in made
    # The groups read the defaults, at their size.
    tree = node_builder.ensure_group("Expressive X-Toon")
    assert all(tree.nodes[n].image.name == "Expressive X-Toon Hard" for n in relief_maps.TEXTURE_NODES)
    assert tuple(tree.nodes["size"].inputs[i].default_value for i in range(2)) == (256.0, 64.0)


def test_presets_never_overwrite_paint_or_user_images():
    reset()
    user = bpy.data.images.new("Expressive Relief Map Convex", 8, 8)
    ours = relief_maps.ensure_presets()
    convex = ours["Expressive Relief Map Convex"]
    assert convex != user and convex.name != user.name and user.size[0] == 8
    assert node_builder.ensure_group("Expressive Relief Map").nodes["tex_00"].image.name == \
        "Expressive Relief Map All But Flat And Saddle"
    # Paint on our image survives ensure_presets; reset brings the preset back.
    px = np.zeros(64 * 64 * 4, np.float32)
    convex.pixels.foreach_set(px)
    relief_maps.ensure_presets()
    assert images.image_to_array(convex)[..., 0].max() == 0.0
    relief_maps.ensure_presets(reset=True)
    np.testing.assert_array_equal(images.image_to_array(convex)[..., 0], toon.relief_map_preset("convex"))
    # Any image, of any size, can be the map; the size node follows.
    mine = bpy.data.images.new("My Map", 16, 8, float_buffer=True)
    tree = relief_maps.use_image("Expressive Relief Map", mine)
    assert all(tree.nodes[n].image == mine for n in relief_maps.TEXTURE_NODES)
    assert tuple(tree.nodes["size"].inputs[i].default_value for i in range(2)) == (16.0, 8.0)
    node_builder.bind_images()
    assert tree.nodes["tex_11"].image == mine


def test_presets_survive_save_and_reload(tmp_path):
    reset()
    relief_maps.ensure_presets()
    path = str(tmp_path / "presets.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    img = images.find_own_image("Expressive Relief Map Saddle")
    assert img is not None and img.get(relief_maps.PRESET_KEY) == "saddle"
    np.testing.assert_array_equal(images.image_to_array(img)[..., 0], toon.relief_map_preset("saddle"))
