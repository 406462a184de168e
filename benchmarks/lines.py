"""Lines stage time beside Freestyle's added render time, at three mesh complexities.

Run (from the repository root, with a bpy-module Python)::

    python benchmarks/lines.py [--quick] [--repeat N] [--sizes 1024x768,1920x1080]
                               [--triangles 10000,100000,1000000] [--iterations 0,10,30]

Scene: one closed, smooth "blob" (a sphere with two octaves of sinusoidal
relief, r = 1 + 0.12 sin 6phi sin 5theta + 0.05 sin(13phi + 1) sin 11theta),
tessellated from the same analytic surface at about 10k, 100k and 1M
triangles (counted from the mesh's loop triangles), a perspective camera, a
sun and a grey world. The image is the same at every complexity; only the
mesh grows.

For each complexity and frame size:

* passes: one Cycles render (1 sample) through ``passes.render_passes``
  gives the normal and depth our lines start from (untimed);
* ours, given the passes, one line layer with a 10-pixel footprint (ink,
  ``brushes.render(size=10, ink_width=2)``) at each diffusion iteration count:
  - contour: ``features('contour', iterations=I)`` + ``singularity`` +
    ``extract_profiles`` + brush and tone map (``brushes.render``), skipping
    depth steps under about 1 % (``lines_flow.CONTOUR_MIN_STEP``): without
    it, ink also draws every kink between the facets of the coarse mesh, and
    the line image (hence the brush's work) would change with the mesh;
  - ridge: the same from ``features('ridge')`` of a descriptor computed with
    ``iterations=I`` (pencil); the descriptor (``descriptor.compute``) is
    timed apart, in its own column;
* Freestyle: the added time of the same Cycles render (1 sample, default
  line set: silhouettes, borders, creases, 3-pixel lines) with
  ``render.use_freestyle`` on minus off, renders alternating off/on.

Every time is a median over ``--repeat`` runs (``--fs-repeat`` render pairs) after
one untimed round; the complexities take turns in every round, so a drift in
the machine's load hits them alike.
Ratios are ours / Freestyle (below 1: ours is faster). The summary gives,
per frame size and iteration count, our time's max / min across the
complexities (goal: within 1.2 while Freestyle grows), and checks the other
goals: faster than Freestyle from 100k triangles, at most 1.5 s per 1080p
layer. Cycles uses every CPU; the NumPy stages are mostly single-threaded
(the descriptor uses up to 8 threads).
"""

import argparse
import math
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for p in (ROOT, os.path.join(ROOT, "tests"), os.path.dirname(os.path.abspath(__file__))):
    if p not in sys.path:
        sys.path.insert(0, p)

import numpy as np  # noqa: E402

import bpy  # noqa: E402

import _machine  # noqa: E402
import lines_flow as lf  # noqa: E402
from demo_blend import build_demos as bd  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.passes_io import passes
from expressive_addon.core import descriptor as desc  # noqa: E402

FOOTPRINT = 10.0


# --------------------------------------------------------------------------
# scene


def blob_arrays(rings):
    """(verts, corner indices, corners per face) of the blob with ``rings``
    latitude bands and 2 * ``rings`` meridians: about 4 rings^2 triangles."""
    nu = 2 * rings
    th = np.linspace(0, math.pi, rings + 1)[1:-1]
    ph = np.linspace(0, 2 * math.pi, nu, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    R = 1 + 0.12 * np.sin(6 * P) * np.sin(5 * T) + 0.05 * np.sin(13 * P + 1) * np.sin(11 * T)
    ring_verts = np.stack([R * np.sin(T) * np.cos(P), R * np.sin(T) * np.sin(P), R * np.cos(T)], -1)
    verts = np.concatenate([ring_verts.reshape(-1, 3), [[0, 0, 1], [0, 0, -1]]])
    nr = rings - 1
    j, i = np.meshgrid(np.arange(nr - 1), np.arange(nu), indexing="ij")
    a = (j * nu + i).ravel()
    b = (j * nu + (i + 1) % nu).ravel()
    quads = np.stack([a, a + nu, b + nu, b], 1).ravel()
    top, bottom = nr * nu, nr * nu + 1
    k = np.arange(nu)
    caps_top = np.stack([np.full(nu, top), k, (k + 1) % nu], 1).ravel()
    caps_bottom = np.stack([np.full(nu, bottom), (nr - 1) * nu + (k + 1) % nu, (nr - 1) * nu + k], 1).ravel()
    faces = np.concatenate([quads, caps_top, caps_bottom])
    sizes = np.concatenate([np.full(a.size, 4), np.full(2 * nu, 3)])
    return verts, faces, sizes


def build_scene(targets):
    """A fresh scene with one blob per triangle target, all hidden from the
    render (:func:`show` picks one). Returns (scene, [(object, triangles)])."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    mat = bd.principled_material("BlobMat", (0.7, 0.6, 0.5))
    blobs = []
    for target in targets:
        rings = max(4, int(round(math.sqrt(target / 4.0))))
        me = bd.mesh_from_arrays("Blob%d" % target, *blob_arrays(rings))
        bd.set_smooth(me)
        ob = bd.add_object(scene, "Blob%d" % target, me, mat)
        me.calc_loop_triangles()
        blobs.append((ob, len(me.loop_triangles)))
    bd.add_camera(scene, (0.0, -4.2, 1.2), (0.0, 0.0, 0.0), lens=50.0)
    bd.add_sun(scene, (0.5, 0.7, -0.6))
    bd.add_world(scene, (0.3, 0.3, 0.35), 0.5)
    r = scene.render
    r.engine = compat.CYCLES
    r.resolution_percentage = 100
    r.use_motion_blur = False
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    # The default line set of a factory-settings scene has no line style:
    # Freestyle would draw nothing (or fail, on 4.5).
    for ls in scene.view_layers[0].freestyle_settings.linesets:
        if ls.linestyle is None:
            ls.linestyle = bpy.data.linestyles.new("LineStyle")
    return scene, blobs


def show(blobs, index):
    """Only blob ``index`` renders (and is seen by Freestyle)."""
    for i, (ob, _) in enumerate(blobs):
        ob.hide_render = i != index


# --------------------------------------------------------------------------
# timing


class quiet:
    """Send file descriptors 1 and 2 to /dev/null (Blender's render log)."""

    def __enter__(self):
        sys.stdout.flush()
        sys.stderr.flush()
        self.saved = [os.dup(1), os.dup(2)]
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)

    def __exit__(self, *exc):
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, saved in zip((1, 2), self.saved):
            os.dup2(saved, fd)
            os.close(saved)
        return False


def timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def render_time(scene, freestyle):
    scene.render.use_freestyle = freestyle
    with quiet():
        return timed(bpy.ops.render.render)


def freestyle_added(scene, blobs, size, repeat):
    """Per blob: median of (render with Freestyle - render without) and the
    median render without. Renders alternate off/on, and the blobs take turns
    in every round (drift in the machine's load hits every complexity alike),
    after one untimed round."""
    scene.render.resolution_x, scene.render.resolution_y = size
    added = [[] for _ in blobs]
    off = [[] for _ in blobs]
    for rnd in range(repeat + 1):
        for i in range(len(blobs)):
            show(blobs, i)
            t_off = render_time(scene, False)
            t_on = render_time(scene, True)
            if rnd:
                added[i].append(t_on - t_off)
                off[i].append(t_off)
    scene.render.use_freestyle = False
    return [statistics.median(a) for a in added], [statistics.median(o) for o in off]


def contour_layer(depth, iterations):
    """features + singularity + profiles + brush + tone map (``lines_flow``)."""
    return lf.contour_layer(depth, iterations=iterations, min_step=lf.CONTOUR_MIN_STEP,
                            mode="ink", size=FOOTPRINT, ink_width=2.0)


def ours(frames, iterations, repeat):
    """Per frame's passes: median times of the contour layer, the ridge layer
    (descriptor given) and the descriptor, and the layers' line coverage.
    The frames take turns in every round, after one untimed round."""
    n = len(frames)
    tc, tr, td = ([[] for _ in range(n)] for _ in range(3))
    cover = [None] * n
    for rnd in range(repeat + 1):
        for i, p in enumerate(frames):
            box = {}

            def descriptor():
                box["d"] = desc.compute(p.normal, p.depth, foreshortening=0.4,
                                        iterations=iterations)

            t_c = timed(lambda: box.__setitem__("c", contour_layer(p.depth, iterations)))
            t_d = timed(descriptor)
            scale = lf.ridge_height_scale(box["d"])
            t_r = timed(lambda: box.__setitem__("r", lf.ridge_layer(
                box["d"], p.depth, height_scale=scale, size=FOOTPRINT)))
            cover[i] = (float(box["c"][..., 3].mean()), float(box["r"][..., 3].mean()))
            if rnd:
                tc[i].append(t_c)
                tr[i].append(t_r)
                td[i].append(t_d)
    med = statistics.median
    spread = max(max(t) / min(t) for t in tc)
    return [(med(tc[i]), med(tr[i]), med(td[i]), cover[i]) for i in range(n)], spread


# --------------------------------------------------------------------------


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="1024x768 only, 10k and 100k triangles, iterations 0 and 10, one repeat")
    ap.add_argument("--repeat", type=int, default=None,
                    help="timed runs per median of our stages (default 5; --quick 1)")
    ap.add_argument("--fs-repeat", type=int, default=None,
                    help="timed off/on render pairs per Freestyle median (default 3; --quick 1)")
    ap.add_argument("--sizes", default=None, help="frame sizes, e.g. 1024x768,1920x1080")
    ap.add_argument("--triangles", default=None, help="mesh complexities, e.g. 10000,100000,1000000")
    ap.add_argument("--iterations", default=None, help="diffusion iterations, e.g. 0,10,30")
    args = ap.parse_args(argv)
    repeat = args.repeat or (1 if args.quick else 5)
    fs_repeat = args.fs_repeat or (1 if args.quick else 3)
    sizes = _machine.parse_sizes(args.sizes or ("1024x768" if args.quick else "1024x768,1920x1080"))
    tris = [int(t) for t in (args.triangles or ("10000,100000" if args.quick
                                                 else "10000,100000,1000000")).split(",")]
    iters = [int(i) for i in (args.iterations or ("0,10" if args.quick else "0,10,30")).split(",")]
    if not bpy.app.build_options.freestyle:
        sys.exit("this bpy module is built without Freestyle: nothing to compare against")

    print("Blender %s, numpy %s, python %s, %d CPUs; Cycles CPU 1 sample; %g-pixel footprint; "
          "medians of %d (ours) and %d (Freestyle) after an untimed round"
          % (bpy.app.version_string, np.__version__, sys.version.split()[0], os.cpu_count(),
             FOOTPRINT, repeat, fs_repeat))
    print("load average at the start %s" % " ".join("%.1f" % x for x in os.getloadavg()))
    t_start = time.perf_counter()
    with quiet():
        scene, blobs = build_scene(tris)
    print("meshes: %s triangles" % ", ".join(str(c) for _, c in blobs), flush=True)
    rows = []  # (size, tris, iters, contour, ridge, desc, fs_added, render_off, cover)
    spread = {}  # (size, iters): largest max/min of one complexity's contour runs
    for size in sizes:
        frames = []
        for i in range(len(blobs)):
            show(blobs, i)
            with quiet():
                frames.append(passes.render_passes(scene, engine='CYCLES', samples=1,
                                                   resolution=size, resolution_percentage=100))
        fs, off = freestyle_added(scene, blobs, size, fs_repeat)
        print("  %dx%d Freestyle added: %s (%.0f s so far)"
              % (size[0], size[1], ", ".join("%.3f s" % f for f in fs),
                 time.perf_counter() - t_start), flush=True)
        for it in iters:
            res, spread[(size, it)] = ours(frames, it, repeat)
            for (_, count), f, o, (tc, tr, td, cover) in zip(blobs, fs, off, res):
                rows.append((size, count, it, tc, tr, td, f, o, cover))
            print("  %dx%d, %d iterations: contour %s (%.0f s so far)"
                  % (size[0], size[1], it, ", ".join("%.3f s" % r[0] for r in res),
                     time.perf_counter() - t_start), flush=True)
        del frames

    print()
    print("%-10s %9s %4s | %9s %8s %8s | %9s %9s | %7s %9s | %s"
          % ("size", "triangles", "iter", "contour s", "ridge s", "descr s", "FS added", "render",
             "ours/FS", "ridge+d/FS", "cover contour, ridge"))
    for size, count, it, tc, tr, td, fs, off, cover in rows:
        print("%-10s %9d %4d | %9.3f %8.3f %8.3f | %8.3fs %8.3fs | %7.2f %9.2f | %.3f, %.3f"
              % ("%dx%d" % size, count, it, tc, tr, td, fs, off, tc / fs, (tr + td) / fs,
                 cover[0], cover[1]))

    print()
    print("ours max/min across complexities (goal <= 1.2). The contour images are alike at every\n"
          "complexity (coverage column): set their spread beside the run-to-run spread of one\n"
          "complexity. The ridge images are not: at few iterations the descriptor sees the facets\n"
          "of the coarse meshes (more, staircase ridges). Then Freestyle's growth:")
    ok_flat, ok_fast, ok_budget = True, True, True
    for size in sizes:
        fs_by = {}
        for it in iters:
            sel = [r for r in rows if r[0] == size and r[2] == it]
            c = [r[3] for r in sel]
            rd = [r[4] + r[5] for r in sel]
            fs_by = {r[1]: r[6] for r in sel}
            print("  %dx%d iter %2d: contour %.2f (run-to-run spread up to %.2f), "
                  "ridge+descriptor %.2f" % (size[0], size[1], it, max(c) / min(c),
                                             spread[(size, it)], max(rd) / min(rd)))
            ok_flat &= max(c) / min(c) <= 1.2
            for r in sel:
                if r[1] >= 90000 and r[3] >= r[6]:
                    ok_fast = False
                if size == (1920, 1080) and r[3] > 1.5:
                    ok_budget = False
        counts = sorted(fs_by)
        print("  %dx%d Freestyle added: %s (max/min %.1f)"
              % (size[0], size[1], ", ".join("%.2fs @ %d" % (fs_by[k], k) for k in counts),
                 max(fs_by.values()) / max(min(fs_by.values()), 1e-9)))
    print("goals (contour layer): flat within 1.2x: %s; faster than Freestyle from ~100k "
          "triangles: %s; <= 1.5 s per 1080p layer: %s"
          % ("yes" if ok_flat else "NO",
             ("yes" if ok_fast else "NO") if max(c for _, c in blobs) >= 90000 else "not measured",
             ("yes" if ok_budget else "NO") if (1920, 1080) in sizes else "not measured"))
    print("total %.0f s; load average at the end %s (other processes share these CPUs: "
          "a load above the CPU count slows every number)"
          % (time.perf_counter() - t_start, " ".join("%.1f" % x for x in os.getloadavg())))


if __name__ == "__main__":
    main()
