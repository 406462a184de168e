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
