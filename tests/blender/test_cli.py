"""python -m expressive_addon render: input checks, frame-by-frame output, resumable, deterministic."""

import os
import subprocess
import sys

import bpy
import pytest

from bpy_scenes import reset, add_camera, add_sphere, add_light

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "expressive_addon", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def save_scene(path, camera=True, engine='CYCLES', movie=False):
    """A 32x24, 1-sample Cycles scene (frames 1-3, the sphere moving), saved to ``path``."""
    scene = reset()
    if camera:
        add_camera(scene)
    sphere = add_sphere(scene)
    add_light(scene)
    for f, x in ((1, -0.5), (3, 0.5)):
        sphere.location.x = x
        sphere.keyframe_insert("location", index=0, frame=f)
    scene.render.engine = engine
    scene.render.resolution_x, scene.render.resolution_y = 32, 24
    scene.render.resolution_percentage = 100
    # Determinism: no burnt-in stamp and no varying metadata (date, render time).
    r = scene.render
    for name in [p.identifier for p in r.bl_rna.properties if p.identifier.startswith("use_stamp")]:
        setattr(r, name, False)
    scene.cycles.samples = 1
    scene.cycles.seed = 0
    scene.cycles.use_animated_seed = False
    scene.cycles.use_denoising = False
    scene.frame_start, scene.frame_end = 1, 3
    if movie:
        im = scene.render.image_settings
        if hasattr(im, "media_type"):
            im.media_type = 'VIDEO'
        im.file_format = 'FFMPEG'
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return str(path)


@pytest.fixture(scope="module")
def blend(tmp_path_factory):
    return save_scene(tmp_path_factory.mktemp("cli") / "tiny.blend")


def frames_in(folder):
    return sorted(os.listdir(folder)) if os.path.isdir(folder) else []


def read(folder):
    return {n: open(os.path.join(folder, n), "rb").read() for n in frames_in(folder)}


@pytest.mark.parametrize("case", ["missing", "not_blend", "reversed", "letters", "no_camera",
                                  "engine", "unwritable"])
def test_bad_input_exits_2_and_writes_nothing(case, blend, tmp_path):
    out = tmp_path / "out"
    frames, path, expect = "1-3", blend, None
    if case == "missing":
        path, expect = tmp_path / "nope.blend", "does not exist"
    elif case == "not_blend":
        path = tmp_path / "scene.txt"
        path.write_text("hello")
        expect = "not a .blend"
    elif case == "reversed":
        frames, expect = "5-2", "5-2"
    elif case == "letters":
        frames, expect = "x", "'x'"
    elif case == "no_camera":
        path, expect = save_scene(tmp_path / "nocam.blend", camera=False), "no active camera"
    elif case == "engine":
        path, expect = save_scene(tmp_path / "wb.blend", engine='BLENDER_WORKBENCH'), "Workbench"
    elif case == "unwritable":
        blocker = tmp_path / "a_file"
        blocker.write_text("")
        out, expect = blocker / "out", "cannot write into the output folder"
    r = run_cli("render", path, "--frames", frames, "--output", out)
    assert r.returncode == 2, r.stdout + r.stderr
    assert expect in r.stderr, r.stderr
    assert not os.path.exists(out)
    assert "frame 1 (" not in r.stdout


def test_renders_frames_skips_existing_and_splits_deterministically(blend, tmp_path):
    one, split = tmp_path / "one", tmp_path / "split"
    r = run_cli("render", blend, "--frames", "1-3", "--output", one)
    assert r.returncode == 0, r.stdout + r.stderr
    assert frames_in(one) == ["frame_0001.png", "frame_0002.png", "frame_0003.png"]
    for i, f in enumerate((1, 2, 3), 1):
        assert "frame %d (%d/3) ... " % (f, i) in r.stdout
    assert "Expressive:" not in r.stderr, r.stderr  # the descriptor refresh ran without a problem
    assert not [n for n in os.listdir(one) if ".partial" in n]
    first = read(one)
    assert first["frame_0001.png"] != first["frame_0003.png"]  # the sphere moves

    # A farm split: two processes, same bytes.
    for frames in ("1-2", "3-3"):
        r = run_cli("render", blend, "--frames", frames, "--output", split)
        assert r.returncode == 0, r.stdout + r.stderr
    assert read(split) == first

    # Existing frames are kept without --overwrite, rendered again with it.
    stamp = os.path.getmtime(one / "frame_0002.png")
    os.utime(one / "frame_0002.png", (stamp - 100, stamp - 100))
    r = run_cli("render", blend, "--frames", "2", "--output", one)
    assert r.returncode == 0 and "skipped" in r.stdout, r.stdout + r.stderr
    assert os.path.getmtime(one / "frame_0002.png") == stamp - 100
    r = run_cli("render", blend, "--frames", "2", "--output", one, "--overwrite")
    assert r.returncode == 0 and "frame 2 (1/1) ... " in r.stdout, r.stdout + r.stderr
    assert os.path.getmtime(one / "frame_0002.png") != stamp - 100
    assert read(one) == first


def test_movie_format_becomes_png_and_overrides_apply(tmp_path):
    path = save_scene(tmp_path / "movie.blend", movie=True)
    out = tmp_path / "out"
    r = run_cli("render", path, "--frames", "1", "--output", out, "--resolution-percentage", "50",
                "--engine", "cycles", "--samples", "1")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "movie format" in r.stdout and "PNG" in r.stdout
    assert frames_in(out) == ["frame_0001.png"]
    img = bpy.data.images.load(str(out / "frame_0001.png"))
    assert tuple(img.size) == (16, 12)
    bpy.data.images.remove(img)


def test_help_works():
    r = run_cli("render", "--help")
    assert r.returncode == 0 and "--frames" in r.stdout and "Exit codes" in r.stdout


def test_render_with_a_preset_draws_lines_and_splits_byte_identically(tmp_path):
    """--preset gives the scene line layers; frames go through the lines stage."""
    import bpy
    from bpy_scenes import reset, add_camera, add_sphere, add_light
    scene = reset()
    add_camera(scene)
    add_sphere(scene)
    add_light(scene)
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 2
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.frame_start, scene.frame_end = 1, 2
    blend = tmp_path / "s.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    whole, split = tmp_path / "whole", tmp_path / "split"
    base = [sys.executable, "-m", "expressive_addon", "render", str(blend), "--preset",
            "Minimal noir"]
    for out, frames in ((whole, "1-2"), (split, "1"), (split, "2")):
        res = subprocess.run(base + ["--output", str(out), "--frames", frames], cwd=ROOT,
                             env=dict(os.environ, PYTHONPATH=ROOT), capture_output=True,
                             text=True, timeout=600)
        assert res.returncode == 0, res.stderr[-3000:]
        assert "preset 'Minimal noir': 1 line layer(s), style MINIMAL" in res.stdout
    names = sorted(os.listdir(whole))
    assert names == ["frame_0001.png", "frame_0002.png", "lines_Contours.0001.png",
                     "lines_Contours.0002.png"]
    for n in names:
        assert (whole / n).read_bytes() == (split / n).read_bytes(), n
    res = subprocess.run(base[:-1] + ["No such look", "--output", str(tmp_path / "x")], cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=ROOT), capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 2 and "no preset named 'No such look'" in res.stderr
    assert not (tmp_path / "x").exists() or not os.listdir(tmp_path / "x")
