"""The default demo (``tools/demo.sh`` with no flags, ``demo_blend/showcase.py``).

Its list of pictures is checked without rendering (every picture has its
producer, titles and sentences, and the page links every one); then the
whole default demo is rendered at a tenth of its size and its page is opened
in headless Chromium, where every image must load.
"""

import html.parser
import os
import time

import pytest

pytest.importorskip("bpy")

from demo_blend import showcase  # noqa: E402


def _contact_sheet():
    """tests/blender/test_contact_sheet.py as a module (its headless-Chromium page check)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "_showcase_contact_sheet", os.path.join(os.path.dirname(__file__), "test_contact_sheet.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _page_links(path):
    """(img srcs, a hrefs, section ids) of the page at ``path``."""
    class P(html.parser.HTMLParser):
        def __init__(self):
            super().__init__()
            self.srcs, self.hrefs, self.sections = [], [], []

        def handle_starttag(self, tag, attrs):
            a = dict(attrs)
            if tag == "img":
                self.srcs.append(a.get("src"))
            elif tag == "a":
                self.hrefs.append(a.get("href"))
            elif tag == "section":
                self.sections.append(a.get("id"))
    p = P()
    with open(path, encoding="utf-8") as fh:
        p.feed(fh.read())
    return p.srcs, p.hrefs, p.sections


@pytest.mark.parametrize("compositor_lines", [True, False], ids=["5.x", "4.5"])
def test_every_picture_has_a_producer_and_a_caption(compositor_lines):
    items = showcase.plan(compositor_lines)
    files = [it.file for it in items]
    assert len(files) == len(set(files)), "two pictures share a file name"
    assert 10 <= len(items) <= 16, len(items)
    groups = {g for g, _, _ in showcase.GROUPS}
    for it in items:
        assert it.producer in showcase.PRODUCERS, it
        assert showcase.SCENES[it.producer] in ("relief", "scan"), it
        assert it.group in groups and it.path in showcase.PATHS, it
        assert it.file.endswith(".png") and it.title and it.cost > 0, it
        assert it.sentence.endswith(".") and len(it.sentence) > 40, it
    # every section has pictures; the purposes the issue asks for are there
    assert {it.group for it in items} == groups
    by_group = {g: [it for it in items if it.group == g] for g in groups}
    assert len(by_group["message"]) >= 3
    assert any(it.path == "render" for it in by_group["shading"])       # the plain render
    assert sum(it.path in ("material", "compositor") for it in by_group["shading"]) in (2, 3)
    assert any(it.path == "freestyle" for it in by_group["lines"])
    presets = [it for it in by_group["lines"] if it.title in dict(showcase.SCAN_PRESETS)]
    assert 3 <= len(presets) <= 4
    if compositor_lines:
        assert all(it.path == "compositor" for it in presets)
    # every preset named is shipped
    from expressive_addon.blender.pipeline import presets as bl_presets
    assert set(dict(showcase.SCAN_PRESETS)) <= set(bl_presets.shipped())


def test_the_page_links_every_picture(tmp_path):
    items = showcase.plan(True)
    page = showcase.write_page(str(tmp_path), items, note="a note", elapsed=151)
    srcs, hrefs, sections = _page_links(page)
    files = [it.file for it in items]
    assert sorted(srcs) == sorted(files)
    assert sorted(hrefs) == sorted(files)          # a click opens the full-size file
    assert sections == [g for g, _, _ in showcase.GROUPS]
    text = open(page, encoding="utf-8").read()
    for it in items:
        assert it.title in text or showcase.html.escape(it.title) in text
    assert "2 min 31 s" in text and "--full" in text and "a note" in text


def test_progress_lines_say_elapsed_and_left():
    items = showcase.plan(True)[:3]
    lines = []
    prog = showcase.Progress(items, lines.append)
    for it in items:
        prog("/somewhere/" + it.file)
    prog("/somewhere/not_a_picture.exr")
    assert len(lines) == 3
    assert lines[0].startswith("[ 1/3] 0:00 elapsed, about ") and " left: " in lines[0]
    assert lines[-1].startswith("[ 3/3]") and "about 0:00 left" in lines[-1]


@pytest.mark.render
def test_default_demo_renders_and_its_page_shows_every_image(tmp_path):
    from svg_raster import find_chromium
    out, blends = tmp_path / "out", tmp_path / "blends"
    written = showcase.main(["--out", str(out), "--blend-dir", str(blends), "--scale", "0.1",
                             "--samples", "1", "--quiet", "--budget", "0"])
    items = showcase.plan()
    assert sorted(os.path.basename(f) for f in written) == sorted(
        [it.file for it in items] + ["index.html"])
    assert not [f for f in os.listdir(out) if f.startswith("_frames_")]   # the command's folders
    if find_chromium() is None:
        pytest.skip("headless Chromium is not installed (tools/setup_envs.sh installs the Debian "
                    "package 'chromium'): the page was written but not opened")
    sheet = _contact_sheet()          # the contact sheet's browser check, reused
    results = sheet.check_page(out, tmp_path / "chromium-profile")
    assert sorted(r["src"] for r in results) == sorted(it.file for it in items)
    problems = sheet.page_problems(results)
    assert not problems, "\n".join(problems)


def test_optional_pictures_are_left_out_past_the_budget(tmp_path, monkeypatch):
    """With a budget already spent, the optional pictures are left out, the run says
    so on the page, and every picture that must be made still is (no rendering:
    the producers are stand-ins)."""
    made = []

    def fake(items, ctx, done):
        for it in items:
            time.sleep(0.01)          # past the budget of 1 ms before any optional one
            path = os.path.join(ctx.out, it.file)
            open(path, "wb").close()
            made.append(it.file)
            done(path)
    monkeypatch.setattr(showcase, "PRODUCERS", {k: fake for k in showcase.PRODUCERS})
    monkeypatch.setattr(showcase.build_demos, "main", lambda argv: None)
    written = showcase.main(["--out", str(tmp_path), "--budget", "0.001", "--quiet"])
    items = showcase.plan()
    must = sorted(it.file for it in items if not it.optional)
    assert sorted(made) == must and any(it.optional for it in items)
    assert sorted(os.path.basename(f) for f in written) == sorted(must + ["index.html"])
    srcs, _hrefs, _ = _page_links(str(tmp_path / "index.html"))
    assert sorted(srcs) == must
    assert "Left out" in (tmp_path / "index.html").read_text()
