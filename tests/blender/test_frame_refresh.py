"""Per-frame descriptor refresh during an animation render (frame_refresh)."""

import os
import threading
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import expressive_addon  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.passes_io import exr, images, raster
from expressive_addon.blender.pipeline import frame_refresh
from expressive_addon.blender.nodes import node_builder

from bpy_scenes import (  # noqa: E402
    reset, add_camera, add_sphere, add_light, emission_probe, raw_output)

FRAMES = (1, 2, 3)


@pytest.fixture
def scene(tmp_path):
    expressive_addon.register()
    sc = reset()
    add_camera(sc, 'PERSP')
    ob = add_sphere(sc)
    add_light(sc)
    # The sphere moves and grows: each frame has its own per-pixel curvature.
    for frame, x, s in ((1, -0.35, 0.8), (3, 0.35, 1.15)):
        ob.location = (x, 0.1 * x, 0.0)
        ob.scale = (s, s, s)
        ob.keyframe_insert("location", frame=frame)
        ob.keyframe_insert("scale", frame=frame)
    compat.set_keyframe_interpolation(ob, 'LINEAR')
    # The camera moves too: in a render handler only the evaluated camera is
    # at the frame (the original object keeps its last evaluated matrix).
    cam = sc.camera
    for frame, y in ((1, -0.15), (3, 0.15)):
        cam.location = (0.0, y, 5.0)
        cam.keyframe_insert("location", frame=frame)
    compat.set_keyframe_interpolation(cam, 'LINEAR')
    sc.render.engine = compat.CYCLES
    sc.cycles.samples = 1
    sc.render.resolution_x, sc.render.resolution_y = 32, 24
    sc.render.resolution_percentage = 100
    sc.frame_start, sc.frame_end = FRAMES[0], FRAMES[-1]
    sc.render.filepath = str(tmp_path / "frame_####")
    compat.set_multilayer_exr(sc.render.image_settings)
    sc.expressive.iterations = 4
    emission_probe(ob, node_builder.ensure_group("Expressive Descriptor"), "Mean")
    raw_output(sc)
    sc.frame_set(1)
    yield sc
    expressive_addon.unregister()


def _descriptor_at(scene, frame):
    scene.frame_set(frame)
    p = raster.raster_passes(scene)
    return descriptor_frames.compute(p, descriptor_frames.DescriptorSettings.from_scene(scene),
                                     backend='NUMPY')


def _combined(path):
    channels, _header = exr.read_channels(path)
    key = next(k for k in channels if k.endswith(".Combined.R"))
    return channels[key], channels[key[:-1] + "A"]


@pytest.mark.render
def test_each_frame_renders_with_its_own_descriptor(scene, tmp_path):
    scene.expressive.refresh_descriptor = True
    bpy.ops.render.render(animation=True)
    assert frame_refresh.last_problem() == ""
    assert frame_refresh.refreshed_frames() == list(FRAMES)

    expected = {f: _descriptor_at(scene, f) for f in FRAMES}
    for f in FRAMES:
        mean, alpha = _combined(str(tmp_path / ("frame_%04d.exr" % f)))
        d = expected[f]
        # Interior pixels: the probe emits the Mean read at window coordinates.
        inner = d.valid & (d.conductance > 0.9) & (alpha > 0.999)
        assert inner.sum() > 40, f
        scale = float(np.abs(d.mean[inner]).max())
        err = np.abs(mean[inner] - d.mean[inner])
        assert err.max() <= 1e-4 * scale, (f, err.max(), scale)
        if f > FRAMES[0]:
            prev = expected[f - 1]
            both = inner & prev.valid
            # The previous frame's descriptor is clearly not what was rendered.
            assert np.median(np.abs(mean[both] - prev.mean[both])) > 100 * err.max() + 1e-4 * scale

    # The images left behind describe the last frame.
    img = images.find_own_image(descriptor_frames.IMAGE_NAMES["curvature"])
    assert img[frame_refresh.FRAME_KEY] == FRAMES[-1]
    last = expected[FRAMES[-1]]
    stored = images.image_to_array(img)[..., 2]
    assert np.allclose(stored, last.mean, rtol=0, atol=1e-7)


@pytest.mark.render
def test_toggle_off_does_nothing(scene, tmp_path):
    # A descriptor computed once, at frame 1 (what Compute Descriptor leaves).
    first = _descriptor_at(scene, 1)
    descriptor_frames.store_images(first)
    scene.frame_set(1)
    assert scene.expressive.refresh_descriptor is False
    bpy.ops.render.render(animation=True)
    assert frame_refresh.refreshed_frames() == []
    img = images.find_own_image(descriptor_frames.IMAGE_NAMES["curvature"])
    assert frame_refresh.FRAME_KEY not in img
    # The last frame rendered with the stale frame-1 descriptor: the control
    # for the test above.
    mean, alpha = _combined(str(tmp_path / "frame_0003.exr"))
    inner = first.valid & (first.conductance > 0.9) & (alpha > 0.999)
    assert inner.sum() > 20
    assert np.abs(mean[inner] - first.mean[inner]).max() <= 1e-6


def test_viewport_frame_changes_are_left_alone(scene):
    scene.expressive.refresh_descriptor = True
    for f in FRAMES:
        scene.frame_set(f)  # a viewport depsgraph: no refresh
    assert frame_refresh.refreshed_frames() == []
    assert images.find_own_image(descriptor_frames.IMAGE_NAMES["curvature"]) is None


def test_render_thread_reports_once_and_does_not_touch_the_gpu(scene, monkeypatch, capsys):
    scene.expressive.refresh_descriptor = True
    calls = []
    monkeypatch.setattr(frame_refresh, "refresh", lambda *a: calls.append(a))
    fake = types.SimpleNamespace(mode='RENDER')  # what a render's handler gets
    errors = []

    def run():
        try:
            for _ in range(3):
                frame_refresh._frame_change_post(scene, fake)
        except Exception as exc:  # the handler must never raise
            errors.append(exc)

    th = threading.Thread(target=run)
    th.start()
    th.join()
    assert errors == [] and calls == []
    assert "interface" in frame_refresh.last_problem()
    assert capsys.readouterr().err.count("cannot run in a render started from the interface") == 1
    # On the main thread the same call refreshes.
    frame_refresh._frame_change_post(scene, fake)
    assert len(calls) == 1


def test_errors_are_reported_not_raised(scene, monkeypatch, capsys):
    scene.expressive.refresh_descriptor = True

    def boom(*_a):
        raise RuntimeError("no GPU here")

    monkeypatch.setattr(raster, "raster_passes", boom)
    fake = types.SimpleNamespace(mode='RENDER')
    frame_refresh._frame_change_post(scene, fake)
    frame_refresh._frame_change_post(scene, fake)
    assert "no GPU here" in frame_refresh.last_problem()
    assert capsys.readouterr().err.count("no GPU here") == 1
    assert frame_refresh._state["busy"] is False


def test_apparent_relief_descriptor_is_not_refreshed(scene, monkeypatch):
    scene.expressive.refresh_descriptor = True
    scene.expressive.descriptor_type = 'HYBRID'
    calls = []
    monkeypatch.setattr(frame_refresh, "refresh", lambda *a: calls.append(a))
    frame_refresh._frame_change_post(scene, types.SimpleNamespace(mode='RENDER'))
    assert calls == [] and "Apparent Relief" in frame_refresh.last_problem()


def test_handlers_registered_once_and_gone_after_unregister(scene):
    expressive_addon.unregister()
    expressive_addon.register()  # registering again leaves one copy
    for name, fn in frame_refresh.HANDLERS:
        ours = [h for h in getattr(bpy.app.handlers, name) if frame_refresh._ours(h, fn.__name__)]
        assert len(ours) == 1, name
    expressive_addon.unregister()
    for name, fn in frame_refresh.HANDLERS:
        assert not [h for h in getattr(bpy.app.handlers, name)
                    if frame_refresh._ours(h, fn.__name__)], name
    assert not frame_refresh.handler_installed()
    expressive_addon.register()  # the fixture unregisters


_CLI = r"""
import sys
sys.path[:0] = [{root!r}]
import bpy
import expressive_addon
from expressive_addon.blender import compat
from expressive_addon.blender.pipeline import frame_refresh
expressive_addon.register()
before = compat.gpu_is_initialised()
bpy.ops.wm.open_mainfile(filepath={blend!r})  # as blender -b file.blend -a does
after_load = compat.gpu_is_initialised()
bpy.ops.render.render(animation=True)
print("RESULT", before, after_load, frame_refresh.refreshed_frames(),
      repr(frame_refresh.last_problem()))
"""


@pytest.mark.render
def test_saved_file_with_toggle_on_refreshes_in_a_fresh_process(scene, tmp_path):
    """The ``blender -b file.blend -a`` path: the GPU must be started before the render."""
    import subprocess
    import sys
    scene.expressive.refresh_descriptor = True
    blend = str(tmp_path / "anim.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend, check_existing=False)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = subprocess.run([sys.executable, "-c", _CLI.format(root=root, blend=blend)],
                         capture_output=True, text=True, timeout=300)
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("RESULT")), None)
    assert line is not None, out.stdout[-2000:] + out.stderr[-2000:]
    assert line == "RESULT False True %s ''" % list(FRAMES), line
    for f in FRAMES:
        assert os.path.exists(str(tmp_path / ("frame_%04d.exr" % f)))
