"""The descriptor on rendered passes, its images, and its EXR AOVs."""

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.passes_io import exr, export, images, passes
from expressive_addon.core import aov, descriptor  # noqa: E402

EXACT = descriptor_frames.DescriptorSettings(foreshortening=1.0, iterations=0, units='WORLD')


@pytest.mark.render
@pytest.mark.parametrize("engine", ['CYCLES', 'EEVEE'])
@pytest.mark.parametrize("projection", ['ORTHO', 'PERSP'])
def test_rendered_sphere_mean_curvature_is_one_over_r(sphere_scene, engine, projection):
    scene = sphere_scene(projection, engine, size=(128, 96))
    p = passes.render_passes(scene, samples=1)
    desc = descriptor_frames.compute(p, EXACT)
    h, w = p.shape
    centre = desc.mean[h // 2 - 2:h // 2 + 2, w // 2 - 2:w // 2 + 2]
    assert np.all(desc.valid[h // 2 - 2:h // 2 + 2, w // 2 - 2:w // 2 + 2])
    # Unit sphere: H = 1/r = 1 per world unit, convex positive.
    assert np.median(centre) == pytest.approx(1.0, rel=0.10)
    assert not desc.valid[~p.coverage].any()


@pytest.mark.render
def test_compute_descriptor_operator_fills_images(registered, sphere_scene):
    scene = sphere_scene('ORTHO', 'CYCLES')
    user = bpy.data.images.new("Expressive Curvature", 4, 4)  # the user's own image
    st = scene.expressive
    st.samples = 1
    st.foreshortening, st.iterations, st.units = 1.0, 0, 'PIXEL'
    assert bpy.ops.expressive.compute_descriptor() == {'FINISHED'}
    assert tuple(user.size) == (4, 4), "the user's image must not be overwritten"
    own = [i for i in bpy.data.images if i.get(images.OWNER_KEY)]
    names = sorted(i.get(images.OWNER_KEY) for i in own)
    assert names == sorted(descriptor_frames.IMAGE_NAMES.values())
    curv = next(i for i in own if i.get(images.OWNER_KEY) == "Expressive Curvature")
    assert curv.is_float and curv.colorspace_settings.name == 'Non-Color'
    assert tuple(curv.size) == (64, 48)
    a = images.image_to_array(curv)
    # Sphere of radius 1 in an ortho frame of 3 units over 64 px: r = 21.33 px.
    assert np.median(a[22:26, 30:34, 2]) == pytest.approx(3.0 / 64, rel=0.1)
    # Running it again updates the same images instead of making new ones.
    n_images = len(bpy.data.images)
    assert bpy.ops.expressive.compute_descriptor() == {'FINISHED'}
    assert len(bpy.data.images) == n_images


@pytest.mark.render
def test_export_with_descriptor_aovs(sphere_scene, tmp_path):
    scene = sphere_scene('PERSP', 'CYCLES')
    written, _, _ = export.export_frames(scene, [1], str(tmp_path), samples=1, descriptor=EXACT)
    layers, meta = exr.read_layers(written[0])
    desc = aov.descriptor_from_layers(layers)
    assert meta["descriptor"]["units"] == 'WORLD'
    p = passes.Passes.load(written[0])
    again = descriptor_frames.compute(p, EXACT)
    assert np.array_equal(again.k1, desc.k1) and np.array_equal(again.dir1, desc.dir1)
    # Channel names as outside compositors see them.
    channels, _ = exr.read_channels(written[0])
    assert {"k1.V", "dir1.X", "dir1.Y", "mean_curvature.V", "normal.Z", "depth.Z"} <= set(channels)
    assert os.listdir(tmp_path) == ["passes.0001.exr"]


def test_importance_image_missing_is_a_clear_error(sphere_scene):
    scene = sphere_scene('ORTHO', 'CYCLES', size=(16, 12))
    p = passes.render_passes(scene, samples=1)
    bad = descriptor_frames.DescriptorSettings(importance_mode='IMAGE')
    with pytest.raises(ValueError, match="no importance image"):
        descriptor_frames.compute(p, bad)


@pytest.mark.render
def test_gpu_backend_matches_numpy_on_rendered_passes(sphere_scene):
    scene = sphere_scene('PERSP', 'CYCLES')
    p = passes.render_passes(scene, samples=1)
    # the gpu module runs the explicit steps: compare with the explicit reference
    s = descriptor_frames.DescriptorSettings(foreshortening=0.4, iterations=10)
    ref, used_np, _ = descriptor_frames.compute_with_report(p, s, backend='NUMPY')
    ref = descriptor.compute(p.normal, p.depth, foreshortening=0.4, iterations=10, method="explicit")
    gpu, used, msg = descriptor_frames.compute_with_report(p, s, backend='GPU')
    assert used_np == 'NUMPY' and msg
    if used != 'GPU':
        pytest.skip("no GPU context here: " + msg)
    assert np.array_equal(gpu.valid, ref.valid)
    scale = np.abs(ref.k1).max()
    assert np.abs(gpu.mean - ref.mean).max() <= 1e-3 * scale
    assert np.median(np.abs(gpu.k1 - ref.k1)) <= 1e-5 * scale
