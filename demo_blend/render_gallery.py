"""The main job: build the demo scenes and render the gallery of what works into a folder.

Usage (from the repository root, with a bpy-module Python; ``tools/demo.sh``
does the set-up and calls this)::

    python demo_blend/render_gallery.py [--out out] [--percentage 75] [--samples 16]
                                        [--engine CYCLES|EEVEE] [--only relief,wavy]

For every demo scene it writes, into ``--out``:

* ``<scene>_beauty.png``  the render (sRGB display of scene-linear RGBA);
* ``<scene>_normal.png``  camera-space normals as colour, (n + 1) / 2;
* ``<scene>_depth.png``   view-axis depth as grey (near white, background black);
* ``passes/<scene>.<frame>.exr``  the float passes as a multilayer EXR.

Existing files in ``--out`` are replaced (the folder is the gallery's own).
"""

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import bpy  # noqa: E402

from demo_blend import build_demos  # noqa: E402
from expressive_addon.blender import exr, images, passes  # noqa: E402
from expressive_addon.core import visualise  # noqa: E402

#: (scene, frames) shown in the gallery.
GALLERY = [("relief", [1]), ("wavy", [1]), ("turntable", [1, 7]), ("deforming", [13])]


def render_scene(name, frames, out_dir, blend_dir, percentage, samples, engine, log):
    bpy.ops.wm.open_mainfile(filepath=os.path.join(blend_dir, name + ".blend"))
    scene = bpy.context.scene
    written = []
    for frame in frames:
        t0 = time.time()
        p = passes.render_passes(scene, frame, engine=engine, samples=samples,
                                 resolution_percentage=percentage)
        stem = name if len(frames) == 1 else "%s_f%02d" % (name, frame)
        beauty = visualise.linear_to_srgb(p.beauty[..., :3])
        written += [
            images.write_png(os.path.join(out_dir, stem + "_beauty.png"), beauty),
            images.write_png(os.path.join(out_dir, stem + "_normal.png"),
                             visualise.normal_rgb(p.normal, p.coverage)),
            images.write_png(os.path.join(out_dir, stem + "_depth.png"),
                             visualise.depth_grey(p.depth, p.coverage)),
            p.save(exr.frame_path(os.path.join(out_dir, "passes"), frame, name)),
        ]
        for w in p.warnings:
            log("  warning: " + w)
        log("  %s frame %d: %dx%d, %.1f s" % (name, frame, p.shape[1], p.shape[0], time.time() - t0))
    return written


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "out"))
    ap.add_argument("--blend-dir", default=build_demos.DEMO_DIR,
                    help="where the demo .blend files are built")
    ap.add_argument("--percentage", type=int, default=75, help="resolution percentage (of 640x480)")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--engine", default="CYCLES", choices=["CYCLES", "EEVEE"])
    ap.add_argument("--only", default="", help="comma-separated scene names")
    args = ap.parse_args(argv)

    names = [n for n, _ in GALLERY]
    only = [s for s in args.only.split(",") if s]
    bad = sorted(set(only) - set(names))
    if bad:
        ap.error("unknown scene(s) %s; choose from %s" % (", ".join(bad), ", ".join(names)))
    todo = [(n, f) for n, f in GALLERY if not only or n in only]

    def log(msg):
        print(msg, flush=True)

    os.makedirs(os.path.join(args.out, "passes"), exist_ok=True)
    log("building demo scenes into %s" % args.blend_dir)
    build_demos.main(["--out", args.blend_dir, "--only", ",".join(n for n, _ in todo)])
    written = []
    for i, (name, frames) in enumerate(todo):
        log("[%d/%d] %s" % (i + 1, len(todo), name))
        written += render_scene(name, frames, args.out, args.blend_dir, args.percentage,
                                args.samples, args.engine, log)
    log("wrote %d files into %s" % (len(written), args.out))
    return written


if __name__ == "__main__":
    main()
