"""The live viewport descriptor (blender/pipeline/viewport.py), tested without a window.

Views are given as explicit matrices and sizes; the raster and the writes run
offscreen through the ``gpu`` module (Mesa software GL here). Sizes are tiny.

Reference: the NumPy descriptor of the *same view* at the *same pixel*:
- exactly (float32 rounding) from the view's own raster passes, with the
  view's scaled settings (the computation and write path);
- within 1e-3 of the largest |mean| on the inner pixels from Cycles' passes
  of a camera placed at that view, read back through a material that samples
  the images at the Window coordinate, as the styles do (the end-to-end path;
  test_raster measured raster vs Cycles at 2.1e-4).
"""


import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import mathutils  # noqa: E402

from expressive_addon.blender import compat
from expressive_addon.blender.pipeline import frame_refresh, viewport
from expressive_addon.blender.passes_io import images, passes, raster
from expressive_addon.blender.shading import materials
from expressive_addon.blender.nodes import node_builder
from expressive_addon.core import camera as core_camera  # noqa: E402
from expressive_addon.core import descriptor as core_descriptor  # noqa: E402

from bpy_scenes import reset, add_camera, add_sphere, add_light  # noqa: E402

RENDER = (64, 48)        # the scene's render size
VIEW = (96, 64)          # the 3D view's region: not the render size, not its aspect


def _saddle(scene, a=0.45, n=48):
    """z = a (x^2 - y^2) on [-1, 1]^2, smooth shaded."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=n, y_subdivisions=n, size=2.0)
    ob = bpy.context.object
    ob.name = "Saddle"
    me = ob.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    co[:, 2] = a * (co[:, 0] ** 2 - co[:, 1] ** 2)
    me.vertices.foreach_set("co", co.ravel())
    me.update()
    for p in me.polygons:
        p.use_smooth = True
    ob.pass_index = 1
    return ob


def _scene(shape):
    scene = reset()
    add_camera(scene, 'PERSP')                   # the render camera, on +Z
    ob = add_sphere(scene) if shape == "sphere" else _saddle(scene)
    add_light(scene)
    scene.render.engine = compat.normalise_engine('CYCLES')
    scene.render.resolution_x, scene.render.resolution_y = RENDER
    scene.render.resolution_percentage = 100
    viewport.reset()
    return scene, ob


def _look_at(eye, target=(0.0, 0.0, 0.0)):
    """4x4 world-to-view of an eye at ``eye`` looking at ``target`` (z up)."""
    eye = mathutils.Vector(eye)
    rot = (mathutils.Vector(target) - eye).to_track_quat('-Z', 'Y').to_matrix().to_4x4()
    world = mathutils.Matrix.Translation(eye) @ rot
    return np.linalg.inv(np.array(world, dtype=np.float64))


def _projection(kind, size, lens=40.0, ortho_scale=3.2):
    return core_camera.projection_matrix(
        kind, lens=lens, sensor_width=36.0, sensor_height=24.0, sensor_fit='AUTO',
        ortho_scale=ortho_scale, shift_x=0.0, shift_y=0.0, clip_start=0.1, clip_end=100.0,
        width=size[0], height=size[1])


def _image_planes():
    """What the materials read: top-down (H, W, 4) arrays of the three data images."""
    return {k: images.image_to_array(viewport._image(k)) for k in viewport.DATA_KEYS}


def _numpy_of(p, scene, scale):
    st = scene.expressive if hasattr(scene, "expressive") else None
    iters = viewport.scaled_iterations(st.iterations if st else 10, scale)
    fs = st.foreshortening if st else 0.4
    return core_descriptor.compute(p.normal, p.depth, foreshortening=fs, iterations=iters,
                                   pixel_size=None if abs(scale - 1) < 1e-9 else 1.0 / scale)


def _descriptor_reader():
    """A material that outputs what the styles read: Mean and Valid as AOVs."""
    mat = bpy.data.materials.new("read descriptor")
    compat.ensure_node_tree(mat)
    nt = mat.node_tree
    grp = nt.nodes.new('ShaderNodeGroup')
    grp.node_tree = node_builder.ensure_group("Expressive Descriptor")
    node_builder.bind_images()
    for name, out in (("xr_mean", "Mean"), ("xr_valid", "Valid")):
        aov = nt.nodes.new('ShaderNodeOutputAOV')
        aov.aov_name = name
        nt.links.new(grp.outputs[out], aov.inputs["Value"])
    return mat


# --------------------------------------------------------------------------
# The value a material reads at a pixel = the NumPy descriptor of that view


@pytest.mark.parametrize("shape", ["sphere", "saddle"])
@pytest.mark.parametrize("kind", ["PERSP", "ORTHO"])
def test_view_descriptor_is_the_numpy_descriptor_of_that_view(registered, shape, kind):
    scene, _ob = _scene(shape)
    view = _look_at((3.0, -4.0, 2.5))
    proj = _projection(kind, VIEW)
    dg = bpy.context.evaluated_depsgraph_get()
    rep = viewport.refresh_view(scene, dg, view, proj, *VIEW)
    assert rep.status == 'LIVE', rep.message
    assert (rep.width, rep.height) == VIEW
    s = VIEW[1] / RENDER[1]
    assert rep.scale == pytest.approx(s)
    assert rep.iterations == round(scene.expressive.iterations * s * s)
    assert viewport.images_source() == 'viewport'
    planes = _image_planes()
    assert planes["curvature"].shape == (VIEW[1], VIEW[0], 4)
    ref = _numpy_of(rep.passes, scene, s)
    assert ref.valid.sum() > 500
    assert np.array_equal(planes["singular"][..., 3] > 0.5, ref.valid)
    scale = np.abs(ref.mean[ref.valid]).max()
    for ch, key in enumerate(("k1", "k2", "mean")):
        err = np.abs(planes["curvature"][..., ch] - getattr(ref, key)).max()
        assert err <= 1e-5 * scale + 1e-7, (key, err, scale)
    # The camera's view is not this one: the descriptor differs from the camera's.
    cam = frame_refresh.raster.raster_passes(scene, dg)
    assert cam.shape != rep.passes.shape


@pytest.mark.render
@pytest.mark.parametrize("shape", ["sphere", "saddle"])
def test_material_reads_the_view_descriptor_at_each_pixel(shape):
    """End to end: Cycles renders a camera placed at the view; a material samples the images
    at Window, as the styles do; its AOV equals the NumPy descriptor of Cycles' own passes."""
    scene, _ob = _scene(shape)
    scene.cycles.filter_width = 0.01             # one sample at the pixel centre
    eye = (3.0, -4.0, 2.5)
    view = _look_at(eye)
    lens = 40.0
    proj = _projection('PERSP', VIEW, lens=lens)
    rep = viewport.refresh_view(scene, bpy.context.evaluated_depsgraph_get(), view, proj, *VIEW,
                                render_size=RENDER)
    assert rep.status == 'LIVE', rep.message
    vcam = bpy.data.objects.new("ViewCam", bpy.data.cameras.new("ViewCam"))
    scene.collection.objects.link(vcam)
    vcam.matrix_world = mathutils.Matrix(np.linalg.inv(view).tolist())
    vcam.data.lens, vcam.data.sensor_width, vcam.data.sensor_fit = lens, 36.0, 'AUTO'
    vcam.data.clip_start, vcam.data.clip_end = 0.1, 100.0
    scene.camera = vcam
    c = passes.render_passes(scene, engine='CYCLES', samples=1, resolution=VIEW,
                             aovs={"xr_mean": 'VALUE', "xr_valid": 'VALUE'},
                             material_override=_descriptor_reader())
    assert np.allclose(c.camera.projection_matrix, proj, atol=1e-6)
    ref = _numpy_of(c, scene, VIEW[1] / RENDER[1])
    read_mean, read_valid = c.aovs["xr_mean"], c.aovs["xr_valid"]
    desc = rep.descriptor
    inner = ref.valid & desc.valid & (ref.conductance > 0.9) & (desc.conductance > 0.9) \
        & (read_valid > 0.5)
    assert inner.sum() > 400
    scale = np.abs(ref.mean[inner]).max()
    assert scale > 0
    err = np.abs(read_mean[inner] - ref.mean[inner])
    assert err.max() <= 1e-3 * scale, (err.max(), scale)
    # And the material read exactly what the viewport wrote.
    assert np.abs(read_mean[inner] - desc.mean[inner]).max() <= 1e-5 * scale


# --------------------------------------------------------------------------
# Refresh on change only


def _view_info(view, proj, size, key=("area", "region"), shading='MATERIAL'):
    return viewport.ViewInfo(key, np.array(view), np.array(proj), size[0], size[1], shading)


def test_refresh_follows_a_move_and_nothing_else(registered):
    scene, ob = _scene("sphere")
    materials.apply_style(ob, "RELIEF_MAP")
    view, proj = _look_at((0.0, -5.0, 1.0)), _projection('PERSP', VIEW)
    v = _view_info(view, proj, VIEW)
    assert viewport.note_view(v, now=10.0)
    dg = bpy.context.evaluated_depsgraph_get()
    rep, wait = viewport.tick(scene, dg, now=10.0)
    assert rep is not None and rep.status == 'LIVE' and wait is None
    before = _image_planes()["curvature"][..., 2].copy()

    def redraw_and_tick(now):
        """The view is drawn again (Blender redraws it after any change), then the timer."""
        changed = viewport.note_view(v, now=now)
        out = viewport.tick(scene, bpy.context.evaluated_depsgraph_get(), now=now)
        assert viewport.choose_owner(now=now) is not None
        return changed, out

    # Nothing changed: the same view drawn again, the timer called again: no refresh.
    assert redraw_and_tick(11.0) == (False, (None, None))
    bpy.context.view_layer.update()              # a depsgraph update with nothing in it
    assert redraw_and_tick(12.0) == (False, (None, None))

    # Only our own image writes: no refresh either (no loop).
    viewport.write_images(rep.descriptor)
    bpy.context.view_layer.update()
    assert redraw_and_tick(13.0) == (False, (None, None))
    assert viewport.images_source() == 'viewport'

    # The object moves: the depsgraph handler flags it, the next tick refreshes.
    ob.location.x += 0.4
    bpy.context.view_layer.update()
    assert viewport._state["dirty"]
    changed, (rep2, _) = redraw_and_tick(14.0)
    assert not changed and rep2 is not None and rep2.status == 'LIVE'
    after = _image_planes()["curvature"][..., 2]
    assert not np.array_equal(before, after)
    dg = bpy.context.evaluated_depsgraph_get()
    fresh = raster.raster_view(dg, viewport.view_camera(view, proj, *VIEW))
    ref = _numpy_of(fresh, scene, VIEW[1] / RENDER[1])
    assert np.array_equal(_image_planes()["singular"][..., 3] > 0.5, ref.valid)
    assert np.abs(after - ref.mean).max() <= 1e-5 * np.abs(ref.mean).max()
    assert redraw_and_tick(15.0) == (False, (None, None))
    # The view leaves Material Preview: nobody owns the images, the camera's come back.
    viewport.note_view(_view_info(view, proj, VIEW, shading='SOLID'), now=16.0)
    assert viewport.tick(scene, bpy.context.evaluated_depsgraph_get(), now=16.0) == (None, None)
    assert viewport.images_source() == "camera"


def test_throttle_and_view_change(registered):
    scene, ob = _scene("sphere")
    materials.apply_style(ob, "XTOON")
    proj = _projection('PERSP', VIEW)
    dg = bpy.context.evaluated_depsgraph_get()
    viewport.note_view(_view_info(_look_at((0, -5, 1)), proj, VIEW), now=100.0)
    rep, _ = viewport.tick(scene, dg, now=100.0)
    assert rep.status == 'LIVE'
    # The view turns right after: dirty, but the throttle makes the timer wait.
    assert viewport.note_view(_view_info(_look_at((1, -5, 1)), proj, VIEW), now=100.01)
    rep2, wait = viewport.tick(scene, dg, now=100.01)
    assert rep2 is None and wait > 0
    rep3, _ = viewport.tick(scene, dg, now=100.01 + wait + 1e-3)
    assert rep3 is not None and rep3.status == 'LIVE'
    # Resize: a new size is a change; the images follow it, in place.
    small = (40, 30)
    img = viewport._image("curvature")
    viewport.note_view(_view_info(_look_at((1, -5, 1)), _projection('PERSP', small), small),
                       now=200.0)
    rep4, _ = viewport.tick(scene, dg, now=200.0)
    assert rep4.status == 'LIVE' and tuple(viewport._image("curvature").size) == small
    assert viewport._image("curvature") == img   # same datablock: no shader rebuilt
    # While a render runs nothing is written.
    viewport._state["rendering"] = True
    viewport.note_view(_view_info(_look_at((2, -5, 1)), proj, VIEW), now=300.0)
    assert viewport.tick(scene, dg, now=300.0) == (None, 0.5)
    viewport._state["rendering"] = False


# --------------------------------------------------------------------------
# Which view owns the images


def test_owner_rules():
    viewport.reset()
    m, p = np.eye(4), _projection('PERSP', (10, 10))
    big = viewport.ViewInfo(("a", 1), m, p, 800, 600, 'MATERIAL')
    small = viewport.ViewInfo(("a", 2), m, p, 400, 300, 'RENDERED')
    solid = viewport.ViewInfo(("a", 3), m + 1, p, 1600, 1200, 'SOLID')
    quad = viewport.ViewInfo(("a", 4), m + 2, p, 1600, 1200, 'MATERIAL', quad_side=True)
    zero = viewport.ViewInfo(("a", 5), m + 3, p, 0, 0, 'MATERIAL')
    for v in (big, small, solid, quad, zero):
        viewport.note_view(v, now=1.0)
    assert viewport.choose_owner(now=1.0) is big          # tie: the largest
    moved = viewport.ViewInfo(("a", 2), m * 2, p, 400, 300, 'RENDERED')
    viewport.note_view(moved, now=1.5)
    assert viewport.choose_owner(now=1.5).key == ("a", 2)  # the one navigated last
    viewport.note_view(solid, now=1.6)
    viewport.note_view(quad, now=1.6)
    assert viewport.choose_owner(now=1.6).key == ("a", 2)  # Solid and quad sides never own
    assert viewport.choose_owner(now=1.5 + viewport.FORGET_S + 1) is None  # none drawn lately


def test_scale_rules_and_camera_frame():
    assert viewport.view_scale(1080, 1080) == 1.0
    assert viewport.view_scale(540, 1080) == 0.5
    assert viewport.view_scale(900, 1080, camera_frame_px=270) == 0.25   # camera view
    assert viewport.scaled_iterations(10, 1.0) == 10
    assert viewport.scaled_iterations(10, 0.5) == 2            # reach ~ sqrt(steps): s^2
    assert viewport.scaled_iterations(10, 2.0) == 40
    # Camera view exactly at render size: the frame spans the region's height.
    scene, _ob = _scene("sphere")
    cam = scene.camera
    cd = cam.data
    proj = core_camera.projection_matrix(
        cd.type, lens=cd.lens, sensor_width=cd.sensor_width, sensor_height=cd.sensor_height,
        sensor_fit=cd.sensor_fit, ortho_scale=cd.ortho_scale, shift_x=0, shift_y=0,
        clip_start=cd.clip_start, clip_end=cd.clip_end, width=RENDER[0], height=RENDER[1])
    mw = np.array(cam.matrix_world)
    corners = [(mw @ np.array([*c, 1.0]))[:3] for c in cd.view_frame(scene=scene)]
    h = viewport.camera_frame_height(proj @ np.linalg.inv(mw), corners, RENDER[1])
    assert h == pytest.approx(RENDER[1], rel=1e-6)
    # A view drawn twice as large (zoomed region): twice the pixels.
    assert viewport.camera_frame_height(proj @ np.linalg.inv(mw), corners, 2 * RENDER[1]) == \
        pytest.approx(2 * RENDER[1], rel=1e-6)


# --------------------------------------------------------------------------
# Renders get the camera descriptor back


def test_render_gets_the_camera_descriptor_back(registered):
    scene, ob = _scene("sphere")
    dg = bpy.context.evaluated_depsgraph_get()
    frame_refresh.refresh(scene, dg)                 # the camera descriptor, at render size
    cam_planes = _image_planes()
    assert viewport.images_source() == 'camera'
    rep = viewport.refresh_view(scene, dg, _look_at((3, -4, 2)), _projection('PERSP', VIEW),
                                *VIEW)
    assert rep.status == 'LIVE' and viewport.images_source() == 'viewport'
    assert tuple(viewport._image("curvature").size) == VIEW
    # A render started on the main thread (F12 keys, operators, scripts, -b): the
    # render_init handler restores the camera's images before anything renders.
    scene.render.engine = compat.WORKBENCH
    bpy.ops.render.render()
    assert viewport.images_source() == 'camera'
    back = _image_planes()
    for k in viewport.DATA_KEYS:
        assert np.array_equal(back[k], cam_planes[k]), k
    assert not viewport._state["rendering"] and viewport._state["dirty"]
    # Without a kept copy, release rasters the camera at render size.
    viewport.refresh_view(scene, dg, _look_at((3, -4, 2)), _projection('PERSP', VIEW), *VIEW)
    viewport._kept.clear()
    assert viewport.release(scene) == 'raster'
    assert tuple(viewport._image("curvature").size) == RENDER
    assert viewport.images_source() == 'camera'


# --------------------------------------------------------------------------
# Bad input


def test_region_of_size_zero(registered):
    scene, _ob = _scene("sphere")
    dg = bpy.context.evaluated_depsgraph_get()
    for w, h in ((0, 0), (0, 64), (96, 0)):
        rep = viewport.refresh_view(scene, dg, np.eye(4), _projection('PERSP', VIEW), w, h)
        assert rep.status == 'SKIPPED' and "no pixels" in rep.message
    assert viewport._image("curvature") is None      # nothing written


def test_view_with_no_meshes(registered):
    scene = reset()
    add_camera(scene, 'PERSP')
    add_light(scene)
    scene.render.resolution_x, scene.render.resolution_y = RENDER
    viewport.reset()
    dg = bpy.context.evaluated_depsgraph_get()
    rep = viewport.refresh_view(scene, dg, _look_at((0, -5, 0)), _projection('PERSP', VIEW), *VIEW)
    assert rep.status == 'EMPTY' and "no surface" in rep.message
    # Written, all invalid (no stale values left), never NaN.
    planes = _image_planes()
    assert not (planes["singular"][..., 3] > 0.5).any()
    assert np.isfinite(planes["curvature"]).all()


def test_over_the_triangle_budget_is_skipped_with_a_report(registered):
    scene, ob = _scene("sphere")
    materials.apply_style(ob, "MINIMAL")
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=708, y_subdivisions=708, size=2.0)
    dg = bpy.context.evaluated_depsgraph_get()
    assert viewport.count_triangles(dg) > 1_000_000
    viewport.note_view(_view_info(_look_at((0, -5, 1)), _projection('PERSP', VIEW), VIEW),
                       now=1.0)
    rep, _wait = viewport.tick(scene, dg, now=1.0)
    assert rep.status == 'SKIPPED' and "over the budget" in rep.message
    assert rep.triangles > 1_000_000
    assert viewport._image("curvature") is None      # nothing half-written
    line = viewport.status_line(scene)
    assert "paused" in line and "1.0M triangles" in line, line
    scene.expressive.viewport_triangle_budget = 0    # no limit: it refreshes (slowly)
    rep = viewport.refresh_view(scene, dg, _look_at((0, -5, 1)), _projection('PERSP', (32, 24)),
                                32, 24)
    assert rep.status == 'LIVE', rep.message


def test_no_gpu_backend(registered, monkeypatch):
    scene, _ob = _scene("sphere")
    dg = bpy.context.evaluated_depsgraph_get()

    def no_gpu(_dg):
        raise raster.RasterError("no GPU backend (test)")
    monkeypatch.setattr(raster, "_ensure_gpu", no_gpu)
    rep = viewport.refresh_view(scene, dg, _look_at((0, -5, 1)), _projection('PERSP', VIEW), *VIEW)
    assert rep.status == 'ERROR' and "no GPU" in rep.message
    assert viewport._image("curvature") is None
    viewport._state["last"] = rep
    assert viewport.status_line(scene).startswith("Viewport: camera descriptor (no GPU")


def test_handlers_registered_and_removed():
    import expressive_addon
    names = [fn.__name__ for _l, fn in viewport.HANDLERS]

    def ours():
        return sorted(fn.__name__ for l, _f in viewport.HANDLERS
                      for fn in getattr(bpy.app.handlers, l)
                      if getattr(fn, "__module__", "") == viewport.__name__)
    expressive_addon.register()
    try:
        assert ours() == sorted(names)
        assert not bpy.app.timers.is_registered(viewport._timer)   # armed only when dirty
    finally:
        expressive_addon.unregister()
    assert ours() == []


# --------------------------------------------------------------------------
# Edit mode, and what the draw handler records


def test_edit_mode_rasters_the_edited_mesh(registered):
    import bmesh
    scene, ob = _scene("sphere")
    bpy.context.view_layer.objects.active = ob
    view, proj = _look_at((0, -5, 0)), _projection('ORTHO', VIEW, ortho_scale=4.0)
    dg = bpy.context.evaluated_depsgraph_get()
    r0 = viewport.refresh_view(scene, dg, view, proj, *VIEW)
    bpy.ops.object.mode_set(mode='EDIT')
    try:
        bm = bmesh.from_edit_mesh(ob.data)
        for v in bm.verts:
            v.co *= 1.4
        bmesh.update_edit_mesh(ob.data)
        bpy.context.view_layer.update()
        assert viewport._state["dirty"] or not viewport._state["views"]
        dg = bpy.context.evaluated_depsgraph_get()
        r1 = viewport.refresh_view(scene, dg, view, proj, *VIEW)
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')
    assert r0.status == r1.status == 'LIVE'
    # The edited (larger) sphere covers more pixels, and curves less per pixel.
    assert r1.passes.coverage.sum() > 1.5 * r0.passes.coverage.sum()
    inner0 = r0.descriptor.valid & (r0.descriptor.conductance > 0.9)
    inner1 = r1.descriptor.valid & (r1.descriptor.conductance > 0.9)
    assert np.median(r1.descriptor.mean[inner1]) < np.median(r0.descriptor.mean[inner0])


class _Obj:
    """A stand-in for Blender's area, region, space and region data (no window here)."""
    def __init__(self, ptr, **kw):
        self._ptr = ptr
        self.__dict__.update(kw)

    def as_pointer(self):
        return self._ptr


def test_view_from_context_records_the_region():
    scene, _ob = _scene("sphere")
    view = mathutils.Matrix(_look_at((0, -5, 1)).tolist())
    proj = mathutils.Matrix(_projection('PERSP', VIEW).tolist())

    def ctx(perspective='PERSP', quad=False, shading='MATERIAL'):
        main = _Obj(30, view_matrix=view, window_matrix=proj, perspective_matrix=proj @ view,
                    view_perspective=perspective)
        side = _Obj(31, view_matrix=view, window_matrix=proj, perspective_matrix=proj @ view,
                    view_perspective='ORTHO')
        space = _Obj(20, type='VIEW_3D', shading=_Obj(0, type=shading), region_3d=main,
                     region_quadviews=[side, side, side, main] if quad else [])
        return main, side, space

    main, side, space = ctx()
    c = _Obj(0, area=_Obj(10), region=_Obj(11, width=VIEW[0], height=VIEW[1]), space_data=space,
             region_data=main, scene=scene)
    v = viewport.view_from_context(c)
    assert v.key == (10, 11) and (v.width, v.height) == VIEW and v.eligible
    assert np.allclose(v.view_matrix, np.array(view)) and not v.quad_side
    # Quad view: a locked side quadrant never owns; the user-perspective one may.
    main, side, space = ctx(quad=True)
    c.space_data, c.region_data = space, side
    assert viewport.view_from_context(c).quad_side
    c.region_data = main
    assert not viewport.view_from_context(c).quad_side
    # Camera view: the camera frame's height in the region sets the scale.
    main, side, space = ctx(perspective='CAMERA')
    c.space_data, c.region_data = space, main
    assert viewport.view_from_context(c).camera_frame_height > 0
    # Solid shading is recorded but not eligible.
    main, side, space = ctx(shading='SOLID')
    c.space_data, c.region_data = space, main
    assert not viewport.view_from_context(c).eligible
