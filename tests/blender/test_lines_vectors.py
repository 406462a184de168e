"""Lines as vectors in Blender (issue 22): Bake Lines to Grease Pencil, SVG from
Render Lines and from the render / lines commands. Tiny Cycles renders."""

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bpy_extras.object_utils import world_to_camera_view  # noqa: E402

from expressive_addon import cli  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.lines import gp_bake, lines_stage, svg_stage  # noqa: E402
from expressive_addon.blender.passes_io import images, passes  # noqa: E402
from bpy_scenes import reset, add_camera, add_sphere, add_light  # noqa: E402
from svg_raster import find_chromium, iou, rasterise  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SVG = "{http://www.w3.org/2000/svg}"
W, H = 80, 60


def read(path):
    oiio = compat.import_oiio()
    buf = oiio.ImageBuf(str(path))
    assert not buf.has_error, buf.geterror()
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)


def add_layer(kind, **props):
    assert bpy.ops.expressive.line_layer_add(kind=kind) == {'FINISHED'}
    st = bpy.context.scene.expressive
    layer = st.line_layers[st.line_layer_index]
    for k, v in props.items():
        setattr(layer, k, v)
    return layer


def moving_sphere_scene(tmp_path, gone_at=None):
    """A unit sphere moving left to right over frames 1-3, seen by a perspective
    camera 5 units away; at frame ``gone_at`` it is out of view."""
    scene = reset()
    add_camera(scene, 'PERSP', location=(0, 0, 5), lens=35.0)
    sphere = add_sphere(scene)
    add_light(scene)
    keys = {1: (-0.6, 0.1, 0.0), 2: (0.0, 0.0, 0.3), 3: (0.6, -0.1, 0.0)}
    if gone_at is not None:
        keys[gone_at] = (40.0, 0.0, 0.0)
    for f, loc in keys.items():
        sphere.location = loc
        sphere.keyframe_insert("location", frame=f)
    scene.frame_start, scene.frame_end = 1, 3
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 2
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    scene.expressive.output_dir = str(tmp_path / "out")
    return scene, sphere


def pixel_of(scene, co):
    """Frame coordinates (x right, y down, pixel centres at +0.5) of a world point,
    by Blender's own projection."""
    from mathutils import Vector
    v = world_to_camera_view(scene, scene.camera, Vector(tuple(float(c) for c in co)))
    return v.x * W, (1 - v.y) * H


def drawing_points(drawing):
    """(positions (n, 3), radius (n,), opacity (n,), offsets) of a GP drawing."""
    strokes = drawing.strokes
    pos, rad, op, sizes = [], [], [], []
    for s in strokes:
        pts = s.points
        sizes.append(len(pts))
        for p in pts:
            pos.append(tuple(p.position))
            rad.append(p.radius)
            op.append(p.opacity)
    return np.array(pos).reshape(-1, 3), np.array(rad), np.array(op), sizes


def test_bake_lines_to_grease_pencil_on_a_three_frame_animation(registered, tmp_path):
    scene, sphere = moving_sphere_scene(tmp_path)
    add_layer('contour', name="Ink", size=3.0)
    add_layer('contour', name="Soft", mode='pencil', size=2.0, opacity=0.6)
    assert bpy.ops.expressive.bake_lines_gpencil.poll()
    assert 'UNDO' in bpy.types.EXPRESSIVE_OT_bake_lines_gpencil.bl_options
    assert bpy.ops.expressive.bake_lines_gpencil(frames='RANGE') == {'FINISHED'}
    ob = bpy.data.objects[gp_bake.OBJECT_NAME]
    assert ob.type == 'GREASEPENCIL' and ob.get(gp_bake.OWNER_KEY)
    assert ob.data in list(compat.grease_pencil_data())
    gp = ob.data
    assert [l.name for l in gp.layers] == ["Ink", "Soft"]
    assert abs(gp.layers["Soft"].opacity - 0.6) < 1e-6
    settings = lines_stage.LinesSettings.from_scene(scene)
    for f in (1, 2, 3):
        for name in ("Ink", "Soft"):
            frames = [fr for fr in gp.layers[name].frames if fr.frame_number == f]
            assert len(frames) == 1, (name, f)
        # bake the frame again, keeping the strokes traced (the frame's drawings are replaced)
        rec = {}
        gp_bake.bake_frame(scene, ob, f, settings, record=rec)
        centre = np.array(sphere.matrix_world.translation)
        for name in ("Ink", "Soft"):
            layer = rec[name]
            (fr,) = [fr for fr in gp.layers[name].frames if fr.frame_number == f]
            pos, rad, op, sizes = drawing_points(fr.drawing)
            assert sizes == [len(s) for s in layer] and len(sizes) >= 1
            assert [s.cyclic for s in fr.drawing.strokes] == [s.closed for s in layer]
            assert len(layer) <= 3                     # the sphere's outline is not shattered
            xy = np.concatenate([s.pixels for s in layer])
            proj = np.array([pixel_of(scene, co) for co in pos])
            err = np.hypot(*(proj - xy).T)
            assert err.max() < 0.5, (name, f, err.max())
            # silhouettes on the near side: on the sphere's rim (a skeleton lies half a
            # pixel or so outside the last sphere pixel), in front of its centre, never on
            # the background behind it
            cam = np.array(scene.camera.matrix_world.inverted())
            depth = -(pos @ cam[:3, :3].T + cam[:3, 3])[:, 2]
            px = 2 * depth * np.tan(scene.camera.data.angle_x / 2) / W   # a pixel, world units
            dist = np.linalg.norm(pos - centre, axis=1)
            assert np.all(np.abs(dist - 1.0) < 2.5 * px), (name, f, dist.min(), dist.max())
            c_depth = -(cam[:3, :3] @ centre + cam[:3, 3])[2]
            assert np.all(depth < c_depth), (name, f)
            # radius: half the brush width in world units at that depth
            width = {"Ink": 3.0, "Soft": 2.0}[name]         # the brush sizes (px)
            assert np.allclose(rad, 0.5 * width * px, rtol=0.02)
            want_op = np.concatenate([s.opacity for s in layer])
            assert np.allclose(op, want_op, atol=1e-5)
            assert np.all((op > 0) & (op <= 1))
    # baking a frame again replaces its drawing; the user's own objects are not touched
    mine = bpy.data.objects.new(gp_bake.OBJECT_NAME + " (user)", None)
    assert bpy.ops.expressive.bake_lines_gpencil(frames='CURRENT') == {'FINISHED'}
    assert len([fr for fr in gp.layers["Ink"].frames if fr.frame_number == scene.frame_current]) == 1
    assert len(gp.layers["Ink"].frames) == 3
    assert mine.name in bpy.data.objects


def test_a_frame_without_lines_bakes_an_empty_drawing_and_an_empty_svg(registered, tmp_path):
    scene, sphere = moving_sphere_scene(tmp_path, gone_at=2)
    add_layer('contour', name="Ink", size=3.0)
    scene.frame_set(2)
    assert bpy.ops.expressive.bake_lines_gpencil(frames='CURRENT') == {'FINISHED'}
    gp = bpy.data.objects[gp_bake.OBJECT_NAME].data
    (fr,) = [fr for fr in gp.layers["Ink"].frames if fr.frame_number == 2]
    assert len(fr.drawing.strokes) == 0
    # a user object with the bake's name is left alone: the bake takes another name
    bpy.data.objects[gp_bake.OBJECT_NAME][gp_bake.OWNER_KEY] = False
    before = len(bpy.data.objects)
    assert bpy.ops.expressive.bake_lines_gpencil(frames='CURRENT') == {'FINISHED'}
    assert len(bpy.data.objects) == before + 1
    # Render Lines with SVG on: an empty but valid SVG beside the empty PNG layer
    scene.expressive.lines_write_svg = True
    assert bpy.ops.expressive.render_lines(frames='CURRENT') == {'FINISHED'}
    out = tmp_path / "out"
    names = sorted(os.listdir(out))
    assert "lines.0002.svg" in names and "lines_Ink.0002.svg" in names
    root = ET.parse(out / "lines_Ink.0002.svg").getroot()
    assert root.get("viewBox") == "0 0 %d %d" % (W, H)
    assert not list(root.iter(SVG + "path"))


def test_render_lines_writes_svg_beside_the_png_layers_and_matches_them(registered, tmp_path):
    scene, _ = moving_sphere_scene(tmp_path)
    add_layer('contour', name="Ink", size=3.0)
    st = scene.expressive
    st.lines_write_svg = True
    st.lines_background = 'PAPER'
    assert bpy.ops.expressive.render_lines(frames='CURRENT') == {'FINISHED'}
    out = tmp_path / "out"
    assert sorted(os.listdir(out)) == ["lines.0001.png", "lines.0001.svg", "lines_Ink.0001.png",
                                       "lines_Ink.0001.svg"]
    root = ET.parse(out / "lines.0001.svg").getroot()
    assert root.get("viewBox") == "0 0 %d %d" % (W, H)
    assert root.find(SVG + "rect").get("fill") == "#ffffff"        # the paper
    assert [g.get("inkscape:label") or g.get("{http://www.inkscape.org/namespaces/inkscape}label")
            for g in root.findall(SVG + "g")] == ["Ink"]
    if find_chromium() is None:
        pytest.fail("headless Chromium is needed to rasterise the SVG (tools/setup_envs.sh "
                    "installs the Debian package 'chromium')")
    img = rasterise(out / "lines_Ink.0001.svg", W, H)
    ref = read(out / "lines_Ink.0001.png")[..., 3] > 0.5
    assert ref.sum() > 100
    assert iou((1 - img.mean(axis=2)) > 0.5, ref) >= 0.85
    # existing SVGs are kept unless Overwrite
    (out / "lines.0001.png").unlink()
    (out / "lines_Ink.0001.svg").write_text("mine")
    assert bpy.ops.expressive.render_lines(frames='CURRENT') == {'FINISHED'}
    assert (out / "lines_Ink.0001.svg").read_text() == "mine"


def test_lines_command_takes_svg(tmp_path, capsys):
    n = 64
    row, col = np.mgrid[0:n, 0:n] + 0.5
    d = np.hypot(col - 30.2, row - 32.7)
    img = 0.1 + 0.8 * np.clip(20.3 + 0.5 - d, 0, 1)
    images.write_png(str(tmp_path / "photo.0001.png"), np.dstack([img] * 3))
    out = tmp_path / "out"
    args = ["lines", "--beauty", str(tmp_path / "photo.####.png"), "--output", str(out),
            "--layer", "name=rim,kind=luminance_edge,mode=ink,size=2", "--svg"]
    assert cli.main(args) == 0, capsys.readouterr().err
    assert sorted(os.listdir(out)) == ["lines.0001.png", "lines.0001.svg", "lines_rim.0001.png",
                                       "lines_rim.0001.svg"]
    root = ET.parse(out / "lines_rim.0001.svg").getroot()
    assert root.get("viewBox") == "0 0 64 64"
    paths = list(root.iter(SVG + "path"))
    assert len(paths) == 1 and paths[0].get("d").endswith("Z")     # the rim: one closed path
    assert cli.main(args + ["--svg-style", "outline", "--overwrite"]) == 0
    (ring,) = list(ET.parse(out / "lines_rim.0001.svg").getroot().iter(SVG + "path"))
    assert ring.get("fill") and ring.get("d").count("Z") == 2        # outer and inner boundary


def test_render_command_takes_svg(tmp_path):
    scene = reset()
    add_camera(scene)
    add_sphere(scene)
    add_light(scene)
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 2
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.frame_start = scene.frame_end = 1
    blend = tmp_path / "s.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    out = tmp_path / "o"
    res = subprocess.run([sys.executable, "-m", "expressive_addon", "render", str(blend),
                          "--preset", "Minimal noir", "--output", str(out), "--svg"],
                         cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT), capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    names = sorted(os.listdir(out))
    assert names == ["frame_0001.png", "frame_0001.svg", "lines_Contours.0001.png",
                     "lines_Contours.0001.svg"]
    root = ET.parse(out / "frame_0001.svg").getroot()
    assert root.get("viewBox") == "0 0 64 48"
    assert len(list(root.iter(SVG + "path"))) >= 1
