"""Radiance Scaling node groups (thesis 5.3) rendered and compared with core.scaling.

Each group's output is read per pixel from a tiny render (64x48, 1 sample)
through an emission probe under raw_output settings. Tolerances: Cycles'
film is float32; EEVEE's stores half floats (2**-11 relative), and EEVEE
clamps negative emission, so only non-negative outputs are compared there.
"""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames, object_curvature
from expressive_addon.blender.passes_io import images, passes
from expressive_addon.blender.shading import lit_spheres
from expressive_addon.blender.nodes import node_builder
from expressive_addon.core import scaling  # noqa: E402

from bpy_scenes import add_camera, analytic_sphere, emission_probe, raw_output, reset  # noqa: E402

ENGINES = ['CYCLES', 'EEVEE']
W, H = 64, 48
RS_GROUPS = ("Expressive Scaling Function", "Expressive Radiance Scaling (Phong)",
             "Expressive Radiance Scaling", "Expressive Lit Sphere")
LUMA = np.array([0.2126, 0.7152, 0.0722])


def _render(scene):
    return passes.render_passes(scene, samples=1)


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def _sphere_with_descriptor(sphere_scene, engine):
    """Sphere scene (orthographic) whose descriptor images are stored; curvature in world units."""
    scene = sphere_scene('ORTHO', engine, size=(W, H))
    raw_output(scene)
    settings = descriptor_frames.DescriptorSettings(foreshortening=1.0, iterations=0, units='WORLD')
    desc = descriptor_frames.compute(_render(scene), settings)
    descriptor_frames.store_images(desc)
    node_builder.bind_images()
    inner = desc.valid & (desc.conductance == 1)
    assert inner.sum() > 300
    return scene, scene.objects["Sphere"], desc, inner


# --------------------------------------------------------------------------
# Definitions

def test_definitions_sockets_and_styles():
    defs = node_builder.load_definitions()
    styles = {}
    for name in RS_GROUPS:
        d = defs[name]
        assert d.get("version") == 1, name
        for item in d["inputs"]:
            assert item.get("description"), (name, item["name"])
            assert "default" in item, (name, item["name"])
            if item.get("type", "NodeSocketFloat") == "NodeSocketFloat":
                assert "min" in item and "max" in item, (name, item["name"])
        for item in d["outputs"]:
            assert item.get("description"), (name, item["name"])
        if "style" in d:
            st = d["style"]
            assert set(st) == {"id", "label", "description", "engines"}
            assert st["engines"] == ["BLENDER_EEVEE", "CYCLES"]
            styles[st["id"]] = name
        tree = node_builder.ensure_group(name, defs)
        assert tree.get(node_builder.VERSION_KEY) == 1
    assert "style" not in defs["Expressive Scaling Function"]  # a utility
    assert styles == {"RADIANCE_SCALING": "Expressive Radiance Scaling",
                      "RADIANCE_SCALING_PHONG": "Expressive Radiance Scaling (Phong)",
                      "RADIANCE_SCALING_LIT_SPHERE": "Expressive Lit Sphere"}
    # The Add Material operator wires Base Colour and Object Space, and the Shader or BSDF output.
    for name in styles.values():
        names = {i["name"] for i in defs[name]["inputs"]}
        assert {"Base Colour", "Object Space"} <= names
        outs = {o["name"] for o in defs[name]["outputs"]}
        assert outs & {"Shader", "BSDF"}


def test_descriptor_version_2_keeps_its_outputs():
    d = node_builder.load_definitions()["Expressive Descriptor"]
    assert d["version"] == 2
    assert [o["name"] for o in d["outputs"]] == ["k1", "k2", "Mean", "Valid", "Direction 1"]
    tree = node_builder.ensure_group("Expressive Descriptor")
    tree[node_builder.VERSION_KEY] = 1  # a file saved with version 1 is upgraded in place
    assert node_builder.ensure_group("Expressive Descriptor") == tree
    assert "Direction 1" in [i.name for i in tree.interface.items_tree if i.item_type == 'SOCKET']


def test_default_lit_spheres_are_made_once_and_spare_user_images():
    reset()
    user = bpy.data.images.new(lit_spheres.CONVEX, 4, 4)  # the user's own image of that name
    user.pixels.foreach_set(np.zeros(64, np.float32))
    made = lit_spheres.ensure_images(size=32)
    ours = made[lit_spheres.CONVEX]
    assert ours != user and ours.get(images.OWNER_KEY) == lit_spheres.CONVEX
    assert np.all(np.asarray(user.pixels[:]) == 0) and tuple(user.size) == (4, 4)
    assert ours.packed_file is not None  # kept in the .blend
    # Top-left is lit, bottom-right in shadow; the concave picture is darker.
    a = images.image_to_array(ours)[..., :3] @ LUMA
    c = images.image_to_array(made[lit_spheres.CONCAVE])[..., :3] @ LUMA
    assert a[8, 10] > a[24, 22] and c.mean() < a.mean()
    # A second call keeps our images as they are (a user may have replaced their pixels).
    ours.pixels[0] = 0.123
    again = lit_spheres.ensure_images(size=32)
    assert again[lit_spheres.CONVEX] == ours and ours.pixels[0] == pytest.approx(0.123, abs=1e-2)
    # The group reads them.
    group = node_builder.ensure_group("Expressive Lit Sphere")
    assert {n.image for n in group.nodes if n.bl_idname == 'ShaderNodeTexImage'} == \
        {ours, made[lit_spheres.CONCAVE]}


# --------------------------------------------------------------------------
# Scaling Function: a (kappa, delta) grid, one value per pixel

def _grid_material(group, alpha, gamma):
    """Emission of Scale, with Curvature = the pixel column mapped to [-1, 1] and
    Reflectance = the pixel row (from the bottom) mapped to [0, 1], pixel centres."""
    mat = bpy.data.materials.new("Grid")
    nt = compat.ensure_node_tree(mat)
    nt.nodes.clear()
    coords = nt.nodes.new('ShaderNodeTexCoord')
    split = nt.nodes.new('ShaderNodeSeparateXYZ')
    nt.links.new(coords.outputs["Window"], split.inputs[0])

    def pixel_index(axis, n, lo, hi):
        mul = nt.nodes.new('ShaderNodeMath')
        mul.operation = 'MULTIPLY'
        mul.inputs[1].default_value = n
        nt.links.new(split.outputs[axis], mul.inputs[0])
        floor = nt.nodes.new('ShaderNodeMath')
        floor.operation = 'FLOOR'
        nt.links.new(mul.outputs[0], floor.inputs[0])
        rng = nt.nodes.new('ShaderNodeMapRange')
        rng.clamp = False
        rng.inputs["From Min"].default_value = -0.5
        rng.inputs["From Max"].default_value = n - 0.5
        rng.inputs["To Min"].default_value = lo
        rng.inputs["To Max"].default_value = hi
        nt.links.new(floor.outputs[0], rng.inputs["Value"])
        return rng.outputs[0]

    node = nt.nodes.new('ShaderNodeGroup')
    node.node_tree = group
    nt.links.new(pixel_index(0, W, -1.0, 1.0), node.inputs["Curvature"])
    nt.links.new(pixel_index(1, H, 0.0, 1.0), node.inputs["Reflectance"])
    node.inputs["Invariance"].default_value = alpha
    node.inputs["Strength"].default_value = gamma
    em = nt.nodes.new('ShaderNodeEmission')
    out = nt.nodes.new('ShaderNodeOutputMaterial')
    nt.links.new(node.outputs["Scale"], em.inputs["Color"])
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return mat


@pytest.mark.render
@pytest.mark.parametrize("engine", ENGINES)
def test_scaling_function_matches_numpy_on_a_grid(engine):
    scene = reset()
    add_camera(scene)  # orthographic, 3 units wide: the plane fills the frame
    me = bpy.data.meshes.new("Plane")
    me.from_pydata([(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], [], [(0, 1, 2, 3)])
    plane = bpy.data.objects.new("Plane", me)
    scene.collection.objects.link(plane)
    scene.render.engine = compat.normalise_engine(engine)
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    raw_output(scene)
    alpha, gamma = 0.3, 3.0
    me.materials.append(_grid_material(node_builder.ensure_group("Expressive Scaling Function"),
                                       alpha, gamma))
    got = _render(scene).beauty[..., 0]
    kappa = np.broadcast_to(-1 + 2 * (np.arange(W) + 0.5) / W, (H, W))
    delta = np.broadcast_to(((np.arange(H)[::-1] + 0.5) / H)[:, None], (H, W))  # rows top-down
    want = scaling.sigma(kappa, delta, alpha, gamma)
    assert want.min() < 0.06 and want.max() > 17  # the grid spans a wide range of sigma
    rel = np.abs(got - want) / want
    # measured: Cycles 2.4e-7, EEVEE 9.5e-4 (half-float film)
    tol = 1e-5 if engine == 'CYCLES' else 2e-3
    assert rel.max() < tol, rel.max()
    # The sign is the fixed one: convex + bright is brighter, convex + dark darker.
    assert got[0, -1] > 1 and got[-1, -1] < 1 and got[0, 0] < 1 and got[-1, 0] > 1


# --------------------------------------------------------------------------
# Phong

PHONG = {"Base Colour": (0.6, 0.5, 0.4, 1.0), "Specular Colour": (0.3, 0.3, 0.3, 1.0),
         "Ambient Colour": (0.1, 0.12, 0.14, 1.0), "Shininess": 20.0, "Invariance": 0.4,
         "Ambient Strength": 0.7, "Diffuse Strength": 1.5, "Specular Strength": 2.0,
         "Anisotropy": 0.6, "Curvature Scale": 0.8, "Light Colour": (1.0, 0.9, 0.8, 1.0)}


def _phong_numpy(nl, re, desc, lc, zeta=1.0, **over):
    """core.scaling for the PHONG inputs (+ overrides), lobes from n.l and r.e per pixel."""
    prm = dict(PHONG, **over)
    col = lambda k: np.array(prm[k][:3])  # noqa: E731
    d1 = desc.dir1
    lu = d1[..., 0] * lc[0] + d1[..., 1] * lc[1]          # l . t1
    lv = d1[..., 0] * lc[1] - d1[..., 1] * lc[0]          # l . t2, t2 = t1 turned +90 degrees
    lz = np.full_like(lu, lc[2])
    e = lambda a: a[..., None]  # noqa: E731
    args = dict(alpha=prm["Invariance"], lam=prm["Anisotropy"], scale=prm["Curvature Scale"])
    if zeta == 1.0:
        return scaling.radiance_scaling_phong(
            e(nl), e(re), e(desc.mean), e(desc.k1), e(desc.k2), e(lu), e(lv), e(lz),
            ka=col("Ambient Colour"), kd=col("Base Colour"), ks=col("Specular Colour"),
            shininess=prm["Shininess"], gamma_a=prm["Ambient Strength"],
            gamma_d=prm["Diffuse Strength"], gamma_s=prm["Specular Strength"],
            light=col("Light Colour"), **args)
    # Sub-Lambertian diffuse lobe (n.l)^zeta with delta_sl = rho_sl, composed from the same pieces.
    _, _, d_s = scaling.reflectance_phong(nl, re, prm["Shininess"])
    d_sl = scaling.sub_lambertian(nl, zeta)
    kap = scaling.curvature_mapping(desc.mean, desc.k1, desc.k2, lu, lv, lz, **{
        "lam": args["lam"], "scale": args["scale"]})
    kap_a = scaling.curvature_mapping_iso(desc.mean, args["scale"])
    a = args["alpha"]
    return (col("Ambient Colour") * e(scaling.sigma(kap_a, 1.0, a, prm["Ambient Strength"]))
            + col("Light Colour") * (
                col("Base Colour") * e(scaling.sigma(kap, d_sl, a, prm["Diffuse Strength"]) * d_sl)
                + col("Specular Colour") * e(scaling.sigma(kap, d_s, a, prm["Specular Strength"]) * d_s)))


def _phong_render(scene, sphere, light_world, name="Phong", **inputs):
    ins = dict(PHONG, **inputs)
    ins["Light Direction"] = list(light_world)
    emission_probe(sphere, node_builder.ensure_group("Expressive Radiance Scaling (Phong)"),
                   "Colour", ins, name=name)
    return _render(scene)


@pytest.mark.render
@pytest.mark.parametrize("engine", ENGINES)
def test_phong_matches_numpy_on_a_sphere(sphere_scene, engine):
    scene, sphere, desc, inner = _sphere_with_descriptor(sphere_scene, engine)
    light = _unit([0.3, -0.5, 0.8])
    shot = _phong_render(scene, sphere, light)
    got = shot.beauty[..., :3]
    lc = np.array(shot.camera.view_matrix)[:3, :3] @ light   # light in camera space
    # Analytic normals of the unit sphere; orthographic view e = (0, 0, 1).
    _, n, _ = analytic_sphere(shot)
    nl = n @ lc
    want = _phong_numpy(nl, 2 * nl * n[..., 2] - lc[2], desc, lc)
    rel = (np.abs(got - want) / want)[inner]
    # measured: Cycles 2.4e-3 max, EEVEE 7.7e-3 (the mesh's interpolated normals
    # differ from the analytic ones by up to 6e-4 in n.l, x20 in the highlight)
    tol = 5e-3 if engine == 'CYCLES' else 1.5e-2
    assert rel.max() < tol, rel.max()
    assert np.median(rel) < tol / 4
    # With the renderer's own shading normals the arithmetic matches closely
    # (measured: Cycles 1.1e-5, EEVEE 1.7e-3: half-float film and normal pass).
    nl_r = shot.normal @ lc
    want_r = _phong_numpy(nl_r, 2 * nl_r * shot.normal[..., 2] - lc[2], desc, lc)
    rel_r = (np.abs(got - want_r) / want_r)[inner]
    tight = 1e-4 if engine == 'CYCLES' else 4e-3
    assert rel_r.max() < tight, rel_r.max()
    # The comparison can see the anisotropic term and the scaling itself.
    iso = _phong_numpy(nl_r, 2 * nl_r * shot.normal[..., 2] - lc[2], desc, lc, Anisotropy=0.0)
    assert np.abs(want_r - iso)[inner].max() > 10 * np.abs(got - want_r)[inner].max()
    plain = _phong_numpy(nl_r, 2 * nl_r * shot.normal[..., 2] - lc[2], desc, lc, **{
        "Ambient Strength": 0.0, "Diffuse Strength": 0.0, "Specular Strength": 0.0})
    assert np.abs(want_r - plain)[inner].max() > 0.5
    # Sub-Lambertian diffuse lobe.
    shot = _phong_render(scene, sphere, light, name="Phong SL", **{"Sub-Lambertian Exponent": 0.5})
    got = shot.beauty[..., :3]
    want = _phong_numpy(nl_r, 2 * nl_r * shot.normal[..., 2] - lc[2], desc, lc, zeta=0.5)
    rel = (np.abs(got - want) / want)[inner]
    assert rel.max() < tight, rel.max()


@pytest.mark.render
@pytest.mark.parametrize("engine", ENGINES)
def test_ambient_only_is_mean_curvature_shading(sphere_scene, engine):
    """With the diffuse and specular lobes off, Radiance Scaling of the ambient
    lobe (delta_a = 1, isotropic curvature) is
        L' = ka La sigma(tanh(s H), 1) = ka La exp(gamma_a tanh(s H)),
    a colour that depends on the mean curvature H alone (Kindlmann et al.'s
    mean-curvature shading, thesis fig. 5.18b): the same for any invariance
    point, light direction or anisotropy."""
    scene, sphere, desc, inner = _sphere_with_descriptor(sphere_scene, engine)
    black = (0.0, 0.0, 0.0, 1.0)
    common = {"Base Colour": black, "Specular Colour": black, "Ambient Colour": (0.2, 0.3, 0.4, 1.0),
              "Ambient Strength": 1.2, "Curvature Scale": 0.8}
    a = _phong_render(scene, sphere, _unit([0.3, -0.5, 0.8]), name="A", Invariance=0.2,
                      Anisotropy=0.8, **common).beauty[..., :3]
    b = _phong_render(scene, sphere, _unit([-0.7, 0.1, 0.2]), name="B", Invariance=0.8,
                      Anisotropy=-0.5, **common).beauty[..., :3]
    mcs = np.array([0.2, 0.3, 0.4]) * np.exp(1.2 * np.tanh(0.8 * desc.mean))[..., None]
    tol = 1e-5 if engine == 'CYCLES' else 2e-3
    for got in (a, b):
        assert (np.abs(got - mcs) / mcs)[inner].max() < tol
    assert (np.abs(a - b) / mcs)[inner].max() < tol
    assert mcs[inner].max() / mcs[inner].min() > 1.2  # H varies: the identity is not trivial


# --------------------------------------------------------------------------
# Production form: Principled BSDF with Base Colour x sigma

def _material(obj, name, build):
    mat = bpy.data.materials.new(name)
    nt = compat.ensure_node_tree(mat)
    nt.nodes.clear()
    out = nt.nodes.new('ShaderNodeOutputMaterial')
    nt.links.new(build(nt), out.inputs["Surface"])
    obj.data.materials.clear()
    obj.data.materials.append(mat)


@pytest.mark.render
@pytest.mark.parametrize("engine", ENGINES)
def test_production_group_identity_and_brightening(sphere_scene, engine):
    scene, sphere, desc, inner = _sphere_with_descriptor(sphere_scene, engine)
    sun = scene.objects["Sun"]
    key = np.array(sun.matrix_world.to_3x3().col[2])  # towards the sun
    base = (0.8, 0.5, 0.3, 1.0)
    group = node_builder.ensure_group("Expressive Radiance Scaling")

    def plain(nt):
        bsdf = nt.nodes.new('ShaderNodeBsdfPrincipled')
        bsdf.inputs["Base Color"].default_value = base
        bsdf.inputs["Roughness"].default_value = 0.5
        return bsdf.outputs["BSDF"]

    def rs(strength, output="BSDF"):
        def build(nt):
            node = nt.nodes.new('ShaderNodeGroup')
            node.node_tree = group
            for k, v in {"Base Colour": base, "Roughness": 0.5, "Key Light Direction": key.tolist(),
                         "Strength": strength, "Invariance": 0.5, "Curvature Scale": 0.8}.items():
                node.inputs[k].default_value = v
            if output == "BSDF":
                return node.outputs["BSDF"]
            em = nt.nodes.new('ShaderNodeEmission')
            nt.links.new(node.outputs[output], em.inputs["Color"])
            return em.outputs[0]
        return build

    _material(sphere, "Plain", plain)
    ref = _render(scene)
    _material(sphere, "RS 0", rs(0.0))
    same = _render(scene).beauty
    # Identity: Strength 0 gives sigma = 1 exactly, so the same BSDF (measured: 0 difference).
    assert np.abs(same - ref.beauty).max() <= 1e-6
    _material(sphere, "RS 2", rs(2.0))
    strong = _render(scene).beauty
    _material(sphere, "RS scale", rs(2.0, "Scale"))
    scale = _render(scene).beauty[..., 0]
    # Scale = sigma(tanh(s H), clamp(n.l_key)) (measured: Cycles 9e-7, EEVEE 1.4e-3).
    nl = ref.normal @ (np.array(ref.camera.view_matrix)[:3, :3] @ key)
    want = scaling.sigma(np.tanh(0.8 * desc.mean), np.clip(nl, 0, 1), 0.5, 2.0)
    tol = 1e-5 if engine == 'CYCLES' else 3e-3
    assert (np.abs(scale - want) / want)[inner].max() < tol
    # The sphere is convex everywhere: lit faces above the invariance point get
    # brighter, dim ones below it darker.
    lum_ref, lum = ref.beauty[..., :3] @ LUMA, strong[..., :3] @ LUMA
    bright = inner & (nl > 0.6)
    dim = inner & (nl > 0.05) & (nl < 0.4)
    assert bright.sum() > 50 and dim.sum() > 20
    assert np.all(lum[bright] > 1.1 * lum_ref[bright])
    assert np.all(lum[dim] < 0.95 * lum_ref[dim])


# --------------------------------------------------------------------------
# Lit sphere

def _ramp_image(name, rgb_of_uv, n=128):
    """A float, non-colour image whose colour is linear in (u, v) at texel centres, so that
    bilinear lookups return the linear function exactly."""
    c = (np.arange(n) + 0.5) / n
    u, v = np.meshgrid(c, c[::-1])
    a = np.ones((n, n, 4), np.float32)
    a[..., :3] = rgb_of_uv(u, v)
    img = bpy.data.images.new(name, n, n, alpha=True, float_buffer=True)
    img.colorspace_settings.name = 'Non-Color'
    img.pixels.foreach_set(np.ascontiguousarray(a[::-1]).ravel())
    img.update()
    return img


@pytest.mark.render
@pytest.mark.parametrize("engine", ENGINES)
def test_lit_sphere_lookup_scaling_and_two_spheres(sphere_scene, engine):
    scene, sphere, desc, inner = _sphere_with_descriptor(sphere_scene, engine)
    # Images of the user under the names the group reads: convex R = u, G = v;
    # concave R = 1 - u, G = 1 - v; B tells them apart.
    _ramp_image(lit_spheres.CONVEX, lambda u, v: np.dstack([u, v, np.full_like(u, 0.25)]))
    _ramp_image(lit_spheres.CONCAVE, lambda u, v: np.dstack([1 - u, 1 - v, np.full_like(u, 0.75)]))
    group = node_builder.ensure_group("Expressive Lit Sphere")
    assert node_builder.bind_images() == []
    ins = {"Strength": 0.0, "Two Spheres": 1.0, "Curvature Scale": 3.0}
    emission_probe(sphere, group, "Colour", ins, name="LS 0")
    shot = _render(scene)
    plain = shot.beauty[..., :3]
    _, n, _ = analytic_sphere(shot)
    core = inner & (np.abs(n[..., 0]) < 0.9) & (np.abs(n[..., 1]) < 0.9)  # off the clamped rim
    u, v = n[..., 0] * 0.5 + 0.5, n[..., 1] * 0.5 + 0.5
    # MatCap lookup by the camera-space normal (x, y) * 0.5 + 0.5; the sphere is
    # convex (tanh(3 H) > Transition), so the convex picture is used.
    # measured: Cycles 2.3e-4, EEVEE 2.0e-3 (interpolated normals, texture filtering)
    tol = 5e-4 if engine == 'CYCLES' else 3e-3
    assert np.abs(plain[..., 0] - u)[core].max() < tol
    assert np.abs(plain[..., 1] - v)[core].max() < tol
    assert np.abs(plain[..., 2] - 0.25)[core].max() < 1e-3
    # RS on the lit sphere's luminance: colour x sigma(tanh(s H), luminance / Brightest).
    emission_probe(sphere, group, "Colour", dict(ins, Strength=2.0, Invariance=0.4), name="LS 2")
    got = _render(scene).beauty[..., :3]
    want = plain * scaling.sigma(np.tanh(3.0 * desc.mean), plain @ LUMA, 0.4, 2.0)[..., None]
    rel = np.abs(got - want)[core] / want[core]
    rtol = 1e-5 if engine == 'CYCLES' else 3e-3  # measured: Cycles 3.7e-7, EEVEE 1.9e-3
    assert rel.max() < rtol, rel.max()
    # Two lit spheres selected by mean curvature (object space: attributes we set,
    # concave on the left half, convex on the right).
    object_curvature.write_attributes(sphere)
    xs = np.array([vert.co.x for vert in sphere.data.vertices])
    sphere.data.attributes["expressive_mean"].data.foreach_set(
        "value", np.where(xs < 0, -1.0, 1.0).astype(np.float32))
    emission_probe(sphere, group, "Colour", dict(ins, **{"Object Space": 1.0}), name="LS OS")
    two = _render(scene).beauty[..., :3]
    left, right = core & (n[..., 0] < -0.15), core & (n[..., 0] > 0.15)
    assert np.abs(two[..., 0] - (1 - u))[left].max() < tol
    assert np.abs(two[..., 2] - 0.75)[left].max() < 1e-3
    assert np.abs(two[..., 0] - u)[right].max() < tol
    assert np.abs(two[..., 2] - 0.25)[right].max() < 1e-3


# --------------------------------------------------------------------------
# Descriptor version 2: Direction 1

@pytest.mark.render
@pytest.mark.parametrize("engine", ENGINES)
def test_descriptor_direction_output(sphere_scene, engine):
    scene, sphere, desc, inner = _sphere_with_descriptor(sphere_scene, engine)
    group = node_builder.ensure_group("Expressive Descriptor")
    emission_probe(sphere, group, "Direction 1", {"Object Space": 0.0}, name="Dir")
    got = _render(scene).beauty[..., :3]
    want = np.dstack([desc.dir1, np.zeros(desc.dir1.shape[:2])])
    if engine == 'EEVEE':  # EEVEE clamps negative emission
        want = np.maximum(want, 0)
    tol = 1e-5 if engine == 'CYCLES' else 1e-3
    assert np.abs(got - want)[inner].max() < tol
    # Object space: the expressive_dir1 attribute seen from the camera, projected
    # on the image plane and normalised. Attribute (1, 1, 0.5) and the object
    # turned 30 degrees about the view axis: (cos 75, sin 75, 0) on screen.
    object_curvature.write_attributes(sphere)
    d = np.tile(np.array([1.0, 1.0, 0.5], np.float32), len(sphere.data.vertices))
    sphere.data.attributes["expressive_dir1"].data.foreach_set("vector", d)
    sphere.rotation_euler = (0.0, 0.0, math.radians(30))
    emission_probe(sphere, group, "Direction 1", {"Object Space": 1.0}, name="Dir OS")
    got = _render(scene).beauty[..., :3]
    want = np.array([math.cos(math.radians(75)), math.sin(math.radians(75)), 0.0])
    assert np.abs(got - want)[inner].max() < (1e-5 if engine == 'CYCLES' else 1e-3)


@pytest.mark.render
def test_production_screen_space_scales_camera_rays_only(sphere_scene):
    """Screen-space curvature is only defined for what the camera sees: in a
    mirror (Cycles) the sphere shows Scale = 1 (thesis fig. 5.20b, first bounce);
    with object-space curvature its reflection is scaled too (fig. 5.20c)."""
    scene, sphere, desc, inner = _sphere_with_descriptor(sphere_scene, 'CYCLES')
    me = bpy.data.meshes.new("Mirror")
    me.from_pydata([(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)], [], [(0, 1, 2, 3)])
    mirror = bpy.data.objects.new("Mirror", me)
    scene.collection.objects.link(mirror)
    mirror.location = (0, -1.2, -0.5)
    mirror.rotation_euler = (math.radians(-50), 0, 0)  # reflects the sphere's underside
    _material(mirror, "Mirror", lambda nt: nt.nodes.new('ShaderNodeBsdfGlossy').outputs[0])
    glossy = mirror.data.materials[0].node_tree.nodes["Glossy BSDF"]
    glossy.inputs["Roughness"].default_value = 0.0
    glossy.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    group = node_builder.ensure_group("Expressive Radiance Scaling")
    object_curvature.write_attributes(sphere)
    seen = {}
    for space in (0.0, 1.0):
        emission_probe(sphere, group, "Scale", {"Strength": 3.0, "Curvature Scale": 0.8,
                                                "Object Space": space}, name="Scale %g" % space)
        scale = _render(scene).beauty[..., 0]
        in_mirror = ~desc.valid & (scale > 1e-3)   # off the sphere, where the mirror shows it
        assert in_mirror.sum() > 20
        seen[space] = scale[in_mirror]
        assert np.abs(scale[inner] - 1).max() > 0.5  # scaled where the camera sees the sphere
    assert np.abs(seen[0.0] - 1).max() < 1e-5
    assert np.abs(seen[1.0] - 1).min() > 0.5
