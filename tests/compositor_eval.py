"""Run a compositor node group on NumPy arrays and read its outputs back.

The arrays become float images (Image nodes) feeding one group node in the
scene's compositor; each output is routed to the compositor's output in
turn (up to three scalar channels per render) and the frame is read back
from a 32-bit EXR. An empty Cycles scene at 1 sample makes each render a
fraction of a second, so a test is dominated by the compositor itself.
Rows are top-down here, as in ``core``.
"""

import os
import subprocess
import sys
import tempfile

import bpy
import numpy as np

from bpy_scenes import add_camera, add_light, add_sphere, reset
from expressive_addon.blender import compat
from expressive_addon.blender.compositor import setup
from expressive_addon.blender.passes_io import exr


def image_from_array(name, a):
    """A float, non-colour image holding ``a`` ((H, W), (H, W, 3) or (H, W, 4),
    rows top-down); a plane is written to R, G and B."""
    a = np.asarray(a, np.float32)
    H, W = a.shape[:2]
    rgba = np.zeros((H, W, 4), np.float32)
    rgba[..., 3] = 1.0
    if a.ndim == 2:
        rgba[..., :3] = a[..., None]
    else:
        rgba[..., :a.shape[2]] = a
    img = bpy.data.images.new(name, W, H, float_buffer=True, alpha=True)
    img.colorspace_settings.name = 'Non-Color'
    img.pixels.foreach_set(rgba[::-1].ravel())
    return img


def prepare_scene(W, H, device='CPU'):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = 'CYCLES'
    sc.cycles.samples = 1
    sc.render.resolution_x, sc.render.resolution_y = W, H
    sc.render.resolution_percentage = 100
    exr_output(sc, device)
    sc.render.film_transparent = True
    return sc


def exr_output(sc, device='CPU'):
    """Scene-linear float output: 32-bit EXR, Standard view transform, the given
    compositor device."""
    sc.render.image_settings.file_format = 'OPEN_EXR'
    sc.render.image_settings.color_depth = '32'
    sc.render.image_settings.exr_codec = 'ZIP'
    sc.view_settings.view_transform = 'Standard'
    sc.render.compositor_device = device


def render_channels(sc, tree, out_socket, sources):
    """Render once per group of at most 3 scalar ``sources`` (output sockets;
    R, G and B: the alpha of a render is not a plain channel) and return them as (H, W) float32 arrays, rows top-down."""
    res = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(0, len(sources), 3):
            chunk = sources[k:k + 3]
            comb = tree.nodes.new('CompositorNodeCombineColor')
            for i, s in enumerate(chunk):
                tree.links.new(s, comb.inputs[i])
            comb.inputs[3].default_value = 1.0
            tree.links.new(comb.outputs[0], out_socket)
            sc.render.filepath = os.path.join(tmp, "c%d.exr" % k)
            bpy.ops.render.render(write_still=True)
            ch, _ = exr.read_channels(sc.render.filepath)
            keys = sorted(ch)   # A, B, G, R
            by = {key.rpartition(".")[2]: ch[key] for key in keys}
            for i, c in enumerate("RGBA"[:len(chunk)]):
                res.append(by[c])
            tree.nodes.remove(comb)
    return res


def evaluate(group_name, inputs, outputs, *, size, device='CPU', values=None, params=None,
             camera=False):
    """Outputs of the group ``group_name`` (built with ``params`` in a fresh
    file, with a camera at the world origin looking down -Z when ``camera``) fed with ``inputs`` ({socket name: array}) and
    ``values`` ({socket name: number}); ``outputs`` names the outputs, a
    vector output as ``"Name.x"`` / ``"Name.y"`` / ``"Name.z"``, a colour's
    channel as ``"Name.R"`` .. ``"Name.A"``. Returns
    {name: (H, W) float32}."""
    W, H = size
    sc = prepare_scene(W, H, device)
    if camera:
        cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        sc.collection.objects.link(cam)
        sc.camera = cam
    from expressive_addon.blender.nodes import node_builder
    group = node_builder.ensure_group(group_name, params=params)
    tree, out, _ = compat.ensure_compositor_tree(sc)
    for n in [n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers']:
        tree.nodes.remove(n)
    node = tree.nodes.new('CompositorNodeGroup')
    node.node_tree = group
    for name, arr in inputs.items():
        im = tree.nodes.new('CompositorNodeImage')
        im.image = image_from_array("in_" + name, arr)
        tree.links.new(im.outputs["Image"], node.inputs[name])
    for name, v in (values or {}).items():
        node.inputs[name].default_value = v
    sources = []
    seps = {}
    for name in outputs:
        base, _, comp = name.partition(".")
        sock = node.outputs[base]
        if comp:
            colour = comp in "RGBA"
            key = (base, colour)
            if key not in seps:
                seps[key] = tree.nodes.new('CompositorNodeSeparateColor' if colour else 'ShaderNodeSeparateXYZ')
                tree.links.new(sock, seps[key].inputs[0])
            sock = seps[key].outputs[("RGBA" if colour else "xyz").index(comp)]
        sources.append(sock)
    planes = render_channels(sc, tree, out.inputs[0], sources)
    return dict(zip(outputs, planes))


# --------------------------------------------------------------------------
# rendered scenes with light passes (the deferred styles)


def _exact_passes(sc, engine, size, samples):
    """Render settings under which the light passes multiply back to Combined in
    Cycles (no denoising, a 0.01 px pixel filter), a grey-blue world, EXR output."""
    sc.render.engine = compat.normalise_engine(engine)
    sc.render.resolution_x, sc.render.resolution_y = size
    sc.render.resolution_percentage = 100
    sc.render.filter_size = 0.01
    sc.cycles.filter_width = 0.01
    sc.cycles.samples = samples
    sc.cycles.use_denoising = False
    compat.set_eevee_samples(sc, 4)
    world = bpy.data.worlds.new("World")
    sc.world = world
    compat.ensure_node_tree(world).nodes["Background"].inputs["Color"].default_value = (0.2, 0.25, 0.3, 1)
    exr_output(sc)
    return sc


def lit_glossy_sphere(engine):
    """A sphere with a glossy orange material, a sun and a grey-blue world, 48x36,
    whose light passes multiply back exactly (Cycles: no denoising, 0.01 px filter)."""
    sc = reset()
    add_camera(sc, 'PERSP')
    sphere = add_sphere(sc)
    add_light(sc)
    mat = bpy.data.materials.new("Glossy")
    bsdf = compat.ensure_node_tree(mat).nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (0.7, 0.4, 0.2, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.3
    sphere.data.materials.append(mat)
    return _exact_passes(sc, engine, (48, 36), 4)


#: Sphere centres (column, row) of :func:`mirror_glass_row` at 64x32, 10 px per unit.
MIRROR_GLASS_CENTRES = {"diffuse": (12, 16), "mirror": (32, 16), "glass": (52, 16)}


def mirror_glass_row(engine):
    """A diffuse orange sphere, a mirror and a glass sphere in a row over a lit
    ground plane, a sun and a grey-blue world, orthographic, 64x32 (10 px per unit;
    :data:`MIRROR_GLASS_CENTRES`), passes that multiply back exactly in Cycles."""
    sc = reset()
    add_camera(sc, 'ORTHO', ortho_scale=6.4)
    looks = {"diffuse": {"Base Color": (0.8, 0.35, 0.1, 1.0), "Roughness": 0.6},
             "mirror": {"Base Color": (0.95, 0.95, 0.95, 1.0), "Metallic": 1.0, "Roughness": 0.02},
             "glass": {"Base Color": (1.0, 1.0, 1.0, 1.0), "Roughness": 0.0, "IOR": 1.45,
                       "Transmission Weight": 1.0}}
    for name, (col, _row) in MIRROR_GLASS_CENTRES.items():
        obj = add_sphere(sc, radius=0.9, location=((col - 32) / 10.0, 0.0, 0.0), name=name)
        mat = bpy.data.materials.new(name)
        bsdf = compat.ensure_node_tree(mat).nodes.get("Principled BSDF")
        for k, v in looks[name].items():
            bsdf.inputs[k].default_value = v
        obj.data.materials.append(mat)
    bpy.ops.mesh.primitive_plane_add(size=40.0, location=(0.0, 0.0, -1.5))
    add_light(sc)
    return _exact_passes(sc, engine, (64, 32), 8)


def two_lamps_sphere(colour_left, left_angle=-0.8, style='MEAN_CURVATURE_CARTOON', **settings):
    """An orthographic sphere lit by two suns, ``colour_left`` from the left (tilted
    by ``left_angle``) and blue from the right, 48x36 in Cycles, set up with the
    deferred ``style`` (``settings``: more ``scene.expressive`` values).
    Returns ``(scene, setup result)``."""
    sc = reset()
    add_camera(sc, 'ORTHO')
    add_sphere(sc)
    for name, colour, angle in (("Left", colour_left, left_angle), ("Right", (0.1, 0.2, 1.0), 0.8)):
        lamp = bpy.data.objects.new(name, bpy.data.lights.new(name, 'SUN'))
        lamp.data.color = colour
        lamp.data.energy = 3.0
        lamp.rotation_euler = (0.0, angle, 0.0)
        sc.collection.objects.link(lamp)
    sc.render.engine = 'CYCLES'
    sc.cycles.samples = 4
    sc.cycles.use_denoising = False
    sc.render.resolution_x, sc.render.resolution_y = 48, 36
    exr_output(sc)
    sc.expressive.deferred_style = style
    sc.expressive.iterations = 2
    for k, v in settings.items():
        setattr(sc.expressive, k, v)
    return sc, setup.setup(sc)


def read_rgb(sc, tree, out, colour_socket):
    sep = tree.nodes.new('CompositorNodeSeparateColor')
    tree.links.new(colour_socket, sep.inputs[0])
    planes = render_channels(sc, tree, out.inputs[0], [sep.outputs[i] for i in range(3)])
    tree.nodes.remove(sep)
    return np.dstack(planes)


def rl_socket(rl, name):
    """Render Layers output ``name`` (a 5.x pass name, or ``(5.x name, 4.5 name)``), or None."""
    if isinstance(name, tuple):
        return compat.render_pass(rl, *name)
    for flag, name5, name4 in setup.LIGHT_PASSES:
        if name5 == name:
            return compat.render_pass(rl, name5, name4)
    return rl.outputs.get(name)


def read_passes(sc, tree, out, rl, names):
    """``{key: (H, W, 3)}`` of the Render Layers passes ``names`` ({key: pass name, as
    :func:`rl_socket` takes}) that the view layer has. Measured on 5.2: the first render
    that reads a light pass just turned on can return it about 300x too bright in the
    written EXR (later renders of the same scene are right), so one render comes first."""
    read_rgb(sc, tree, out, rl_socket(rl, "Diffuse Direct"))
    got = {}
    for key, name in names.items():
        s = rl_socket(rl, name)
        if s is not None:
            got[key] = read_rgb(sc, tree, out, s)
    return got


# --------------------------------------------------------------------------
# a saved file rendered in a process without the add-on


_RENDER_SCRIPT = r"""
import sys, bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[-2])
sc = bpy.context.scene
assert "expressive_addon" not in sys.modules
if sys.argv[-1] == "animation":
    bpy.ops.render.render(animation=True)
else:
    sc.render.filepath = sys.argv[-1]
    bpy.ops.render.render(write_still=True)
print("RENDERED", "expressive_addon" in sys.modules)
"""


def read_exr_rgb(path):
    """The R, G and B planes of a written EXR as (H, W, 3), rows top-down."""
    ch, _ = exr.read_channels(str(path))
    by = {k.rpartition(".")[2]: v for k, v in ch.items()}
    return np.dstack([by[c] for c in "RGB"])


def render_still(sc, path):
    """Blender's own render of ``sc`` written to the 32-bit EXR ``path``, read back (RGB)."""
    sc.render.image_settings.file_format = 'OPEN_EXR'
    sc.render.image_settings.color_depth = '32'
    sc.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return read_exr_rgb(path)


def render_without_addon(blend, what, tmp_path):
    """Render ``blend`` in a fresh Python that never imports the add-on: to the
    file ``what``, or its animation where ``what`` is "animation"."""
    script = tmp_path / "render.py"
    script.write_text(_RENDER_SCRIPT)
    env = dict(os.environ, PYTHONPATH="")
    r = subprocess.run([sys.executable, str(script), str(blend), str(what)], capture_output=True,
                       text=True, timeout=300, cwd=str(tmp_path), env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "RENDERED False" in r.stdout
    return r
