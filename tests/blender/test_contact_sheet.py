"""The gallery's contact sheet (``out/index.html``) opens in a real browser.

A tiny gallery is rendered, then the page is loaded in headless Chromium from
a local HTTP server (same origin, so the images can be read back from a
canvas). A script injected into a copy of the page waits for the ``load``
event, then checks that every ``<img>`` decoded (``complete`` and
``naturalWidth > 0``) and is not one flat colour, and writes a JSON verdict
into the DOM, read back with ``--dump-dom``.

Chromium is required, not optional: ``tools/setup_envs.sh`` installs it with
apt (Debian package ``chromium``). Without it this test fails with that hint.
"""

import functools
import html
import http.server
import json
import os
import re
import shutil
import subprocess
import threading

import pytest

pytest.importorskip("bpy")

from demo_blend import render_gallery  # noqa: E402

#: Injected before ``</body>``: checks every image once the page has loaded.
CHECK_SCRIPT = r"""
<script>
window.addEventListener("load", function () {
  var results = [];
  var imgs = document.querySelectorAll("img");
  for (var i = 0; i < imgs.length; i++) {
    var img = imgs[i];
    var r = {src: img.getAttribute("src"), complete: img.complete,
             width: img.naturalWidth, height: img.naturalHeight, range: -1, error: ""};
    if (img.complete && img.naturalWidth > 0) {
      try {
        var c = document.createElement("canvas");
        c.width = img.naturalWidth; c.height = img.naturalHeight;
        var ctx = c.getContext("2d");
        ctx.drawImage(img, 0, 0);
        var d = ctx.getImageData(0, 0, c.width, c.height).data;
        var lo = 255, hi = 0;
        for (var k = 0; k < d.length; k += 4) {
          for (var ch = 0; ch < 3; ch++) {
            var v = d[k + ch];
            if (v < lo) lo = v;
            if (v > hi) hi = v;
          }
        }
        r.range = hi - lo;
      } catch (e) {
        r.error = String(e);
      }
    }
    results.push(r);
  }
  var out = document.createElement("pre");
  out.id = "expressive-check";
  out.textContent = JSON.stringify(results);
  document.body.appendChild(out);
  document.title = "expressive-check-done";
});
</script>
"""

CHECK_PAGE = "__expressive_check__.html"

#: Smallest spread (0-255, over RGB) for an image to count as not blank.
MIN_RANGE = 8


def find_chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


class _Handler(http.server.SimpleHTTPRequestHandler):
    """Serves the gallery folder, plus the page with the check script injected."""

    def __init__(self, *args, page=b"", **kwargs):
        self._page = page
        super().__init__(*args, **kwargs)

    def do_GET(self):  # noqa: N802 (http.server's name)
        if self.path.split("?")[0] == "/" + CHECK_PAGE:
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(self._page)))
            self.end_headers()
            self.wfile.write(self._page)
            return
        super().do_GET()

    def log_message(self, *args):
        pass


def page_problems(results, min_range=MIN_RANGE):
    """Sentences for the images of a :func:`check_page` result that did not load,
    could not be read back, or are blank (an RGB spread under ``min_range``)."""
    problems = []
    for r in results:
        if not r["complete"] or r["width"] <= 0:
            problems.append("%s did not load" % r["src"])
        elif r["error"]:
            problems.append("%s could not be read back: %s" % (r["src"], r["error"]))
        elif r["range"] < min_range:
            problems.append("%s is blank (RGB spread %d)" % (r["src"], r["range"]))
    return problems


def check_page(gallery_dir, profile_dir, timeout=120):
    """Load ``gallery_dir/index.html`` in headless Chromium; returns the per-image results."""
    chromium = find_chromium()
    if chromium is None:
        pytest.fail("headless Chromium is needed to check the contact sheet and was not found on "
                    "PATH: run tools/setup_envs.sh as root (it installs the Debian package "
                    "'chromium'), or 'apt-get install chromium'")
    with open(os.path.join(gallery_dir, "index.html"), encoding="utf-8") as fh:
        page = fh.read()
    assert "</body>" in page, "index.html has no </body>"
    page = page.replace("</body>", CHECK_SCRIPT + "</body>", 1).encode("utf-8")
    handler = functools.partial(_Handler, directory=str(gallery_dir), page=page)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        url = "http://127.0.0.1:%d/%s" % (server.server_address[1], CHECK_PAGE)
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-dev-shm-usage", "--user-data-dir=%s" % profile_dir,
               "--virtual-time-budget=20000", "--dump-dom", url]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    finally:
        server.shutdown()
        server.server_close()
    dom = proc.stdout
    m = re.search(r'<pre id="expressive-check">(.*?)</pre>', dom, re.S)
    assert m, ("the check script did not run (Chromium exit %d)\nstderr:\n%s\nDOM:\n%s"
               % (proc.returncode, proc.stderr[-3000:], dom[:3000]))
    return json.loads(html.unescape(m.group(1)))


@pytest.mark.render
def test_contact_sheet_shows_every_image_in_chromium(tmp_path):
    out, blends = tmp_path / "out", tmp_path / "blends"
    written = render_gallery.main(["--out", str(out), "--blend-dir", str(blends),
                                   "--percentage", "25", "--samples", "1", "--only", "wavy",
                                   "--style-engines", ""])
    pngs = sorted(os.path.relpath(f, out) for f in written if f.endswith(".png"))
    assert len(pngs) >= 6, pngs

    results = check_page(out, tmp_path / "chromium-profile")

    shown = sorted(r["src"] for r in results)
    assert shown == pngs, "the page's <img> do not match the PNGs written: %s vs %s" % (shown, pngs)
    problems = page_problems(results)
    assert not problems, "\n".join(problems)


def test_check_page_catches_broken_and_blank_images(tmp_path):
    """The browser check itself fails on a missing file and on a uniform image."""
    import numpy as np
    from expressive_addon.blender.passes_io import images

    ramp = np.tile(np.linspace(0, 1, 16, dtype=np.float32)[None, :, None], (8, 1, 3))
    images.write_png(str(tmp_path / "good.png"), ramp)
    images.write_png(str(tmp_path / "flat.png"), np.full((8, 16, 3), 0.5, np.float32))
    render_gallery.write_index(str(tmp_path), [str(tmp_path / n) for n in
                                               ("good.png", "flat.png", "missing.png")])
    results = {r["src"]: r for r in check_page(tmp_path, tmp_path / "chromium-profile")}
    assert set(results) == {"good.png", "flat.png", "missing.png"}
    assert results["good.png"]["width"] == 16 and results["good.png"]["range"] >= MIN_RANGE
    assert results["flat.png"]["width"] == 16 and results["flat.png"]["range"] < MIN_RANGE
    assert results["missing.png"]["width"] == 0
