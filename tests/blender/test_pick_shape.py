"""Pick Shape: a pixel's curvatures raise the relief map at its shape (thesis 3.1, 5.1.1)."""

import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.passes_io import images, passes
from expressive_addon.blender.shading import materials, relief_maps, shape_picking
from expressive_addon.blender.nodes import node_builder
from expressive_addon.core import relief_paint  # noqa: E402

from bpy_scenes import reset  # noqa: E402

W, H = 64, 48
CENTRE = (W // 2, H // 2)      # pixel (x, y), origin bottom-left: the sphere's centre
ALPHA = 12.0                   # on the group node: tanh(12 / 21.3 px) ~ 0.5, mid-domain
RADIUS = 0.15


@pytest.fixture
def sphere(registered, sphere_scene):
    """The rendered sphere's descriptor in the images, the sphere active with a Relief
    Map material whose group reads the Saddle preset (0 on the sphere's umbilic shape)."""
    scene = sphere_scene('ORTHO', 'CYCLES', size=(W, H))
    p = passes.render_passes(scene, samples=1)
    desc = descriptor_frames.compute(p, descriptor_frames.DescriptorSettings())
    descriptor_frames.store_images(desc)
    obj = bpy.data.objects["Sphere"]
    bpy.context.view_layer.objects.active = obj
    (mat,) = materials.apply_style(obj, "RELIEF_MAP")
    node = mat.node_tree.nodes["Expressive Relief Map"]
    node.inputs["Curvature Scale"].default_value = ALPHA
    saddle = relief_maps.relief_map_image("saddle")
    relief_maps.use_image("Expressive Relief Map", saddle)
    return types.SimpleNamespace(scene=scene, desc=desc, obj=obj, node=node, saddle=saddle)


def _map(img):
    return images.image_to_array(img, channel=0)


def _k_at(px, py):
    curv = images.image_to_array(images.find_own_image("Expressive Curvature"))
    return float(curv[H - 1 - py, px, 0]), float(curv[H - 1 - py, px, 1])


def _far(shape, x, y, radius=RADIUS):
    xs, ys = relief_paint.texel_centres(shape)
    X, Y = xs[None, :], ys[:, None]
    return (((X - x) ** 2 + (Y - y) ** 2 >= radius ** 2) &
            ((X - y) ** 2 + (Y - x) ** 2 >= radius ** 2))


@pytest.mark.render
def test_pick_at_the_sphere_centre_raises_its_shape(sphere):
    before = _map(sphere.saddle)
    k1, k2 = _k_at(*CENTRE)
    assert k1 == pytest.approx(k2, rel=0.2) and k1 == pytest.approx(3.0 / W, rel=0.2)
    x, y = relief_paint.shape_at(k1, k2, ALPHA)
    assert 0.3 < y <= x < 0.7                       # convex umbilic, on the diagonal
    r, c = relief_paint.texel_at(before.shape, x, y)
    assert before[r, c] < 0.05                      # saddle map: not selected yet

    # Default image: what the active material's group reads; default alpha: its node.
    assert bpy.ops.expressive.pick_shape(pixel_x=CENTRE[0], pixel_y=CENTRE[1]) == {'FINISHED'}
    after = _map(sphere.saddle)
    assert after[r, c] > 0.9
    far = _far(before.shape, x, y)
    assert far.sum() > 0.9 * far.size
    np.testing.assert_array_equal(after[far], before[far])
    np.testing.assert_allclose(after, relief_paint.raise_shape(before, x, y, radius=RADIUS),
                               atol=1e-6)
    np.testing.assert_allclose(after, after[::-1, ::-1].T, atol=1e-6)   # still symmetric
    rgba = images.image_to_array(sphere.saddle)
    np.testing.assert_array_equal(rgba[..., 1], rgba[..., 0])
    assert np.all(rgba[..., 3] == 1.0)
    # The group now gives the sphere's shape a high relief value; far shapes kept.
    assert sphere.saddle.get(relief_maps.MODIFIED_KEY)

    # An edited preset survives even a reset of the presets.
    relief_maps.ensure_presets(reset=True)
    np.testing.assert_array_equal(_map(sphere.saddle), after)

    # Lower takes it back down, at the same place.
    assert bpy.ops.expressive.pick_shape(pixel_x=CENTRE[0], pixel_y=CENTRE[1], lower=True) == \
        {'FINISHED'}
    lowered = _map(sphere.saddle)
    assert lowered[r, c] < 0.05
    np.testing.assert_array_equal(lowered[far], before[far])


@pytest.mark.render
def test_pick_with_given_image_and_scale(sphere, tmp_path):
    flat = relief_maps.relief_map_image("flat")         # ours, not read by the group
    before, saddle_before = _map(flat), _map(sphere.saddle)
    k1, k2 = _k_at(CENTRE[0] + 3, CENTRE[1] - 2)
    x, y = relief_paint.shape_at(k1, k2, 4.0)
    assert bpy.ops.expressive.pick_shape(pixel_x=CENTRE[0] + 3, pixel_y=CENTRE[1] - 2,
                                         image=flat.name, curvature_scale=4.0, radius=0.3,
                                         amount=0.5) == {'FINISHED'}
    np.testing.assert_allclose(_map(flat), relief_paint.raise_shape(
        before, x, y, radius=0.3, amount=0.5), atol=1e-6)
    np.testing.assert_array_equal(_map(sphere.saddle), saddle_before)
    # The edit is in the packed copy: it survives save and reload.
    edited = _map(flat)
    path = str(tmp_path / "picked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    img = images.find_own_image(relief_maps.relief_image_name("flat"))
    np.testing.assert_array_equal(_map(img), edited)
    assert img.get(relief_maps.MODIFIED_KEY)


@pytest.mark.render
def test_only_our_maps_or_the_groups_image_are_edited(sphere):
    user = bpy.data.images.new("My Map", 16, 16, float_buffer=True)
    user.pixels.foreach_set(np.full(16 * 16 * 4, 0.25, np.float32))
    with pytest.raises(RuntimeError, match="your image.*left alone"):
        bpy.ops.expressive.pick_shape(pixel_x=CENTRE[0], pixel_y=CENTRE[1], image=user.name)
    assert np.all(_map(user) == 0.25)
    with pytest.raises(RuntimeError, match="not a relief map"):
        bpy.ops.expressive.pick_shape(pixel_x=CENTRE[0], pixel_y=CENTRE[1],
                                      image=relief_maps.xtoon_image_name("hard"))
    with pytest.raises(RuntimeError, match="no image named"):
        bpy.ops.expressive.pick_shape(pixel_x=CENTRE[0], pixel_y=CENTRE[1], image="Nope")
    # Once the group reads the user's map, picking edits it (that is the point), unmarked.
    relief_maps.use_image("Expressive Relief Map", user)
    assert bpy.ops.expressive.pick_shape(pixel_x=CENTRE[0], pixel_y=CENTRE[1]) == {'FINISHED'}
    k1, k2 = _k_at(*CENTRE)
    x, y = relief_paint.shape_at(k1, k2, ALPHA)
    np.testing.assert_allclose(_map(user), relief_paint.raise_shape(
        np.full((16, 16), 0.25, np.float32), x, y), atol=1e-6)
    assert user.get(relief_maps.MODIFIED_KEY) is None and user.get(images.OWNER_KEY) is None


@pytest.mark.render
def test_undo_reverts_a_pick_in_a_packed_map(sphere):
    name, before = sphere.saddle.name, _map(sphere.saddle)
    bpy.ops.ed.undo_push(message="before the pick")
    # EXEC_DEFAULT with undo=True: pushes an undo step as the UI does.
    assert bpy.ops.expressive.pick_shape('EXEC_DEFAULT', True, pixel_x=CENTRE[0],
                                         pixel_y=CENTRE[1]) == {'FINISHED'}
    after = _map(bpy.data.images[name])
    assert not np.array_equal(after, before)
    # The map is read by the sphere's material: Blender alone would keep showing the
    # pick after undo; the add-on's undo handler re-reads it from its packed data.
    bpy.ops.ed.undo()
    np.testing.assert_array_equal(_map(bpy.data.images[name]), before)
    bpy.ops.ed.redo()
    np.testing.assert_array_equal(_map(bpy.data.images[name]), after)


def test_restore_if_stale_takes_back_an_unpacked_edit():
    reset()
    img = bpy.data.images.new("Unpacked Map", 8, 8, float_buffer=True)
    img.pixels.foreach_set(np.full(8 * 8 * 4, 0.25, np.float32))
    before, after = shape_picking.edit_map(img, 0.2, 0.1, radius=0.5)
    assert img.packed_file is None and not np.array_equal(after, before)
    assert shape_picking.restore_if_stale(img.name, before, after)
    np.testing.assert_array_equal(_map(img), before)
    assert np.all(images.image_to_array(img)[..., 3] == 0.25)       # alpha kept
    # Pixels that changed since (painted, or restored by undo) are left alone.
    assert not shape_picking.restore_if_stale(img.name, before, after)
    assert not shape_picking.restore_if_stale("No Such Image", before, after)


@pytest.mark.render
def test_background_and_outside_pixels_are_refused(sphere):
    before = _map(sphere.saddle)
    with pytest.raises(RuntimeError, match="background"):
        bpy.ops.expressive.pick_shape(pixel_x=0, pixel_y=0)
    with pytest.raises(RuntimeError, match="outside the descriptor image"):
        bpy.ops.expressive.pick_shape(pixel_x=W, pixel_y=0)
    np.testing.assert_array_equal(_map(sphere.saddle), before)
    assert sphere.saddle.get(relief_maps.MODIFIED_KEY) is None


def test_missing_descriptor_is_a_clear_error(registered):
    reset()
    with pytest.raises(RuntimeError, match="run Compute Descriptor first"):
        bpy.ops.expressive.pick_shape(pixel_x=3, pixel_y=3)
    # Nothing was made or edited.
    assert images.find_own_image(relief_maps.relief_image_name(relief_maps.DEFAULT_RELIEF)) is None


def test_default_scale_without_material_is_the_groups_default():
    defn = node_builder.load_definitions()["Expressive Relief Map"]
    default = next(i["default"] for i in defn["inputs"] if i["name"] == "Curvature Scale")
    assert shape_picking.default_curvature_scale(None) == default


def test_pixel_mapping(sphere_scene):
    assert shape_picking.uv_to_pixel(0.0, 0.0, W, H) == (0, 0)
    assert shape_picking.uv_to_pixel(0.5, 0.5, W, H) == (W // 2, H // 2)
    assert shape_picking.uv_to_pixel(0.9999, 0.9999, W, H) == (W - 1, H - 1)
    assert shape_picking.uv_to_pixel(1.0, 0.5, W, H) is None
    assert shape_picking.uv_to_pixel(0.5, -0.01, W, H) is None
    # Image Editor: View2D view coordinates are the image's normalised coordinates.
    view2d = types.SimpleNamespace(region_to_view=lambda x, y: (x / 200.0, y / 100.0))
    assert shape_picking.image_editor_uv(types.SimpleNamespace(view2d=view2d), 50, 25) == \
        (0.25, 0.25)
    # Camera view: the camera frame fills a region of the same aspect.
    scene = sphere_scene('PERSP', 'CYCLES', size=(W, H))
    cam = scene.camera
    rw, rh = 10 * W, 10 * H
    matrix = cam.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=rw, y=rh)
    rv3d = types.SimpleNamespace(view_perspective='CAMERA',
                                 perspective_matrix=matrix @ cam.matrix_world.inverted())
    region = types.SimpleNamespace(width=rw, height=rh)
    u, v = shape_picking.camera_view_uv(region, rv3d, scene, rw * 0.25, rh * 0.75)
    assert (u, v) == (pytest.approx(0.25, abs=1e-4), pytest.approx(0.75, abs=1e-4))
    rv3d.view_perspective = 'PERSP'
    assert shape_picking.camera_view_uv(region, rv3d, scene, 1, 1) is None
