"""Bad input to the lines / descriptor pipeline: a clear message, and never a partial file.

What each test gives the pipeline, and what it must do:

* no camera: Render Lines refuses (poll message, or an error from its own
  checks), the render_write hook reports instead of raising; nothing written;
* an output folder that cannot be written (under a regular file; read-only
  when that blocks the current user): the message names the folder, for
  Render Lines, Export Passes, lines on render and the ``render`` command;
* a disk that fills up on the 2nd file of frame 2 (the kernel cutting
  OpenImageIO's writes short, and ENOSPC from the rename): the error reaches
  the user, no temporary file stays, every PNG there decodes, frame 1 is
  intact and a rerun finishes the range;
* Esc while frame 3 of 10 renders (the operator's own modal method, fed the
  events the window manager would feed it), and an interrupt in the middle of
  writing frame 3: frames 1-2 intact, frame 3 complete or absent, never
  truncated, no temporary file;
* a .blend saved with the add-on (line layers, settings, a styled material)
  opened and rendered by a fresh process without it: no Python error; and
  registering afterwards gives the settings back.
"""

import collections
import errno
import json
import os
import re
import resource
import signal
import subprocess
import sys
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon import cli  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.passes_io import images, passes
from expressive_addon.blender.pipeline import render_hooks
from expressive_addon.ui import line_operators  # noqa: E402
from bpy_scenes import reset, add_camera, add_sphere, add_light  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SIZE = (64, 48)
LAYER = "lines_Occluding_Contours"
PNG_END = b"IEND\xaeB`\x82"
FULL_AFTER = 256               # bytes a file may reach once the disk is "full"


# ---------------------------------------------------------------------------
# helpers

def add_layer(kind='contour', **props):
    assert bpy.ops.expressive.line_layer_add(kind=kind) == {'FINISHED'}
    st = bpy.context.scene.expressive
    layer = st.line_layers[st.line_layer_index]
    for k, v in props.items():
        setattr(layer, k, v)
    return layer


def make_scene(tmp_path, camera=True):
    """The 64x48 orthographic sphere (Cycles, 2 samples) with output into tmp_path/out."""
    scene = reset()
    if camera:
        add_camera(scene, 'ORTHO')
    add_sphere(scene)
    add_light(scene)
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 2
    scene.render.resolution_x, scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.expressive.output_dir = str(tmp_path / "out")
    return scene


def all_files(root):
    """Every file and folder under ``root`` (relative paths), links included."""
    out = set()
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            out.add(os.path.relpath(os.path.join(dirpath, n), root))
    return out


def temp_files(folder):
    """Names in ``folder`` that are leftovers of an unfinished write."""
    if not os.path.isdir(folder):
        return []
    return sorted(n for n in os.listdir(folder)
                  if n.startswith(".") or ".tmp" in n or ".partial" in n)


def assert_complete_png(path, size=SIZE):
    """``path`` is a regular file holding a whole PNG of ``size`` that decodes without error."""
    assert os.path.isfile(path) and not os.path.islink(path), path
    with open(path, "rb") as fh:
        data = fh.read()
    assert data.startswith(b"\x89PNG\r\n\x1a\n"), "%s: not a PNG (%d bytes)" % (path, len(data))
    assert data.endswith(PNG_END), "%s: truncated PNG (no IEND chunk at the end)" % path
    oiio = compat.import_oiio()
    buf = oiio.ImageBuf(path)
    px = buf.get_pixels(oiio.FLOAT)
    assert not buf.has_error, "%s: %s" % (path, buf.geterror())
    px = np.asarray(px, np.float32)
    assert px.shape[:2] == (size[1], size[0]), (path, px.shape)
    return px


def assert_every_png_complete(folder):
    names = sorted(n for n in os.listdir(folder) if n.lower().endswith(".png"))
    for n in names:
        assert_complete_png(os.path.join(folder, n))
    return names


def assert_frame_complete(folder, frame):
    comp = assert_complete_png(os.path.join(folder, "lines.%04d.png" % frame))
    layer = assert_complete_png(os.path.join(folder, "%s.%04d.png" % (LAYER, frame)))
    assert np.allclose(comp[..., 3], 1.0)                   # the render under the lines
    assert (layer[..., 3] > 0.5).sum() > 50                 # the sphere's contour is drawn


def frame_files(folder, frame):
    if not os.path.isdir(folder):
        return []
    return sorted(n for n in os.listdir(folder) if n.endswith(".%04d.png" % frame))


def read_bytes(folder, names):
    out = {}
    for n in names:
        with open(os.path.join(folder, n), "rb") as fh:
            out[n] = fh.read()
    return out


class Driver:
    """EXPRESSIVE_OT_render_lines' own methods, run outside the window manager.

    Blender does not let a script drive a modal operator, so this object
    borrows the operator's functions (``invoke`` is ``_prepare`` plus a timer;
    then ``modal`` gets TIMER events, or ESC) and collects what it reports.
    """
    _timer = None
    frames = 'SETTING'          # the operator property's default: the panel's Frames setting

    def __init__(self):
        self.reports = []

    def report(self, kind, msg):
        self.reports.append((set(kind), msg))

    def messages(self, kind):
        return [m for k, m in self.reports if kind in k]


_OT = line_operators.EXPRESSIVE_OT_render_lines
for _name in ("_prepare", "_step", "_finish", "_fail", "_stop_timer", "_progress", "STAGES",
              "execute", "modal"):
    setattr(Driver, _name, getattr(_OT, _name))


def event(kind):
    return types.SimpleNamespace(type=kind, value='PRESS')


# -- faults injected into OpenImageIO's writer ------------------------------

class _Output:
    """An OpenImageIO ImageOutput whose next file can be made to fail."""

    def __init__(self, real, fault):
        self._real, self._fault, self._name = real, fault, None

    def open(self, name, spec, *args, **kwargs):
        self._name = name
        if self._fault.get("next") == "disk_full":
            # From here on, no file of this process may grow past a few hundred
            # bytes: the kernel turns the writes of this one short, as a full disk
            # does (EFBIG for ENOSPC), and what reaches the file is truncated.
            self._fault["next"] = None
            self._fault["hit"].append(name)
            self._fault["limit"]()
        return self._real.open(name, spec, *args, **kwargs)

    def write_image(self, *args, **kwargs):
        if self._fault.get("next") == "interrupt":
            # Half of the file is on disk when the user interrupts.
            self._fault["next"] = None
            self._fault["hit"].append(self._name)
            self._real.write_image(*args, **kwargs)
            self._real.close()
            size = os.path.getsize(self._name)
            with open(self._name, "r+b") as fh:
                fh.truncate(size // 2)
            raise KeyboardInterrupt
        return self._real.write_image(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._real, name)


class _Factory:
    def __init__(self, real, fault):
        self._real, self._fault = real, fault

    def create(self, *args, **kwargs):
        out = self._real.create(*args, **kwargs)
        return None if out is None else _Output(out, self._fault)

    def __getattr__(self, name):
        return getattr(self._real, name)


class _Oiio:
    def __init__(self, real, fault):
        self._real = real
        self.ImageOutput = _Factory(real.ImageOutput, fault)

    def __getattr__(self, name):
        return getattr(self._real, name)


@pytest.fixture
def faults(monkeypatch):
    """``plan(frame, index, kind)``: the index-th file (1-based) written for ``frame`` fails.

    kind: 'disk_full' (the kernel cuts its writes short: RLIMIT_FSIZE for the
    length of that one write), 'rename' (moving it into place fails with
    ENOSPC) or 'interrupt' (KeyboardInterrupt half-way). The writes are those
    of images.write_png, the lines stage's only writer.
    """
    real_oiio = compat.import_oiio()
    fault = {"next": None, "hit": [], "plans": {}, "rename": False, "count": collections.Counter()}
    saved = {}

    def limit():
        saved["rlimit"] = resource.getrlimit(resource.RLIMIT_FSIZE)
        saved["signal"] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG, not a kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (FULL_AFTER, saved["rlimit"][1]))

    def unlimit():
        if "rlimit" in saved:
            resource.setrlimit(resource.RLIMIT_FSIZE, saved.pop("rlimit"))
            signal.signal(signal.SIGXFSZ, saved.pop("signal"))

    fault["limit"] = limit
    proxy = _Oiio(real_oiio, fault)
    monkeypatch.setattr(compat, "import_oiio", lambda: proxy)

    real_write_png = images.write_png

    def write_png(path, image):
        m = re.search(r"\.(-?\d+)\.png$", os.path.basename(path))
        frame = int(m.group(1)) if m else None
        fault["count"][frame] += 1
        kind = fault["plans"].pop((frame, fault["count"][frame]), None)
        if kind == "rename":
            fault["rename"] = True
        elif kind is not None:
            fault["next"] = kind
        try:
            return real_write_png(path, image)
        finally:
            unlimit()
            fault["next"], fault["rename"] = None, False

    monkeypatch.setattr(images, "write_png", write_png)

    real_replace = os.replace

    def replace(src, dst, *args, **kwargs):
        if fault["rename"]:
            fault["rename"] = False
            fault["hit"].append(src)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), src, None, dst)
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", replace)

    def plan(frame, index, kind):
        fault["plans"][(frame, index)] = kind

    plan.state = fault
    yield plan
    unlimit()


# ---------------------------------------------------------------------------
# 1. no camera

def test_render_lines_without_camera_refuses_and_writes_nothing(registered, tmp_path):
    scene = make_scene(tmp_path, camera=False)
    scene.expressive.lines_on_render = True
    add_layer('contour')
    before = all_files(tmp_path)
    assert not bpy.ops.expressive.render_lines.poll()
    with pytest.raises(RuntimeError, match="needs an active camera"):
        bpy.ops.expressive.render_lines()
    assert not bpy.ops.expressive.export_passes.poll()
    with pytest.raises(RuntimeError, match="needs an active camera"):
        bpy.ops.expressive.export_passes()
    # Past the poll (a script calling it, or the camera deleted meanwhile): its own checks.
    op = Driver()
    assert op.execute(bpy.context) == {'CANCELLED'}
    errors = op.messages('ERROR')
    assert len(errors) == 1 and "no active camera" in errors[0], op.reports
    assert all_files(tmp_path) == before
    assert not (tmp_path / "out").exists()


@pytest.mark.render
@pytest.mark.parametrize("toggle", ["lines_on_render", "descriptor_on_render"])
def test_render_write_without_camera_reports_instead_of_raising(registered, tmp_path, capsys, toggle):
    scene = make_scene(tmp_path)
    add_layer('contour')
    render_hooks.prepare_render_setup(scene)
    scene.render.filepath = str(tmp_path / "render" / "frame_")
    scene.frame_start = scene.frame_end = 1
    bpy.ops.render.render(animation=True)             # toggles off: Blender's frame only
    src = scene.render.frame_path(frame=1)
    assert os.path.isfile(src)
    setattr(scene.expressive, toggle, True)
    scene.camera = None
    what = "lines" if toggle == "lines_on_render" else "descriptor"

    # Blender's file is there, the camera is gone.
    capsys.readouterr()
    render_hooks._on_render_init(scene)
    render_hooks._on_render_write(scene)              # must not raise
    printed = capsys.readouterr().out
    assert re.search(r"Expressive: %s of frame 1 not written: .*camera" % what, printed), printed
    with pytest.raises(ValueError, match="camera"):
        if what == "lines":
            render_hooks.lines_for_written_frame(scene, 1)
        else:
            render_hooks.descriptor_for_written_frame(scene, 1)

    # Blender's file is missing too.
    os.remove(src)
    render_hooks._on_render_init(scene)
    render_hooks._on_render_write(scene)
    printed = capsys.readouterr().out
    assert re.search(r"Expressive: %s of frame 1 not written: " % what, printed), printed

    out = tmp_path / "out"
    assert not out.exists() or os.listdir(out) == []


# ---------------------------------------------------------------------------
# 2. an output folder that cannot be written

def _blocks_writes(folder):
    try:
        probe = os.path.join(folder, ".probe")
        os.mkdir(probe)
    except OSError:
        return True
    os.rmdir(probe)
    return False


@pytest.fixture(params=["under_a_file", "read_only"])
def unwritable(request, tmp_path):
    """An output folder that cannot be created or written; what holds it is left untouched."""
    if request.param == "under_a_file":
        blocker = tmp_path / "blocker"
        blocker.write_text("x")
        yield str(blocker / "out")
        assert blocker.read_text() == "x"
        return
    ro = tmp_path / "readonly"
    ro.mkdir()
    os.chmod(ro, 0o555)
    try:
        if not _blocks_writes(str(ro)):
            pytest.skip("a read-only folder does not stop this user (root): covered by under_a_file")
        yield str(ro / "out")
        assert os.listdir(ro) == []
    finally:
        os.chmod(ro, 0o755)


def test_unwritable_folder_render_lines_and_export_passes(registered, tmp_path, unwritable):
    scene = make_scene(tmp_path)
    add_layer('contour')
    scene.expressive.output_dir = unwritable
    before = all_files(tmp_path)
    with pytest.raises(RuntimeError) as ei:
        bpy.ops.expressive.render_lines()
    assert unwritable in str(ei.value) and "cannot write" in str(ei.value), str(ei.value)
    with pytest.raises(RuntimeError) as ei:
        bpy.ops.expressive.export_passes()
    assert unwritable in str(ei.value) and "cannot write" in str(ei.value), str(ei.value)
    assert all_files(tmp_path) == before


@pytest.mark.render
def test_unwritable_folder_lines_on_render_reports_and_render_completes(registered, tmp_path,
                                                                        unwritable, capsys):
    scene = make_scene(tmp_path)
    add_layer('contour')
    scene.expressive.output_dir = unwritable
    scene.expressive.lines_on_render = True
    render_hooks.prepare_render_setup(scene)
    scene.render.filepath = str(tmp_path / "render" / "frame_")
    scene.frame_start = scene.frame_end = 1
    capsys.readouterr()
    bpy.ops.render.render(animation=True)
    printed = capsys.readouterr().out
    assert re.search(r"lines of frame 1 not written: cannot write into the output folder %s"
                     % re.escape(repr(unwritable)), printed), printed
    assert sorted(os.listdir(tmp_path / "render")) == ["frame_0001.exr"]


def test_unwritable_folder_render_command(registered, tmp_path, unwritable, capsys):
    make_scene(tmp_path)
    blend = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    before = all_files(tmp_path)
    capsys.readouterr()
    assert cli.main(["render", blend, "--frames", "1", "--output", unwritable]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "error" in err and unwritable in err, err
    assert all_files(tmp_path) == before


# ---------------------------------------------------------------------------
# 3. the disk fills up midway

@pytest.mark.render
@pytest.mark.parametrize("kind", ["disk_full", "rename"])
def test_disk_full_on_the_second_file_of_a_frame(registered, tmp_path, faults, kind):
    scene = make_scene(tmp_path)
    add_layer('contour', size=2.0)
    st = scene.expressive
    st.frames = 'RANGE'
    scene.frame_start, scene.frame_end = 1, 3
    out = str(tmp_path / "out")
    faults(2, 2, kind)                          # frame 2: its layer image, then the composite fails

    with pytest.raises(RuntimeError) as ei:
        bpy.ops.expressive.render_lines()
    msg = str(ei.value)
    assert faults.state["hit"], "the fault was not reached"
    assert "Frame 2" in msg, msg
    if kind == "rename":
        assert "No space left on device" in msg, msg
    else:
        assert "lines.0002.png" in msg, msg
    assert temp_files(out) == []
    assert_every_png_complete(out)
    assert_frame_complete(out, 1)
    assert "lines.0002.png" not in os.listdir(out)      # frame 2 is not done...
    assert frame_files(out, 3) == []                    # ...and the range stopped there
    kept = read_bytes(out, frame_files(out, 1))
    frame_after_error = scene.frame_current

    # Space again: the same operator finishes the range and keeps frame 1.
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    assert temp_files(out) == []
    assert read_bytes(out, frame_files(out, 1)) == kept
    for f in (1, 2, 3):
        assert_frame_complete(out, f)
    # The scene is back on the frame it was on, after the error as after success.
    assert frame_after_error == 1
    assert scene.frame_current == 1


# ---------------------------------------------------------------------------
# 4. Esc / an interrupt during frame 3 of 10

@pytest.fixture
def ten_frames(registered, tmp_path):
    scene = make_scene(tmp_path)
    add_layer('contour', size=2.0)
    scene.expressive.frames = 'RANGE'
    scene.frame_start, scene.frame_end = 1, 10
    scene.frame_set(1)
    return scene


@pytest.mark.render
def test_esc_while_frame_3_of_10_renders(ten_frames, tmp_path, monkeypatch):
    scene = ten_frames
    out = str(tmp_path / "out")
    queue = collections.deque()
    real = passes.render_passes
    rendered = []

    def render_passes(sc, frame=None, **kw):
        rendered.append(frame)
        p = real(sc, frame, **kw)
        if frame == 3:
            queue.append('ESC')            # pressed while frame 3 renders: seen after its step
        return p

    monkeypatch.setattr(passes, "render_passes", render_passes)
    op = Driver()
    ctx = bpy.context
    # invoke: _prepare, progress, a timer; the window manager then calls modal.
    op._prepare(ctx)
    ctx.window_manager.progress_begin(0, len(op._frames))
    for _ in range(20):
        result = op.modal(ctx, event(queue.popleft() if queue else 'TIMER'))
        if result != {'RUNNING_MODAL'}:
            break
    assert result == {'CANCELLED'}
    assert rendered == [1, 2, 3]
    warnings = op.messages('WARNING')
    assert any("Cancelled after 3 of 10 frame(s)" in m for m in warnings), op.reports
    assert op.messages('ERROR') == []
    assert temp_files(out) == []
    assert_every_png_complete(out)
    for f in (1, 2, 3):
        assert_frame_complete(out, f)
    for f in range(4, 11):
        assert frame_files(out, f) == [], f
    assert scene.frame_current == 1


@pytest.mark.render
def test_interrupt_while_frame_3_is_written(ten_frames, tmp_path, faults):
    scene = ten_frames
    out = str(tmp_path / "out")
    faults(3, 2, "interrupt")                   # half of frame 3's composite is on disk
    op = Driver()
    ctx = bpy.context
    op._prepare(ctx)
    ctx.window_manager.progress_begin(0, len(op._frames))
    with pytest.raises(KeyboardInterrupt):
        for _ in range(20):
            if op.modal(ctx, event('TIMER')) != {'RUNNING_MODAL'}:
                break
    ctx.window_manager.progress_end()
    assert faults.state["hit"], "the interrupt was not reached"
    assert temp_files(out) == []
    assert_every_png_complete(out)               # the finished layer image of frame 3 included
    for f in (1, 2):
        assert_frame_complete(out, f)
    assert "lines.0003.png" not in os.listdir(out)
    for f in range(4, 11):
        assert frame_files(out, f) == [], f
    kept = read_bytes(out, frame_files(out, 1) + frame_files(out, 2))

    # Restarting keeps frames 1-2 and redoes frame 3 whole.
    scene.frame_set(1)
    scene.frame_end = 3
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    assert read_bytes(out, list(kept)) == kept
    assert_frame_complete(out, 3)
    assert temp_files(out) == []


# ---------------------------------------------------------------------------
# 5. a .blend saved with the add-on, opened without it

FRESH = r"""
import json, os, sys
import bpy
blend, png, root = sys.argv[1:4]
assert "expressive_addon" not in sys.modules
bpy.ops.wm.open_mainfile(filepath=blend)
scene = bpy.context.scene
assert not hasattr(scene, "expressive") and "expressive_addon" not in sys.modules
scene.render.engine = 'CYCLES'
scene.cycles.samples = 2
scene.cycles.device = 'CPU'
scene.render.resolution_x, scene.render.resolution_y = 32, 24
scene.render.resolution_percentage = 100
im = scene.render.image_settings
if getattr(im, "media_type", None) not in (None, 'IMAGE'):
    im.media_type = 'IMAGE'
im.file_format = 'PNG'
scene.render.filepath = png
result = bpy.ops.render.render(write_still=True)
print("RENDERED", sorted(result), flush=True)

# Now the add-on: the settings saved in the file come back.
sys.path.insert(0, root)
import expressive_addon
expressive_addon.register()
st = bpy.context.scene.expressive
mat = bpy.data.objects["Sphere"].material_slots[0].material
print("STATE " + json.dumps({
    "names": [l.name for l in st.line_layers],
    "kinds": [l.kind for l in st.line_layers],
    "sizes": [round(l.size, 3) for l in st.line_layers],
    "enabled": st.enabled,
    "lines_on_render": st.lines_on_render,
    "refresh_descriptor": st.refresh_descriptor,
    "lines_background": st.lines_background,
    "paper_color": [round(c, 3) for c in st.paper_color],
    "output_dir": st.output_dir,
    "material": mat.name,
    "style": mat.get("expressive_style"),
}), flush=True)
expressive_addon.unregister()
"""


@pytest.mark.render
def test_blend_saved_with_the_addon_opens_and_renders_without_it(registered, tmp_path):
    from expressive_addon.blender.shading import materials
    scene = make_scene(tmp_path)
    a = add_layer('contour', size=2.5)
    a.name = "Silhouette Ink"
    b = add_layer('ridge')
    b.name = "Ridges (pencil)"
    st = scene.expressive
    st.lines_background = 'PAPER'
    st.paper_color = (0.9, 0.85, 0.7)
    sphere = scene.objects["Sphere"]
    for o in scene.objects:
        o.select_set(o == sphere)
    bpy.context.view_layer.objects.active = sphere
    assert bpy.ops.expressive.add_material(style='RADIANCE_SCALING') == {'FINISHED'}
    styled = sphere.material_slots[0].material
    assert styled.get(materials.STYLE_KEY) == 'RADIANCE_SCALING'
    st.enabled = True                   # the panel's Expressive toggle: lines and refresh on
    assert st.lines_on_render and st.refresh_descriptor
    blend = str(tmp_path / "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    png = str(tmp_path / "fresh.png")

    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run([sys.executable, "-c", FRESH, blend, png, ROOT], cwd=str(tmp_path),
                         env=env, capture_output=True, text=True, timeout=600)
    log = res.stdout[-3000:] + res.stderr[-3000:]
    assert res.returncode == 0, log
    assert "RENDERED ['FINISHED']" in res.stdout, log
    both = res.stdout + res.stderr
    assert "Traceback" not in both, log
    ours = [l for l in both.splitlines() if re.search(r"(?i)expressive", l)
            and re.search(r"(?i)error|exception|failed|warning", l)]
    assert ours == [], ours
    assert_complete_png(png, (32, 24))
    state = json.loads(next(l for l in res.stdout.splitlines() if l.startswith("STATE "))[6:])
    assert state["names"] == ["Silhouette Ink", "Ridges (pencil)"]
    assert state["kinds"] == ["contour", "ridge"]
    assert state["sizes"][0] == 2.5
    assert state["enabled"] is True and state["lines_on_render"] is True
    assert state["refresh_descriptor"] is True
    assert state["lines_background"] == 'PAPER'
    assert state["paper_color"] == [0.9, 0.85, 0.7]
    assert state["output_dir"] == str(tmp_path / "out")
    assert state["material"] == styled.name and state["style"] == 'RADIANCE_SCALING'
