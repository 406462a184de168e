"""python -m expressive_addon lines: lines on pass / image sequences without a scene."""

import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon import cli, lines_cli  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.passes_io import images, passes

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def read(path):
    oiio = compat.import_oiio()
    buf = oiio.ImageBuf(str(path))
    assert not buf.has_error, buf.geterror()
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)


def disk_images(folder, frames=(1, 2), n=64, r=20.0):
    """A bright disk moving right by 3 px a frame over a dark ground (plain images)."""
    row, col = np.mgrid[0:n, 0:n] + 0.5
    for f in frames:
        cx = 24 + 3 * (f - 1)
        d = np.hypot(col - cx, row - 32)
        img = 0.1 + 0.8 * np.clip(r + 0.5 - d, 0, 1)        # antialiased edge
        images.write_png(os.path.join(folder, "photo.%04d.png" % f), np.dstack([img] * 3))
    return row, col


def test_luminance_edges_on_a_plain_image_sequence(tmp_path, capsys):
    row, col = disk_images(str(tmp_path))
    out = tmp_path / "out"
    rc = cli.main(["lines", "--beauty", str(tmp_path / "photo.####.png"), "--output", str(out),
                   "--layer", "name=rim,kind=luminance_edge,mode=ink,size=2,color=1/0/0"])
    assert rc == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "frame 1 (1/2)" in text and "frame 2 (2/2)" in text
    for f in (1, 2):
        layer = read(out / ("lines_rim.%04d.png" % f))
        on = layer[..., 3] > 0.5
        d = np.hypot(col - (24 + 3 * (f - 1)), row - 32)
        assert on.sum() > 100 and np.abs(d[on] - 20).max() < 2.0   # on the disk's rim
        comp = read(out / ("lines.%04d.png" % f))
        solid = layer[..., 3] > 0.98        # the lines' cores (their edges are anti-aliased)
        assert solid.sum() > 50
        assert np.allclose(comp[solid, 0], 1, atol=0.02) and comp[solid, 1].max() < 0.02
        assert np.allclose(comp[32, 24 + 3 * (f - 1), :3], 0.9, atol=0.01)   # photo kept
    # Again: finished frames are kept.
    assert cli.main(["lines", "--beauty", str(tmp_path / "photo.####.png"), "--output",
                     str(out)]) == 0
    assert "skipped" in capsys.readouterr().out


def test_passes_sequence_with_contours_and_ridges(sphere_scene, tmp_path, capsys):
    scene = sphere_scene('ORTHO', 'CYCLES')
    scene.cycles.samples = 2
    p = passes.render_passes(scene, 1)
    p.save(str(tmp_path / "passes.0001.exr"))
    out = tmp_path / "out"
    rc = cli.main(["lines", "--passes", str(tmp_path / "passes.####.exr"), "--output", str(out),
                   "--layer", "name=C,kind=contour,size=2", "--layer", "name=R,kind=ridge",
                   "--background", "paper"])
    assert rc == 0, capsys.readouterr().err
    c = read(out / "lines_C.0001.png")[..., 3]
    r, cc = np.nonzero(c > 0.5)
    rad = np.hypot(cc - 31.5, r - 23.5)
    assert rad.size > 100 and np.abs(rad - 64 / 3).max() < 2.0
    comp = read(out / "lines.0001.png")
    assert np.allclose(comp[0, 0], (1, 1, 1, 1))         # white paper
    # Separate normal and depth files work the same.
    from expressive_addon.blender.passes_io import exr
    exr.write_layers(str(tmp_path / "n.0001.exr"), {"normal": p.normal})
    exr.write_layers(str(tmp_path / "d.0001.exr"), {"depth": p.depth})
    out2 = tmp_path / "out2"
    rc = cli.main(["lines", "--normal", str(tmp_path / "n.####.exr"), "--depth",
                   str(tmp_path / "d.####.exr"), "--output", str(out2), "--layer",
                   "name=C,kind=contour,size=2"])
    assert rc == 0
    assert np.array_equal(read(out2 / "lines_C.0001.png")[..., 3], c)


@pytest.mark.parametrize("args, message", [
    ([], "give at least one of"),
    (["--beauty", "missing.####.png"], "no file matches"),
    (["--beauty", "photo.####.png", "--frames", "1-3"], "frame 3"),
    (["--beauty", "photo.####.png", "--layer", "kind=ridge"], "needs --normal and --depth"),
    (["--beauty", "photo.####.png", "--layer", "kind=contour"], "needs --depth"),
    (["--beauty", "photo.####.png", "--layer", "kind=luminance_edge,size=-2"], "size"),
    (["--beauty", "photo.####.png", "--layer", "kind=luminance_edge,colour=1/0/0"], "colour"),
    (["--beauty", "photo.####.png", "--layer", "size=__import__('os')"], "size"),
    (["--beauty", "photo.####.png", "--layer", "kind=luminance_edge,footprint=nope.png"],
     "footprint"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, args, message):
    disk_images(str(tmp_path))
    out = tmp_path / "out"
    args = [a.replace("photo", str(tmp_path / "photo")).replace("missing", str(tmp_path / "m"))
            for a in args]
    assert cli.main(["lines", "--output", str(out)] + args) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_layers_file_and_typed_values(tmp_path):
    path = tmp_path / "layers.json"
    path.write_text('{"lines": [{"kind": "valley", "mode": "pencil", "color": [0.2, 0.1, 0]}]}')
    (spec,) = lines_cli.load_layers_file(str(path))
    assert spec.kind == "valley" and spec.color == (0.2, 0.1, 0)
    path.write_text('[{"kind": "valley", "opacity": "1"}]')
    with pytest.raises(lines_cli.BadInput, match="opacity"):
        lines_cli.load_layers_file(str(path))
    s = lines_cli.parse_layer("kind=ridge,enabled=no,samples=6,color=0.5/0.5/0.5", "x")
    assert (s.enabled, s.samples, s.color) == (False, 6, (0.5, 0.5, 0.5))
    assert lines_cli.frame_file("a/b.####.exr", 7) == "a/b.0007.exr"
    assert lines_cli.frame_file("a/b.exr", 7) == "a/b.exr"


def test_runs_as_a_module(tmp_path):
    disk_images(str(tmp_path), frames=(1,))
    env = dict(os.environ, PYTHONPATH=ROOT)
    res = subprocess.run([sys.executable, "-m", "expressive_addon", "lines", "--beauty",
                          str(tmp_path / "photo.####.png"), "--output", str(tmp_path / "o")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "o" / "lines.0001.png").exists()
    assert (tmp_path / "o" / "lines_Edges.0001.png").exists()


def test_unreadable_footprint_image_is_bad_input(tmp_path, capsys):
    disk_images(str(tmp_path), frames=(1,))
    fake = tmp_path / "brush.png"
    fake.write_bytes(b"not a png")
    out = tmp_path / "out"
    rc = cli.main(["lines", "--beauty", str(tmp_path / "photo.####.png"), "--output", str(out),
                   "--layer", "kind=luminance_edge,footprint=%s" % fake])
    assert rc == 2 and "footprint" in capsys.readouterr().err
    assert not out.exists() or not list(out.glob("*.png"))


def test_image_footprint_is_read_once_for_all_frames(tmp_path):
    from expressive_addon.blender.lines import lines_stage
    from expressive_addon.core.line_layers import LayerSpec
    brush = tmp_path / "brush.png"
    images.write_png(str(brush), np.linspace(0, 1, 49, dtype=np.float32).reshape(7, 7))
    spec = LayerSpec(kind="luminance_edge", footprint=str(brush))
    settings = lines_stage.LinesSettings([spec])
    first = settings.footprint_image(spec)
    assert first.shape == (7, 7) and settings.footprint_image(spec) is first
    assert settings.footprint_image(LayerSpec(footprint="soft")) is None
