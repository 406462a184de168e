"""The Export Passes operator, registered as the add-on registers it."""

import os

import pytest

bpy = pytest.importorskip("bpy")


from bpy_scenes import reset, add_camera, add_sphere  # noqa: E402


@pytest.mark.render
def test_export_passes_operator_range(registered, tmp_path):
    scene = reset()
    add_camera(scene)
    add_sphere(scene)
    scene.render.engine = 'CYCLES'
    scene.render.resolution_x, scene.render.resolution_y = 16, 12
    scene.frame_start, scene.frame_end = 3, 5
    st = scene.expressive
    st.output_dir = str(tmp_path)
    st.frames = 'RANGE'
    st.samples = 1
    assert bpy.ops.expressive.export_passes() == {'FINISHED'}
    assert sorted(os.listdir(tmp_path)) == ["passes.0003.exr", "passes.0004.exr", "passes.0005.exr"]


def test_export_passes_operator_reports_bad_folder(registered, tmp_path):
    scene = reset()
    add_camera(scene)
    blocker = tmp_path / "file"
    blocker.write_text("")
    scene.expressive.output_dir = str(blocker / "x")
    # In background mode an ERROR report surfaces as RuntimeError carrying the message.
    with pytest.raises(RuntimeError, match="cannot write into the output folder"):
        bpy.ops.expressive.export_passes()
    assert not (tmp_path / "x").exists()


def test_operator_poll_needs_camera(registered):
    reset()
    assert not bpy.ops.expressive.export_passes.poll()
