"""The scan's gallery (issue 13) at a tiny size: Freestyle's lines beside every shipped preset."""

import os

import numpy as np
import pytest

pytest.importorskip("bpy")

from demo_blend import render_gallery  # noqa: E402


def _rgb(path):
    from expressive_addon.blender import compat
    oiio = compat.import_oiio()
    return np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT))[..., :3]


@pytest.mark.render
def test_scan_gallery_has_freestyle_and_every_preset(tmp_path):
    import bpy
    from expressive_addon.blender.pipeline import presets
    if not bpy.app.build_options.freestyle:
        pytest.skip("this bpy module is built without Freestyle")
    out, blends = tmp_path / "out", tmp_path / "blends"
    written = render_gallery.main(["--out", str(out), "--blend-dir", str(blends),
                                   "--percentage", "10", "--samples", "1", "--only", "scan",
                                   "--style-engines", ""])
    names = {os.path.basename(f) for f in written}
    assert "scan_beauty.png" in names and "scan_freestyle.png" in names
    assert _rgb(out / "scan_beauty.png").shape == (72, 96, 3)     # 10 % of 960x720

    # Freestyle drew lines: dark pixels on white, not a blank or a full frame.
    fs = _rgb(out / "scan_freestyle.png").mean(-1)
    assert 0.005 < (fs < 0.5).mean() < 0.3 and np.median(fs) > 0.99

    for name, path in presets.shipped().items():
        slug = render_gallery.preset_slug(name)
        assert "scan_preset_%s.png" % slug in names, name
        if presets.load(path).lines:
            lines = _rgb(out / ("scan_lines_%s.png" % slug)).mean(-1)
            assert (lines < 0.9).mean() > 0.005, "%s drew no lines on the scan" % name
    assert not (out / "scan_preset_frames").exists()          # the command's folders are gone
