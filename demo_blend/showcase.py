"""The default demo: the project's strongest pictures in a few minutes, on one page.

Usage (from the repository root, with a bpy-module Python; ``tools/demo.sh``
with no flags does the set-up and calls this, ``tools/demo.sh --full`` runs
``render_gallery.py`` instead)::

    python demo_blend/showcase.py [--out out] [--samples 16] [--scale 1.0]

It builds two demo scenes (``relief`` and ``scan``) and writes into ``--out``
the pictures of :data:`ITEMS` (the list this Blender line gets is
:func:`plan`), then ``index.html``, a page for a person: each picture titled
with its style, one sentence on what it shows and which path made it,
grouped by purpose (:data:`GROUPS`), each a link to the full-size file.

* **The message:** the relief's curvature descriptor, near, with the camera
  twice as far, and with a focus distance (the Python stage).
* **Shading styles beside the plain render:** the relief in Cycles, plain,
  in Radiance Scaling as a material and in its deferred (compositor) form,
  and in Pencil as a material, at 640x480.
* **Lines beside Freestyle:** the scan-like rock at 960x720, Blender's own
  render plain and with Freestyle's default line set, then three shipped
  presets set up for Expressive Compositing and rendered by Blender itself
  (Blender 5.x; on 4.5 the compositor draws no lines, so the two presets
  with lines go through the Python stage, ``render --preset``), and Comic
  ink through the Python stage too, for comparison.

Every picture prints a progress line with the elapsed time and an estimate
of what remains (from :data:`ITEMS`' costs, scaled by how fast this run
goes). ``--scale`` multiplies every resolution (the tests use 0.1).
"""

import argparse
import html
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import bpy  # noqa: E402

from demo_blend import build_demos, render_gallery  # noqa: E402

#: (key, heading, one paragraph) of the page's sections, in order.
GROUPS = [
    ("message", "The message: what the surface does, per pixel",
     "The curvature descriptor is computed from the normal and depth passes of every "
     "frame. It is what every style reads: convex blue, concave orange, silhouettes and "
     "creases black, brightness for how strongly the surface bends."),
    ("shading", "Shading styles beside the plain render",
     "The same engraved tablet and the same lamps. The styles change only how the "
     "shading follows the shape: grooves and letters read at a glance."),
    ("lines", "Lines beside Freestyle, on the same render",
     "A scan-like rock (55 488 triangles of fine fractal bumps). Freestyle, Blender's own "
     "line renderer, beside shipped presets of this extension on the same scene, camera "
     "and lamps."),
]

#: What made a picture, as the page names it.
PATHS = {
    "render": "Blender render",
    "python": "Python stage",
    "material": "material",
    "compositor": "deferred compositor",
    "freestyle": "Freestyle",
}


class Item:
    """One picture of the default gallery: its file, section, title, sentence,
    path (a :data:`PATHS` key), producer (a :data:`PRODUCERS` key) and its
    cost in seconds on this 2-core machine (5.2; for the progress estimate)."""

    def __init__(self, file, group, title, sentence, path, producer, cost, optional=False):
        self.file, self.group, self.title, self.sentence = file, group, title, sentence
        self.path, self.producer, self.cost = path, producer, cost
        self.optional = optional      # left out where the run would pass its time budget

    def __repr__(self):
        return "Item(%r)" % self.file


#: Presets shown on the scan, in order: (name, why it is here).
SCAN_PRESETS = [
    ("Comic ink", "X-Toon cel shading, thick ink contours and thinner creases."),
    ("Scientific illustration", "radiance scaling with fine ridges and valleys, as an "
                                "illustrator would ink a specimen."),
    ("Enhanced realism (RS)", "radiance scaling alone: the render's own light, with the "
                              "bumps' contrast raised, no lines."),
]


def _compositor_lines():
    from expressive_addon.blender.compositor import groups
    return groups.lines_supported()


def plan(compositor_lines=None):
    """The pictures of the default gallery on this Blender (or with
    ``compositor_lines`` given: 5.x True, 4.5 False), in render order."""
    if compositor_lines is None:
        compositor_lines = _compositor_lines()
    items = [
        Item("relief_beauty.png", "shading", "Plain render",
             "Cycles, the scene's own materials: the reference for the styles beside it.",
             "render", "relief", 16),
        Item("relief_descriptor.png", "message", "Curvature descriptor",
             "Mean curvature seen from the camera: the engraved grooves orange "
             "(concave), their rims and the tablet's edges blue (convex), outlines black.",
             "python", "relief", 2),
        Item("relief_descriptor_importance.png", "message", "Descriptor with a focus distance",
             "A focus distance at the tablet's near edge: full detail there, a coarser "
             "scale towards the far edge (subtle on this shallow tablet).",
             "python", "relief", 0.5),
        Item("relief_descriptor_far.png", "message", "Descriptor, camera twice as far",
             "Same colour scale: the automatic level of detail keeps the letters and rings "
             "as the tablet shrinks on screen.", "python", "relief", 0.5),
        Item("relief_style_radiance_scaling_cycles.png", "shading", "Radiance Scaling",
             "Light is scaled by curvature: convex edges catch more, grooves less, so every "
             "engraved stroke gets a crisp rim.", "material", "relief_styles", 18),
        Item("relief_style_pencil_cycles.png", "shading", "Pencil",
             "A relief map in pencil tones: dark where the surface turns away, paper where it "
             "faces the viewer; the stone's fine grain shows as speckle.",
             "material", "relief_styles", 17, optional=True),
        Item("relief_deferred_radiance_scaling_cycles.png", "shading",
             "Radiance Scaling, deferred",
             "The same style applied after the render, on its light passes, by Blender's own "
             "compositor: no material is touched.", "compositor", "relief_deferred", 27),
        Item("scan_beauty.png", "lines", "Plain render",
             "Blender's own render of the rock, Cycles without its denoiser: the frame "
             "every picture beside it starts from.", "render", "scan_freestyle", 9),
        Item("scan_freestyle.png", "lines", "Freestyle",
             "Blender's built-in lines, default line set, on the same render: the outline, "
             "doubled and broken where bumps graze it, and nothing inside.", "freestyle",
             "scan_freestyle", 11),
    ]
    for name, why in SCAN_PRESETS:
        slug = render_gallery.preset_slug(name)
        has_lines = name != "Enhanced realism (RS)"
        if compositor_lines or not has_lines:
            items.append(Item("scan_compositor_%s.png" % slug, "lines", name,
                              "Preset %s, set up for Expressive Compositing and rendered by "
                              "Blender itself (F12, blender -b): %s" % (name, why),
                              "compositor", "scan_compositor", 14))
        else:
            items.append(Item("scan_python_%s.png" % slug, "lines", name,
                              "Preset %s through the Python stage (render --preset; Blender "
                              "4.5's compositor draws no lines): %s" % (name, why),
                              "python", "scan_python", 21))
    if compositor_lines:
        items.append(Item("scan_python_comic_ink.png", "lines", "Comic ink, Python stage",
                          "The same preset through the Python stage (render --preset, "
                          "materials and NumPy lines) instead of the compositor.",
                          "python", "scan_python", 21, optional=True))
    return items


# --------------------------------------------------------------------------
# producers: each renders the items whose ``producer`` is its key, calling
# ``done(path)`` after every file


def _open(blend_dir, name):
    bpy.ops.wm.open_mainfile(filepath=os.path.join(blend_dir, name + ".blend"))
    return bpy.context.scene


def produce_relief(items, ctx, done):
    """The plain render and the three descriptor views of the relief."""
    from expressive_addon.blender.passes_io import images, passes
    from expressive_addon.core import visualise
    scene = _open(ctx.blend_dir, "relief")
    p = passes.render_passes(scene, 1, engine="CYCLES", samples=ctx.samples,
                             resolution_percentage=ctx.pct(100))
    done(images.write_png(os.path.join(ctx.out, "relief_beauty.png"),
                          visualise.linear_to_srgb(p.beauty[..., :3])))
    # the camera pulled back is rendered for its normal and depth passes alone: a few
    # samples and no denoiser (which only touches the beauty) are enough
    denoise = scene.cycles.use_denoising
    scene.cycles.use_denoising = False
    try:
        desc, files = render_gallery.descriptor_views("relief", p, scene, 1, ctx.out,
                                                      ctx.pct(100), min(ctx.samples, 4), "CYCLES")
    finally:
        scene.cycles.use_denoising = denoise
    ctx.relief = (scene, desc)
    for f in files:
        done(f)


def produce_relief_styles(items, ctx, done):
    """Material styles on the relief (the full gallery's code, two styles, Cycles)."""
    scene, desc = ctx.relief
    ids = [it.file[len("relief_style_"):-len("_cycles.png")].upper() for it in items]
    render_gallery.render_styles("relief", scene, 1, desc, ctx.out, ctx.pct(100), ctx.samples,
                                 ("CYCLES",), ctx.log, only=ids, done=done)


def produce_relief_deferred(items, ctx, done):
    """Deferred styles on the relief: Blender's own render through the compositor."""
    scene, desc = ctx.relief
    keys = [it.file[len("relief_deferred_"):-len("_cycles.png")].upper() for it in items]
    render_gallery.render_deferred("relief", scene, 1, desc, ctx.out, ctx.pct(100), ctx.samples,
                                   ("CYCLES",), ctx.log, only=keys, done=done)


def _blender_render(scene, path):
    """Blender's own render of ``scene`` (its view transform) into the PNG ``path``."""
    r = scene.render
    r.image_settings.file_format = 'PNG'
    r.image_settings.color_mode = 'RGB'
    r.use_file_extension = False
    r.filepath = path
    bpy.ops.render.render(write_still=True)
    return path


def _scan_scene(ctx):
    scene = _open(ctx.blend_dir, "scan")
    r = scene.render
    r.engine = 'CYCLES'
    r.resolution_percentage = ctx.pct(100)
    r.compositor_device = 'CPU'          # this machine's GPU device is software OpenGL
    r.use_stamp = False
    scene.cycles.samples, scene.cycles.device = int(ctx.samples), 'CPU'
    scene.cycles.use_adaptive_sampling = False
    # OpenImageDenoise would add about 10 s a frame on 2 cores (and Denoise nodes on the
    # light passes a deferred style reads); the rock is clean at 16 samples without it
    scene.cycles.use_denoising = False
    scene.frame_set(1)
    return scene


def produce_scan_freestyle(items, ctx, done):
    """The scan plain and with Freestyle's default line set: Blender's own renders."""
    scene = _scan_scene(ctx)
    r, vl = scene.render, scene.view_layers[0]
    r.use_freestyle = False
    done(_blender_render(scene, os.path.join(ctx.out, "scan_beauty.png")))
    r.use_freestyle = vl.use_freestyle = True
    vl.freestyle_settings.as_render_pass = False
    render_gallery.ensure_line_styles(vl)
    done(_blender_render(scene, os.path.join(ctx.out, "scan_freestyle.png")))


def _preset_by_file(items, prefix):
    from expressive_addon.blender.pipeline import presets
    shipped = presets.shipped()
    by_slug = {render_gallery.preset_slug(n): n for n in shipped}
    return [(it, by_slug[it.file[len(prefix):-len(".png")]]) for it in items], shipped


def produce_scan_compositor(items, ctx, done):
    """Shipped presets set up for Expressive Compositing, then Blender's own render."""
    import expressive_addon
    from expressive_addon.blender.compositor import setup
    from expressive_addon.blender.pipeline import presets
    todo, shipped = _preset_by_file(items, "scan_compositor_")
    scene = _scan_scene(ctx)
    registered_here = not expressive_addon._registered
    if registered_here:
        expressive_addon.register()
    try:
        for item, name in todo:
            if setup.is_set_up(scene):
                setup.remove(scene)
            setup.setup(scene)
            presets.apply(scene, presets.load(shipped[name]), form='DEFERRED')   # syncs the nodes
            done(_blender_render(scene, os.path.join(ctx.out, item.file)))
        setup.remove(scene)
    finally:
        if registered_here:
            expressive_addon.unregister()


def produce_scan_python(items, ctx, done):
    """Shipped presets through the Python stage: the product's ``render --preset``."""
    import shutil
    from expressive_addon import cli
    todo, _shipped = _preset_by_file(items, "scan_python_")
    blend = os.path.join(ctx.blend_dir, "scan.blend")
    for item, name in todo:
        folder = os.path.join(ctx.out, "_frames_" + item.file[:-4])
        argv = ["render", blend, "--frames", "1", "--output", folder, "--engine", "CYCLES",
                "--samples", str(ctx.samples), "--resolution-percentage", str(ctx.pct(100)),
                "--preset", name, "--overwrite"]
        code = cli.main(argv)
        src = os.path.join(folder, "frame_0001.png")
        if code != 0 or not os.path.isfile(src):
            raise RuntimeError("render --preset %r exited %d and wrote no frame" % (name, code))
        dst = os.path.join(ctx.out, item.file)
        os.replace(src, dst)
        shutil.rmtree(folder, ignore_errors=True)
        done(dst)


#: producer key -> function(items, ctx, done); run in this order.
PRODUCERS = {
    "relief": produce_relief,
    "relief_styles": produce_relief_styles,
    "relief_deferred": produce_relief_deferred,
    "scan_freestyle": produce_scan_freestyle,
    "scan_compositor": produce_scan_compositor,
    "scan_python": produce_scan_python,
}

#: The scenes each producer opens (built first).
SCENES = {"relief": "relief", "relief_styles": "relief", "relief_deferred": "relief",
          "scan_freestyle": "scan", "scan_compositor": "scan", "scan_python": "scan"}


# --------------------------------------------------------------------------
# the page

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:0 auto;max-width:1500px;
padding:24px 32px;background:#f4f2ee;color:#222;line-height:1.4}
h1{font-size:28px;margin:0 0 4px}h2{font-size:20px;margin:32px 0 4px}
p.lead{margin:0 0 4px;max-width:70em}p.note{color:#555;font-size:14px;margin:2px 0}
.grid{display:flex;flex-wrap:wrap;gap:18px;margin-top:12px}
figure{margin:0;width:340px;background:#fff;border-radius:6px;box-shadow:0 1px 3px #0002;
overflow:hidden}
figure.wide{width:420px}
figure img{display:block;width:100%;height:auto;background:#ddd}
figcaption{padding:8px 10px 10px;font-size:14px}
figcaption b{display:block;font-size:15px}
.path{display:inline-block;font-size:12px;padding:1px 7px;border-radius:9px;margin:3px 0;
background:#e6e1d8;color:#333}
.path.compositor{background:#d7e6f5}.path.material{background:#f3e2c9}
.path.python{background:#dcefd9}.path.freestyle{background:#eadcf2}
footer{margin-top:36px;color:#666;font-size:13px}
"""


def write_page(out_dir, items, note="", elapsed=None):
    """``index.html`` in ``out_dir``: every item of ``items`` under its section,
    titled, with its sentence and path, a link to the full-size file."""
    esc = html.escape
    parts = ["<!doctype html>", "<html lang='en'><head><meta charset='utf-8'>",
             "<meta name='viewport' content='width=device-width, initial-scale=1'>",
             "<title>Expressive Rendering: the demo</title><style>%s</style></head><body>" % _CSS,
             "<h1>Expressive Rendering for Blender</h1>",
             "<p class='lead'>A Blender extension that shows the <em>shape</em> of objects in "
             "renders and animations: a per-pixel curvature descriptor (the message) and styles "
             "that read it, shape-enhancing shading and implicit-brush lines (R. Vergne's "
             "thesis, 2010). Click a picture for its full size.</p>"]
    paths = "; ".join("<span class='path %s'>%s</span>" % (k, esc(v)) for k, v in PATHS.items()
                      if k in {it.path for it in items})
    parts.append("<p class='note'>What made each picture: %s. <i>Material</i>: a shading node "
                 "group in the objects' materials. <i>Deferred compositor</i>: node groups in "
                 "Blender's compositor after the render (F12, <code>blender -b</code>, no Python at "
                 "render time). <i>Python stage</i>: the extension's NumPy code on the render's "
                 "passes.</p>" % paths)
    if note:
        parts.append("<p class='note'>%s</p>" % esc(note))
    for key, heading, lead in GROUPS:
        mine = [it for it in items if it.group == key]
        if not mine:
            continue
        parts.append("<section id='%s'><h2>%s</h2><p class='lead'>%s</p><div class='grid'>"
                     % (key, esc(heading), esc(lead)))
        for it in mine:
            wide = " class='wide'" if it.group == "lines" else ""
            parts.append(
                "<figure%s><a href='%s'><img src='%s' alt='%s' loading='eager'></a>"
                "<figcaption><b>%s</b><span class='path %s'>%s</span><br>%s</figcaption></figure>"
                % (wide, esc(it.file), esc(it.file), esc(it.title), esc(it.title), it.path,
                   esc(PATHS[it.path]), esc(it.sentence)))
        parts.append("</div></section>")
    made = "Blender %s" % bpy.app.version_string
    if elapsed is not None:
        made += ", %d min %02d s" % divmod(int(round(elapsed)), 60)
    parts.append("<footer>Made by <code>tools/demo.sh</code> (%s). <code>tools/demo.sh --full"
                 "</code> renders the whole gallery: every style in both engines, every preset, "
                 "every scene, the turntable animation.</footer></body></html>" % esc(made))
    path = os.path.join(out_dir, "index.html")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(parts))
    return path


# --------------------------------------------------------------------------
# the run

#: Seconds the default run should stay within (the issue's five minutes, less a margin).
BUDGET = 270


def _clock(seconds):
    m, s = divmod(int(round(max(seconds, 0))), 60)
    return "%d:%02d" % (m, s)


class Progress:
    """A line per picture: how many, the elapsed time, an estimate of what remains
    (the remaining items' costs, scaled by this run's speed so far) and what it is."""

    def __init__(self, items, log, t0=None):
        self.items, self.log = items, log
        self.t0 = time.time() if t0 is None else t0
        self.done = []

    def __call__(self, path):
        name = os.path.basename(path)
        item = next((it for it in self.items if it.file == name), None)
        if item is None:
            return
        self.done.append(item)
        elapsed = time.time() - self.t0
        estimate = self.left()
        self.log("[%2d/%d] %s elapsed, about %s left: %s (%s, %s)" % (
            len(self.done), len(self.items), _clock(elapsed), _clock(estimate), item.title,
            PATHS[item.path], name))


    def left(self, skip=()):
        """Seconds the items not done yet (less ``skip``) should take, at this run's
        speed so far."""
        spent = sum(it.cost for it in self.done)
        left = sum(it.cost for it in self.items if it not in self.done and it not in skip)
        return left * ((time.time() - self.t0) / spent) if spent else left


class _Context:
    def __init__(self, out, blend_dir, samples, scale, log):
        self.out, self.blend_dir, self.samples, self.scale, self.log = (
            out, blend_dir, samples, scale, log)
        self.relief = None

    def pct(self, percentage):
        return max(1, int(round(percentage * self.scale)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "out"))
    ap.add_argument("--blend-dir", default=build_demos.DEMO_DIR,
                    help="where the demo .blend files are built")
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples")
    ap.add_argument("--scale", type=float, default=1.0,
                    help="resolution factor (relief 640x480, scan 960x720 at 1)")
    ap.add_argument("--quiet", action="store_true", help="only the progress lines")
    ap.add_argument("--budget", type=float, default=BUDGET,
                    help="seconds: optional pictures are left out where the estimate passes it "
                         "(0: never)")
    args = ap.parse_args(argv)
    t0 = time.time()

    def log(msg):
        print(msg, flush=True)

    def detail(msg):
        if not args.quiet:
            log(msg)

    items = plan()
    note = ""
    if not _compositor_lines():
        note = ("Blender %s: the compositor draws no lines before Blender 5, so the presets "
                "with lines went through the Python stage here." % bpy.app.version_string)
        log("note: " + note)
    os.makedirs(args.out, exist_ok=True)
    for it in items:                  # the folder is the demo's own: no stale pictures
        if os.path.exists(os.path.join(args.out, it.file)):
            os.remove(os.path.join(args.out, it.file))
    scenes = sorted({SCENES[it.producer] for it in items})
    log("Expressive Rendering demo: %d pictures on Blender %s into %s (about %s on 2 cores)"
        % (len(items), bpy.app.version_string, args.out,
           _clock(sum(it.cost for it in items) * max(args.scale, 0.1) ** 2)))
    build_demos.main(["--out", args.blend_dir, "--only", ",".join(scenes)])
    progress = Progress(items, log, t0)
    ctx = _Context(args.out, args.blend_dir, args.samples, args.scale, detail)
    for key, producer in PRODUCERS.items():
        mine = [it for it in items if it.producer == key]
        extra = [it for it in mine if it.optional]
        dropped = []
        # later optional pictures can still be left out: count only what must be made
        later = [it for it in items if it.optional and it.producer != key
                 and it not in progress.done]
        while extra and args.budget and time.time() - t0 + progress.left(later) > args.budget:
            it = extra.pop()
            items.remove(it)
            dropped.append(it.file)
        if dropped:
            mine = [it for it in mine if it.file not in dropped]
            skipped = ("left out %s: this run would pass %d s with %s (the machine is slower "
                       "than usual now)" % (", ".join(dropped), args.budget,
                                            "them" if len(dropped) > 1 else "it"))
            log(skipped)
            note = (note + " " if note else "") + skipped[0].upper() + skipped[1:] + "."
        if mine:
            producer(mine, ctx, progress)
    missing = [it.file for it in items if not os.path.isfile(os.path.join(args.out, it.file))]
    if missing:
        raise RuntimeError("the demo did not write %s" % ", ".join(missing))
    elapsed = time.time() - t0
    page = write_page(args.out, items, note, elapsed)
    log("done: %d pictures in %d min %02d s" % ((len(items),) + divmod(int(round(elapsed)), 60)))
    log("open %s" % page)
    return [os.path.join(args.out, it.file) for it in items] + [page]


if __name__ == "__main__":
    main()
