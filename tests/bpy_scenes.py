"""Small scenes built in tests, and their analytic passes."""

import math  # noqa: F401

import bpy
import numpy as np


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def add_camera(scene, projection='ORTHO', location=(0, 0, 5), rotation=(0, 0, 0), ortho_scale=3.0,
               lens=50.0):
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = location
    cam.rotation_euler = rotation
    cam.data.type = projection
    cam.data.ortho_scale = ortho_scale
    cam.data.lens = lens
    cam.data.sensor_fit = 'HORIZONTAL'
    scene.camera = cam
    return cam


def add_sphere(scene, radius=1.0, location=(0, 0, 0), pass_index=1, name="Sphere"):
    import bmesh
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=128, v_segments=64, radius=radius)
    bm.to_mesh(me)
    bm.free()
    for poly in me.polygons:
        poly.use_smooth = True
    ob = bpy.data.objects.new(name, me)
    scene.collection.objects.link(ob)
    ob.location = location
    ob.pass_index = pass_index
    return ob


def add_light(scene):
    light = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    scene.collection.objects.link(light)
    light.rotation_euler = (0.5, 0.3, 0.0)
    return light


def analytic_sphere(passes, cam_distance=5.0, radius=1.0):
    """Per-pixel (depth, camera-space normal, hit) of a sphere centred on the view axis."""
    cam = passes.camera
    w_full, h_full = cam.full_size
    x0, y0, w, h = cam.region
    cols = np.arange(x0, x0 + w) + 0.5
    rows = np.arange(y0, y0 + h) + 0.5
    ndc_x = (cols / w_full) * 2 - 1
    ndc_y = 1 - (rows / h_full) * 2
    X, Y = np.meshgrid(ndc_x / cam.projection_matrix[0, 0], ndc_y / cam.projection_matrix[1, 1])
    c = np.array([0, 0, -cam_distance])  # sphere centre in camera space
    if cam.projection == 'ORTHO':
        # ray: (X, Y, 0) + t (0, 0, -1)
        r2 = radius ** 2 - X ** 2 - Y ** 2
        hit = r2 > 0
        t = cam_distance - np.sqrt(np.where(hit, r2, 0))
        P = np.stack([X, Y, -t], axis=2)
    else:
        d = np.stack([X, Y, -np.ones_like(X)], axis=2)
        a = (d * d).sum(2)
        b = -2 * (d * c).sum(2)
        cc = (c * c).sum() - radius ** 2
        disc = b * b - 4 * a * cc
        hit = disc > 0
        t = (-b - np.sqrt(np.where(hit, disc, 0))) / (2 * a)  # depth along the view axis (d.z = -1)
        P = d * t[..., None]
    n = (P - c) / radius
    return t, n, hit


def emission_probe(obj, group, output, inputs=None, name="Probe"):
    """Give ``obj`` a material that emits the group's ``output`` (scalar or colour) unchanged.

    With :func:`raw_output` on the scene, the rendered beauty equals that
    value: a way to read node-group results per pixel.
    """
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    g = nt.nodes.new('ShaderNodeGroup')
    g.node_tree = group
    for key, value in (inputs or {}).items():
        g.inputs[key].default_value = value
    em = nt.nodes.new('ShaderNodeEmission')
    out = nt.nodes.new('ShaderNodeOutputMaterial')
    nt.links.new(g.outputs[output], em.inputs['Color'])
    nt.links.new(em.outputs[0], out.inputs['Surface'])
    obj.data.materials.clear()
    obj.data.materials.append(mat)
    return mat


def raw_output(scene):
    """Render settings under which a pixel's value is exactly the emitted value."""
    scene.view_settings.view_transform = 'Standard'
    scene.view_settings.look = 'None'
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.film_transparent = True
    scene.cycles.filter_width = 0.01
    scene.cycles.use_denoising = False
    if scene.world is not None:
        scene.world = None


def cycles_sphere(size=(64, 48), samples=2, denoise=False, seed=1, world=(0.3, 0.3, 0.35)):
    """A perspective camera on a lit sphere, rendered by Cycles on the CPU at
    ``size`` and ``samples`` (no adaptive sampling), a plain grey-blue world,
    the Standard view transform and the CPU compositor."""
    from expressive_addon.blender import compat
    sc = reset()
    add_camera(sc, 'PERSP')
    add_sphere(sc)
    add_light(sc)
    sc.render.engine = 'CYCLES'
    sc.cycles.samples = samples
    sc.cycles.use_adaptive_sampling = False
    sc.cycles.use_denoising = denoise
    sc.cycles.seed = seed
    sc.render.resolution_x, sc.render.resolution_y = size
    sc.render.resolution_percentage = 100
    sc.world = bpy.data.worlds.new("World")
    compat.ensure_node_tree(sc.world).nodes["Background"].inputs["Color"].default_value = tuple(world) + (1,)
    sc.view_settings.view_transform = 'Standard'
    sc.render.compositor_device = 'CPU'
    return sc
