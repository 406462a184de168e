"""Per-frame descriptor written during Blender's own animation render."""

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import expressive_addon  # noqa: E402
from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.passes_io import exr, passes
from expressive_addon.blender.pipeline import render_hooks
from expressive_addon.core import aov  # noqa: E402

from bpy_scenes import reset, add_camera, add_sphere, add_light  # noqa: E402


@pytest.fixture
def scene(tmp_path):
    expressive_addon.register()
    sc = reset()
    add_camera(sc)
    add_sphere(sc)
    add_light(sc)
    sc.render.engine = 'CYCLES'
    sc.cycles.samples = 1
    sc.render.resolution_x, sc.render.resolution_y = 32, 24
    sc.frame_start, sc.frame_end = 1, 2
    sc.render.filepath = str(tmp_path / "render" / "frame_####")
    sc.expressive.output_dir = str(tmp_path / "expressive")
    yield sc
    expressive_addon.unregister()


@pytest.mark.render
def test_animation_render_writes_descriptor_per_frame(scene, tmp_path):
    st = scene.expressive
    st.descriptor_on_render = True
    st.iterations = 3
    assert render_hooks.check_render_setup(scene)  # PNG output, no passes: not ready
    assert bpy.ops.expressive.setup_render_output() == {'FINISHED'}
    assert render_hooks.check_render_setup(scene) == []
    bpy.ops.render.render(animation=True)
    out = sorted(os.listdir(tmp_path / "expressive"))
    assert out == ["descriptor.0001.exr", "descriptor.0002.exr"]
    path = str(tmp_path / "expressive" / "descriptor.0002.exr")
    layers, meta = exr.read_layers(path)
    desc = aov.descriptor_from_layers(layers)
    assert meta["descriptor"]["iterations"] == 3 and meta["frame"] == 2
    again = descriptor_frames.compute(passes.Passes.load(path),
                                      descriptor_frames.DescriptorSettings.from_scene(scene))
    assert np.array_equal(desc.mean, again.mean)
    assert desc.valid.sum() > 50 and np.median(desc.mean[desc.valid & (desc.conductance > 0.9)]) > 0


@pytest.mark.render
def test_wrong_output_format_reports_and_render_completes(scene, tmp_path, capsys):
    scene.expressive.descriptor_on_render = True
    scene.render.image_settings.file_format = 'PNG'
    bpy.ops.render.render(animation=True)
    assert sorted(os.listdir(tmp_path / "render")) == ["frame_0001.png", "frame_0002.png"]
    assert not (tmp_path / "expressive").exists()
    assert "descriptor of frame 1 not written" in capsys.readouterr().out


def test_hook_off_by_default_and_unregistered(scene):
    assert scene.expressive.descriptor_on_render is False
    assert render_hooks._on_render_write in bpy.app.handlers.render_write
