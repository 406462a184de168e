"""The main job (the demo gallery) runs end to end at a tiny size."""

import os

import pytest

pytest.importorskip("bpy")

from demo_blend import render_gallery  # noqa: E402


@pytest.mark.render
def test_gallery_writes_every_image_and_index(tmp_path):
    out, blends = tmp_path / "out", tmp_path / "blends"
    written = render_gallery.main(["--out", str(out), "--blend-dir", str(blends),
                                   "--percentage", "10", "--samples", "1", "--only", "wavy"])
    names = sorted(os.listdir(out))
    for kind in ("beauty", "normal", "depth", "descriptor", "descriptor_far", "descriptor_importance"):
        assert "wavy_%s.png" % kind in names, kind
    assert "index.html" in names and os.listdir(out / "passes") == ["wavy.0001.exr"]
    html = (out / "index.html").read_text()
    for f in written:
        if f.endswith(".png"):
            assert os.path.basename(f) in html
            assert os.path.getsize(f) > 100


@pytest.mark.render
def test_gallery_lines_and_turntable_animation(tmp_path, monkeypatch):
    import numpy as np
    from expressive_addon.blender import compat
    monkeypatch.setattr(render_gallery, "ANIMATION_FRAMES", [1, 7])
    out, blends = tmp_path / "out", tmp_path / "blends"
    written = render_gallery.main(["--out", str(out), "--blend-dir", str(blends),
                                   "--percentage", "15", "--samples", "1", "--only", "turntable",
                                   "--style-engines", ""])
    names = {os.path.basename(f) for f in written}
    assert {"turntable_f01_lines_contours_ridges.png", "turntable_lines.gif",
            "turntable_lines.mp4"} <= names
    oiio = compat.import_oiio()
    lines = np.asarray(oiio.ImageBuf(str(out / "turntable_f01_lines_contours_ridges.png"))
                       .get_pixels(oiio.FLOAT))[..., :3]
    beauty = np.asarray(oiio.ImageBuf(str(out / "turntable_f01_beauty.png"))
                        .get_pixels(oiio.FLOAT))[..., :3]
    darker = (beauty.mean(-1) - lines.mean(-1)) > 0.2
    assert darker.mean() > 0.01                          # lines were drawn over the render
    assert np.median(np.abs(lines - beauty)[~darker]) < 0.005   # and the render kept elsewhere
    gif = (out / "turntable_lines.gif").read_bytes()
    assert gif.startswith(b"GIF89a") and gif.count(b"\x21\xf9\x04") == 2     # two frames
    assert "turntable_lines.gif" in (out / "index.html").read_text()
