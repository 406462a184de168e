"""Live viewport descriptor: refresh time per region size, beside an EEVEE sample at that size.

Run (a bpy-module Python, from the repository root)::

    python benchmarks/viewport.py [--sizes 1280x720,1920x1080] [--repeats 3]
                                  [--render 1920x1080] [--subdivisions 2] [--verbose]

A benchmark, not a test: it asserts nothing, it prints. Scene (built here, in
a fresh file): Suzanne with a Subdivision Surface modifier (``--subdivisions``
viewport levels) and a UV sphere, a sun, a camera; the render size is
``--render`` (it sets the scale: iterations = round(10 * s^2) with s = region
height / render height). The view is a user perspective from another place
than the camera.

Per region size: one untimed refresh (shader compilation, first allocation),
then the median of ``--repeats`` of :func:`viewport.refresh_view` (the whole
refresh: triangle count, raster, descriptor with the scene's backend (AUTO:
NumPy on a software rasteriser), image writes), and of its stages timed
alone: raster (``raster.raster_view``), descriptor (``descriptor_backend``),
image writes (``viewport.write_images``).

Beside it: the closest measurable stand-in for one EEVEE viewport sample,
since no window (so no viewport) exists here: an EEVEE final render of the same
scene at the region's size with one sample (``taa_render_samples = 1``), from
the camera; one untimed render first (shader compilation), then the median of
``--repeats``. A final render also syncs the scene and runs the film and
colour management, so it overstates one viewport sample somewhat.

Under software GL (Mesa llvmpipe) the raster and EEVEE both run on the CPU:
the numbers say little about a real GPU; the header names the renderer.
"""

import argparse
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import mathutils  # noqa: E402
import numpy as np  # noqa: E402

from _machine import cpu_model, load_average, log, quiet_stdout  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_backend, descriptor_frames, gpu_descriptor
from expressive_addon.blender.passes_io import raster
from expressive_addon.blender.pipeline import viewport
from expressive_addon.core import camera as core_camera  # noqa: E402


def build(render, subdivisions):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_monkey_add(size=1.6, location=(-0.6, 0, 0))
    mod = bpy.context.object.modifiers.new("Subdivision", 'SUBSURF')
    mod.levels = mod.render_levels = subdivisions
    bpy.ops.object.shade_smooth()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.7, location=(1.3, 0.3, 0), segments=96,
                                         ring_count=48)
    bpy.ops.object.shade_smooth()
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    scene.collection.objects.link(sun)
    sun.rotation_euler = (0.6, 0.2, 0.4)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = (0, -6, 1.5)
    cam.rotation_euler = (mathutils.Vector((0, 0, 0)) - cam.location).to_track_quat(
        '-Z', 'Y').to_euler()
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = render
    scene.render.resolution_percentage = 100
    scene.render.engine = compat.EEVEE
    return scene


def look_at(eye, target=(0.0, 0.0, 0.0)):
    eye = mathutils.Vector(eye)
    rot = (mathutils.Vector(target) - eye).to_track_quat('-Z', 'Y').to_matrix().to_4x4()
    return np.linalg.inv(np.array(mathutils.Matrix.Translation(eye) @ rot, dtype=np.float64))


def projection(w, h):
    return core_camera.projection_matrix(
        'PERSP', lens=35.0, sensor_width=36.0, sensor_height=24.0, sensor_fit='AUTO',
        ortho_scale=1.0, shift_x=0.0, shift_y=0.0, clip_start=0.1, clip_end=100.0,
        width=w, height=h)


def median_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="1280x720,1920x1080")
    ap.add_argument("--render", default="1920x1080")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--subdivisions", type=int, default=2)
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args()
    sizes = [tuple(int(v) for v in s.split("x")) for s in a.sizes.split(",")]
    render = tuple(int(v) for v in a.render.split("x"))
    quiet = not a.verbose

    scene = build(render, a.subdivisions)
    compat.ensure_gpu()
    dg = bpy.context.evaluated_depsgraph_get()
    tris = viewport.count_triangles(dg)
    ok, why = gpu_descriptor.available()
    log("viewport refresh benchmark: Blender %s, Python %s" % (bpy.app.version_string,
                                                              sys.version.split()[0]))
    log("machine: %s, %d CPUs, load %s" % (cpu_model(), os.cpu_count() or 0, load_average()))
    log("GL: %s (%s)" % (why if ok else "unavailable: " + why,
                         "software rasteriser" if gpu_descriptor.is_software_renderer()
                         else "hardware"))
    log("scene: %d triangles; render %dx%d; descriptor backend %s, %d iterations at render size"
        % (tris, render[0], render[1], scene.expressive.backend if hasattr(scene, "expressive")
           else "AUTO (NumPy here)", 10))
    view = look_at((4.0, -5.0, 2.5))
    settings = descriptor_frames.DescriptorSettings(backend='AUTO')
    rows = []
    for w, h in sizes:
        proj = projection(w, h)
        with quiet_stdout(quiet):
            viewport.refresh_view(scene, dg, view, proj, w, h, render_size=render)   # warm-up
        total = median_time(lambda: viewport.refresh_view(scene, dg, view, proj, w, h,
                                                          render_size=render), a.repeats)
        cam = viewport.view_camera(view, proj, w, h)
        p = raster.raster_view(dg, cam)
        t_raster = median_time(lambda: raster.raster_view(dg, cam), a.repeats)
        s = viewport.view_scale(h, render[1])
        iters = viewport.scaled_iterations(settings.iterations, s)
        holder = {}

        def desc():
            holder["d"], holder["used"], _m = descriptor_backend.compute(
                p.normal, p.depth, backend='AUTO', foreshortening=settings.foreshortening,
                iterations=iters, pixel_size=None if s == 1 else 1.0 / s)
        t_desc = median_time(desc, a.repeats)
        t_write = median_time(lambda: viewport.write_images(holder["d"]), a.repeats)

        scene.render.resolution_x, scene.render.resolution_y = w, h
        compat.set_eevee_samples(scene, 1)
        with quiet_stdout(quiet):
            bpy.ops.render.render()                                             # warm-up
            t_eevee = median_time(lambda: bpy.ops.render.render(), a.repeats)
        scene.render.resolution_x, scene.render.resolution_y = render
        rows.append((w, h, iters, total, t_raster, t_desc, holder["used"], t_write, t_eevee))

    log("")
    log("%-10s %5s %10s %9s %12s %9s %14s %9s" % (
        "region", "iter", "refresh", "raster", "descriptor", "writes", "EEVEE 1 spp*",
        "ratio"))
    for w, h, iters, total, t_r, t_d, used, t_w, t_e in rows:
        log("%-10s %5d %8.0f ms %6.0f ms %6.0f ms %-5s %6.0f ms %11.0f ms %8.2fx" % (
            "%dx%d" % (w, h), iters, total * 1e3, t_r * 1e3, t_d * 1e3, used.lower()[:5], t_w * 1e3,
            t_e * 1e3, total / t_e))
    log("* stand-in for one EEVEE viewport sample: a final EEVEE render at the region's size, "
        "1 sample, same scene (no window here). ratio = refresh / that render.")
    log("throttle: at most one refresh every max(%.2f s, 2 x refresh time)"
        % viewport.MIN_INTERVAL_S)


if __name__ == "__main__":
    main()
