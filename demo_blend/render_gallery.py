"""The main job: build the demo scenes and render the gallery of what works into a folder.

Usage (from the repository root, with a bpy-module Python; ``tools/demo.sh``
does the set-up and calls this)::

    python demo_blend/render_gallery.py [--out out] [--percentage 75] [--samples 16]
                                        [--engine CYCLES|EEVEE] [--only relief,wavy]

For every demo scene it writes, into ``--out``:

* ``<scene>_beauty.png``  the render (sRGB display of scene-linear RGBA);
* ``<scene>_normal.png``  camera-space normals as colour, (n + 1) / 2;
* ``<scene>_depth.png``   view-axis depth as grey (near white, background black);
* ``<scene>_descriptor.png``  the view-dependent curvature descriptor (thesis
  fig. 4.7 colours: convex blue, concave orange, silhouettes and creases black);
* ``<scene>_descriptor_far.png``  the same with the camera twice as far, drawn
  with the same colour scale: the automatic level of detail drops fine detail;
* ``<scene>_descriptor_importance.png``  with a focus-distance importance map:
  full detail at the nearest part, the coarse scale further away (fig. 4.7 right);
* relief and turntable (first frame), per engine of ``--style-engines``:
  ``<scene>_style_<style>_<engine>.png``, every shading style as a material,
  and ``<scene>_deferred_<style>_<engine>.png``, every style that has a
  deferred (compositor) form on this Blender, rendered by Blender itself through
  Set Up Expressive Compositing; on relief also
  ``relief_deferred_two_lamps_<style>.png`` (plain and deferred styles under a
  warm lamp from the left and a cool one from the right, first style engine);
* ``<scene>_lines_<style>.png``  implicit-brush line layers (thesis ch. 7-8):
  ridges and valleys in two styles on relief, contours and ridges on the
  turntable and the deforming mesh, ridges of the wavy field (fig. 7.2);
* ``turntable_lines.gif`` / ``.mp4``  the turntable with its lines, every
  other frame (frames in ``turntable_lines/``);
* scan (a scan-like rock, issue 13), at its own 960x720 unless ``--percentage``
  is given: ``scan_freestyle.png``, Freestyle's lines of the same frame
  (default line set, rendered as the Freestyle pass of one Cycles render)
  over white; for every shipped preset, ``scan_preset_<preset>.png``, the
  frame as ``python -m expressive_addon render scan.blend --preset NAME``
  renders it (style and lines), and ``scan_lines_<preset>.png``, that
  preset's line layers alone over white, from the passes of the Freestyle
  render (what ``benchmarks/line_quality.py`` measures);
* ``passes/<scene>.<frame>.exr``  the float passes and descriptor AOVs (multilayer EXR);
* ``index.html``  a contact sheet of all images.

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
import numpy as np  # noqa: E402
from mathutils import Vector  # noqa: E402

from demo_blend import animation, build_demos  # noqa: E402
from expressive_addon.blender.shading import colour, materials
from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.passes_io import exr, images, passes
from expressive_addon.blender.lines import lines_stage
from expressive_addon.core import aov, descriptor, visualise  # noqa: E402
from expressive_addon.core.line_layers import LayerSpec  # noqa: E402

#: (scene, frames) shown in the gallery.
GALLERY = [("relief", [1]), ("wavy", [1]), ("turntable", [1, 7]), ("deforming", [13]),
           ("scan", [1])]

#: Resolution percentage per scene when ``--percentage`` is not given (the
#: scan is measured at its own 960x720, issue 13).
DEFAULT_PERCENTAGE = 75
SCENE_PERCENTAGE = {"scan": 100}


#: Rough minutes per part of the full gallery on 2 cores (for the progress estimate
#: only; styled scenes without their styles count 30 %).
SCENE_MINUTES = {"relief": 6.0, "wavy": 0.7, "turntable": 4.5, "deforming": 0.8, "scan": 3.5,
                 "animation": 1.5}


#: Descriptor settings of the gallery (pixel units: the automatic level of detail).
DESCRIPTOR = dict(foreshortening=0.4, iterations=10)


def _view_scale(desc):
    """Colour scale of the descriptor view: the 90th percentile of |H| on smooth pixels.

    (Scenes that are mostly flat have a tiny median, which would saturate everything.)
    """
    smooth = desc.valid & (desc.conductance > 0)
    return float(np.percentile(np.abs(desc.mean[smooth]), 90)) if smooth.any() else 1.0


def pull_back(scene, distance):
    """Move the scene camera ``distance`` further back along its view axis."""
    cam = scene.camera
    back = cam.matrix_world.to_3x3() @ Vector((0.0, 0.0, 1.0))
    cam.location = cam.location + back.normalized() * distance


def descriptor_views(name, p, scene, frame, out_dir, percentage, samples, engine):
    """The descriptor near, far (same colour scale) and with an importance map."""
    settings = descriptor_frames.DescriptorSettings(**DESCRIPTOR)
    near = descriptor_frames.compute(p, settings)
    scale = _view_scale(near)
    files = [images.write_png(os.path.join(out_dir, name + "_descriptor.png"),
                              descriptor.visualise(near, scale=scale))]
    d = p.depth[p.coverage]
    focus_near, far_depth = float(np.percentile(d, 5)), float(np.percentile(d, 95))
    imp = descriptor_frames.DescriptorSettings(
        importance_mode='DEPTH', focus_distance=focus_near,
        focus_falloff=max(far_depth - focus_near, 1e-3), foreshortening=0.4, iterations=40)
    files.append(images.write_png(os.path.join(out_dir, name + "_descriptor_importance.png"),
                                  descriptor.visualise(descriptor_frames.compute(p, imp), scale=scale)))
    h, w = p.shape
    centre = p.depth[h // 2, w // 2] if p.coverage[h // 2, w // 2] else float(np.median(d))
    loc = scene.camera.location.copy()
    pull_back(scene, float(centre))
    try:
        far_p = passes.render_passes(scene, frame, engine=engine, samples=samples,
                                     resolution_percentage=percentage)
    finally:
        scene.camera.location = loc
    far = descriptor_frames.compute(far_p, settings)
    files.append(images.write_png(os.path.join(out_dir, name + "_descriptor_far.png"),
                                  descriptor.visualise(far, scale=scale)))
    return near, files


#: Scenes whose first frame is also shown in every shading style.
STYLED = ("relief", "turntable")

# Sizes are in pixels at 100 % (the gallery renders at 75 %: 2.5 px lines there).
_INK = dict(mode="ink", size=3.3, footprint="soft", ink_width=2.0, height_scale=0.15,
            threshold=0.5)
_PENCIL = dict(mode="pencil", size=3.3, pencil_sigma=1.3, height_scale=0.2, threshold=0.35)

#: Line styles per scene: (style name, background, layers bottom to top).
LINE_STYLES = {
    "relief": [
        ("ink", "RENDER", [
            LayerSpec(name="valleys", kind="valley", color=(0.05, 0.15, 0.6), **_INK),
            LayerSpec(name="ridges", kind="ridge", color=(0.0, 0.0, 0.0), **_INK)]),
        ("pencil", "PAPER", [
            LayerSpec(name="valleys", kind="valley", color=(0.1, 0.2, 0.5), paper=0.4,
                      interruptions=0.3, **_PENCIL),
            LayerSpec(name="ridges", kind="ridge", color=(0.35, 0.18, 0.05), paper=0.4,
                      interruptions=0.3, **_PENCIL),
            LayerSpec(name="contours", kind="contour", mode="ink", size=2.7,
                      color=(0.1, 0.1, 0.1))]),
    ],
    "wavy": [("ridges", "PAPER", [
        LayerSpec(name="ridges", kind="ridge", mode="pencil", size=4.0, color=(0.1, 0.1, 0.1))])],
    "turntable": [("contours_ridges", "RENDER", [
        LayerSpec(name="ridges", kind="ridge", color=(0.3, 0.12, 0.02), **_PENCIL),
        LayerSpec(name="contours", kind="contour", size=3.3, footprint="soft", ink_width=2.0,
                  color=(0.0, 0.0, 0.0))])],
    "deforming": [("contours_ridges", "RENDER", [
        LayerSpec(name="ridges", kind="ridge", color=(0.3, 0.12, 0.02), **_PENCIL),
        LayerSpec(name="contours", kind="contour", size=3.3, footprint="soft", ink_width=2.0,
                  color=(0.0, 0.0, 0.0))])],
}

#: Frames of the turntable animation with lines (every other frame of 24).
ANIMATION_FRAMES = list(range(1, 25, 2))


def render_lines(stem, scene, p, out_dir, styles=None):
    """Every line style of the scene on the passes ``p``: ``<stem>_lines_<style>.png``."""
    written = []
    view = colour.view_settings(scene)
    for style, background, specs in styles or LINE_STYLES.get(stem.split("_")[0], []):
        settings = lines_stage.LinesSettings(
            specs, background=background, view=view, write_layers=False,
            pixel_scale=p.camera.full_size[1] / scene.render.resolution_y)   # the passes at their %
        comp, _layers = lines_stage.draw(lines_stage.frame_inputs(p, settings), settings)
        written.append(images.write_png(os.path.join(out_dir, "%s_lines_%s.png" % (stem, style)),
                                        comp))
    return written


def render_turntable_animation(out_dir, blend_dir, percentage, samples, engine, log):
    """The turntable with contours and ridges over 12 frames: GIF, MP4 and the PNG frames."""
    bpy.ops.wm.open_mainfile(filepath=os.path.join(blend_dir, "turntable.blend"))
    scene = bpy.context.scene
    folder = os.path.join(out_dir, "turntable_lines")
    os.makedirs(folder, exist_ok=True)
    (_, background, specs), = LINE_STYLES["turntable"]
    settings = lines_stage.LinesSettings(specs, background=background,
                                         view=colour.view_settings(scene), write_layers=False)
    pngs, frames = [], []
    for i, f in enumerate(ANIMATION_FRAMES):
        t0 = time.time()
        p = passes.render_passes(scene, f, engine=engine, samples=samples,
                                 resolution_percentage=percentage)
        comp, _ = lines_stage.draw(lines_stage.frame_inputs(p, settings), settings)
        path = images.write_png(os.path.join(folder, "frame.%04d.png" % f), comp)
        pngs.append(path)
        frames.append(np.round(np.clip(comp[..., :3], 0, 1) * 255).astype(np.uint8))
        log("  turntable lines frame %d (%d/%d): %.1f s" % (f, i + 1, len(ANIMATION_FRAMES),
                                                           time.time() - t0))
    fps = max(1, int(round(scene.render.fps / 2)))
    written = [animation.write_gif(os.path.join(out_dir, "turntable_lines.gif"), frames, fps)]
    try:
        written.append(animation.write_mp4(os.path.join(out_dir, "turntable_lines.mp4"), pngs, fps))
    except (RuntimeError, ValueError) as exc:
        log("  warning: no MP4 (%s); the GIF is written" % exc)
    return written


def render_styles(stem, scene, frame, desc, out_dir, percentage, samples, engines, log,
                  only=None, done=None):
    """Every shading style on every mesh of ``scene``, per engine, beside the plain render
    (``only``: those style ids alone, in that order; ``done(path)`` is called after each).

    The styles read this frame's descriptor (``desc``) in screen space; their
    curvature scale is set so that the 90th percentile of |H| maps to tanh(1).
    The scene's materials are restored after each style.
    """
    descriptor_frames.store_images(desc)
    gain = 1.0 / max(_view_scale(desc), 1e-6)
    scene.cycles.shading_system = True  # OSL, for Light Warping (Cycles on the CPU)
    meshes = [o for o in scene.objects if o.type == 'MESH']
    written = []
    styles = materials.styles()
    if only is not None:
        styles = sorted((s for s in styles if s[0] in only), key=lambda s: list(only).index(s[0]))
    for style_id, _group, st in styles:
        for engine in engines:
            if compat.normalise_engine(engine) not in [compat.normalise_engine(e) for e in st["engines"]]:
                continue
            t0 = time.time()
            made = [m for o in meshes for m in materials.apply_style(o, style_id)]
            for m in made:
                for node in m.node_tree.nodes:
                    sock = node.inputs.get("Curvature Scale") if node.bl_idname == 'ShaderNodeGroup' else None
                    if sock is not None:
                        sock.default_value = gain
            try:
                p = passes.render_passes(scene, frame, engine=engine, samples=samples,
                                         resolution_percentage=percentage)
            finally:
                for o in meshes:
                    materials.restore(o)
                for m in made:
                    bpy.data.materials.remove(m)
            path = os.path.join(out_dir, "%s_style_%s_%s.png" % (stem, style_id.lower(), engine.lower()))
            written.append(images.write_png(path, visualise.linear_to_srgb(p.beauty[..., :3])))
            log("  %s %s (%s): %.1f s" % (stem, st["label"], engine, time.time() - t0))
            if done is not None:
                done(path)
    return written


class _Saved:
    """Attribute values to put back: ``save(owner, names)`` records them; ``restore()``
    sets them again, last saved first."""

    def __init__(self):
        self._items = []

    def save(self, owner, *names):
        for n in names:
            if hasattr(owner, n):
                self._items.append((owner, n, getattr(owner, n)))

    def restore(self):
        for owner, n, v in reversed(self._items):
            try:
                setattr(owner, n, v)
            except (AttributeError, TypeError, ValueError):
                pass
        self._items.clear()


def _deferred_keys(setup):
    """The deferred styles (``setup.DEFERRED_GROUPS`` keys) this Blender runs, in dict order."""
    return [k for k in setup.DEFERRED_GROUPS if setup.deferred_supported(k)]


def _two_lamps(scene):
    """Hide the scene's lights and add a warm (orange) sun from the left, towards the
    camera, and a cool (blue) one from the right, away from it, both low (so the walls
    of a groove facing each way take one lamp's colour). Returns an undo."""
    hidden = [(o, o.hide_render) for o in scene.objects if o.type == 'LIGHT']
    for o, _ in hidden:
        o.hide_render = True
    cam = scene.camera.matrix_world.to_3x3()
    right, back = cam @ Vector((1.0, 0.0, 0.0)), cam @ Vector((0.0, 0.0, 1.0))
    right.z = back.z = 0.0
    right.normalize()
    back.normalize()
    added = []
    for name, rgb, side, front in (("Warm", (1.0, 0.38, 0.06), -1.0, 0.6),
                                   ("Cool", (0.08, 0.35, 1.0), 1.0, -0.3)):
        light = bpy.data.lights.new("Expressive demo %s lamp" % name, 'SUN')
        light.color, light.energy, light.angle = rgb, 3.5, 0.05
        obj = bpy.data.objects.new(light.name, light)
        scene.collection.objects.link(obj)
        towards_lamp = side * right + front * back + Vector((0.0, 0.0, 0.7))
        obj.rotation_euler = (-towards_lamp).to_track_quat('-Z', 'Y').to_euler()
        added.append((obj, light))

    def undo():
        for obj, light in added:
            bpy.data.objects.remove(obj)
            bpy.data.lights.remove(light)
        for o, h in hidden:
            o.hide_render = h
    return undo


def render_deferred(stem, scene, frame, desc, out_dir, percentage, samples, engines, log,
                    two_lamps=False, only=None, done=None):
    """The deferred (compositor) form of every shading style that has one, beside
    :func:`render_styles`: ``<stem>_deferred_<style>_<engine>.png``.

    Each is Blender's own render (what F12 and ``blender -b`` write) of the scene
    set up with Set Up Expressive Compositing and that ``deferred_style``, no line
    layers, on the CPU compositor. The curvature scale is the material gallery's
    gain (90th percentile of |H| -> tanh(1)) on a compositor descriptor of the
    same diffusion steps; radiance scaling at strength 3 on both lobes. Displayed
    with the Standard view transform, like the material gallery. With
    ``two_lamps``, also the plain frame, the deferred X-Toon (5.x), mean-curvature
    cartoon and radiance scaling under a warm lamp from the left and a cool one
    from the right, on the first engine: ``<stem>_deferred_two_lamps_<style>.png``.
    The scene is left as it was (the add-on is registered for the renders if it
    is not). ``only``: those deferred styles alone (where this Blender runs them);
    ``done(path)`` is called after each file written.
    """
    import expressive_addon
    from expressive_addon.blender.compositor import setup
    keys = _deferred_keys(setup)
    wanted = list(setup.DEFERRED_GROUPS) if only is None else list(only)
    keys = [k for k in wanted if k in keys]
    skipped = [k for k in wanted if k not in keys]
    if skipped:
        log("  %s deferred: %s need Blender 5.x here (skipped)" % (
            stem, ", ".join(setup.deferred_label(k) for k in skipped)))
    registered_here = not expressive_addon._registered
    if registered_here:
        expressive_addon.register()
    st = scene.expressive
    r = scene.render
    vl = setup.render_layer(scene)
    tree_before = compat.compositor_tree(scene)
    saved = _Saved()
    saved.save(r, "filepath", "resolution_percentage", "engine", "compositor_device",
               "use_compositing", "use_sequencer", "use_file_extension", "use_stamp")
    saved.save(r.image_settings, "file_format", "color_mode", "color_depth", "compression",
               "media_type")
    saved.save(scene.view_settings, "look", "view_transform", "exposure", "gamma")
    saved.save(scene.cycles, "samples", "use_adaptive_sampling", "shading_system", "device")
    saved.save(scene.eevee, "taa_render_samples")
    frame_before = scene.frame_current
    saved.save(st, "deferred_style", "deferred_curvature_scale", "deferred_diffuse_strength",
               "deferred_specular_strength", "foreshortening", "iterations", "descriptor_scale",
               "importance_mode", "descriptor_on_render", "lines_on_render")
    saved.save(vl, "use_pass_normal", "use_pass_z", *[f for f, _, _ in setup.LIGHT_PASSES])
    for layer in st.line_layers:         # no line layers in these frames
        saved.save(layer, "enabled")
        layer.enabled = False
    written = []
    try:
        gain = 1.0 / max(_view_scale(desc), 1e-6)
        ratio = percentage / 100.0
        st.foreshortening = DESCRIPTOR["foreshortening"]
        st.descriptor_scale, st.importance_mode = 0.0, 'NONE'
        # the compositor diffuses Iterations x (percentage / 100)^2 steps at this size:
        # as many steps as the NumPy descriptor of the gallery (DESCRIPTOR at this size)
        st.iterations = int(round(DESCRIPTOR["iterations"] / (ratio * ratio)))
        st.descriptor_on_render = st.lines_on_render = False
        st.deferred_curvature_scale = gain
        st.deferred_diffuse_strength = st.deferred_specular_strength = 3.0
        if hasattr(r.image_settings, "media_type"):
            r.image_settings.media_type = 'IMAGE'
        r.image_settings.file_format = 'PNG'
        r.image_settings.color_mode = 'RGB'
        r.image_settings.color_depth = '8'
        r.image_settings.compression = 90
        r.resolution_percentage = int(percentage)
        r.compositor_device = 'CPU'      # this machine's GPU device is software OpenGL
        r.use_compositing, r.use_sequencer = True, False
        r.use_file_extension, r.use_stamp = False, False
        scene.view_settings.view_transform = 'Standard'   # as the material gallery shows
        scene.view_settings.exposure, scene.view_settings.gamma = 0.0, 1.0
        scene.cycles.shading_system = False
        scene.cycles.samples, scene.cycles.use_adaptive_sampling = int(samples), False
        scene.cycles.device = 'CPU'
        compat.set_eevee_samples(scene, samples)
        scene.frame_set(frame)
        warmed = set()

        def render(key, engine, path, what):
            try:
                st.deferred_style = key
            except TypeError:        # a group without its panel entry yet
                log("  %s deferred %s: not a Deferred Style choice here (skipped)" % (stem, what))
                return
            r.engine = compat.normalise_engine(engine)
            setup.setup(scene)
            try:
                # The first render that reads a light pass just turned on can return
                # it ~300x too bright (seen on 5.2): one render, not written, first.
                if (r.engine, key in setup.PASS_STYLES) not in warmed:
                    t0 = time.time()
                    bpy.ops.render.render(write_still=False)
                    warmed.update({(r.engine, False), (r.engine, key in setup.PASS_STYLES)})
                    log("  %s deferred warm-up render (%s): %.1f s" % (stem, engine,
                                                                        time.time() - t0))
                t0 = time.time()
                r.filepath = path
                bpy.ops.render.render(write_still=True)
                written.append(path)
                log("  %s deferred %s (%s): %.1f s" % (stem, what, engine, time.time() - t0))
                if done is not None:
                    done(path)
            finally:
                setup.remove(scene)

        for engine in engines:
            for key in keys:
                render(key, engine, os.path.join(out_dir, "%s_deferred_%s_%s.png" % (
                    stem, key.lower(), engine.lower())), setup.deferred_label(key))
        if two_lamps and engines:
            # X-Toon's tones follow the lamps' brightness, the cartoon and the radiance
            # scaling their colours too
            lamp_keys = [k for k in ("XTOON", "MEAN_CURVATURE_CARTOON", "RADIANCE_SCALING")
                         if k in keys]
            undo = _two_lamps(scene)
            try:
                for key in ['NONE'] + lamp_keys:
                    label = "plain" if key == 'NONE' else key.lower()
                    render(key, engines[0], os.path.join(
                        out_dir, "%s_deferred_two_lamps_%s.png" % (stem, label)),
                        "two lamps, %s" % ("plain" if key == 'NONE' else
                                           setup.deferred_label(key)))
            finally:
                undo()
    finally:
        saved.restore()
        scene.frame_set(frame_before)
        tree = compat.compositor_tree(scene)
        if tree_before is None and tree is not None:      # the set-up made it: take it out
            if compat.IS_5:
                scene.compositing_node_group = None
                bpy.data.node_groups.remove(tree)
            else:
                scene.use_nodes = False
        if registered_here:
            expressive_addon.unregister()
    return written


def render_scene(name, frames, out_dir, blend_dir, percentage, samples, engine, log,
                 style_engines=("CYCLES", "EEVEE")):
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
        ]
        if frame == frames[0]:
            desc, files = descriptor_views(stem, p, scene, frame, out_dir, percentage, samples,
                                           engine)
            written += files
            t1 = time.time()
            written += render_lines(stem, scene, p, out_dir)
            if name in LINE_STYLES:
                log("  %s lines: %.1f s" % (stem, time.time() - t1))
            if name in STYLED and style_engines:
                written += render_styles(stem, scene, frame, desc, out_dir, percentage, samples,
                                         style_engines, log)
                written += render_deferred(stem, scene, frame, desc, out_dir, percentage, samples,
                                           style_engines, log, two_lamps=name == "relief")
        else:
            desc = descriptor_frames.compute(p, descriptor_frames.DescriptorSettings(**DESCRIPTOR))
            written.append(images.write_png(os.path.join(out_dir, stem + "_descriptor.png"),
                                            descriptor.visualise(desc, scale=_view_scale(desc))))
        written.append(p.save(exr.frame_path(os.path.join(out_dir, "passes"), frame, name),
                              aov.descriptor_layers(desc), {"descriptor": DESCRIPTOR}))
        if name == "scan" and frame == frames[0]:
            written += render_scan_extras(scene, frame, out_dir,
                                          os.path.join(blend_dir, name + ".blend"), percentage,
                                          samples, log)
            bpy.ops.wm.open_mainfile(filepath=os.path.join(blend_dir, name + ".blend"))
            scene = bpy.context.scene
        for w in p.warnings:
            log("  warning: " + w)
        log("  %s frame %d: %dx%d, %.1f s" % (name, frame, p.shape[1], p.shape[0], time.time() - t0))
    return written


# --------------------------------------------------------------------------
# scan: Freestyle beside every shipped preset (issue 13)


def ensure_line_styles(view_layer):
    """Give every Freestyle line set a line style (a factory scene's default
    line set has none, and Freestyle then draws nothing); add the default line
    set if there is none."""
    import bpy as _bpy
    fs = view_layer.freestyle_settings
    if not len(fs.linesets):
        fs.linesets.new("LineSet")
    for ls in fs.linesets:
        if ls.linestyle is None:
            ls.linestyle = _bpy.data.linestyles.new("LineStyle")


def render_with_freestyle(scene, frame, folder, *, resolution=None, percentage=None, samples=8,
                          freestyle=True):
    """Render ``frame`` of ``scene`` once with Cycles from a temporary copy into a
    multilayer EXR in ``folder``: Combined, Normal, Depth, Cryptomatte, Vector
    (motion blur off) and, with ``freestyle``, Freestyle's default line set as
    its own render pass (``freestyle_settings.as_render_pass``).

    Returns ``(passes, vector (H, W, 4), freestyle RGBA premultiplied (H, W, 4)
    or None)``; the scene is left as it was."""
    scene.frame_set(frame)
    tmp = scene.copy()
    tmp.name = "~expressive_freestyle"
    try:
        st = getattr(tmp, "expressive", None)
        if st is not None:      # the copy's render must not run the after-frame stages
            st.descriptor_on_render = False
            st.lines_on_render = False
        r = tmp.render
        r.engine = compat.CYCLES
        if resolution is not None:
            r.resolution_x, r.resolution_y = int(resolution[0]), int(resolution[1])
        if percentage is not None:
            r.resolution_percentage = int(percentage)
        r.use_motion_blur = False          # Cycles writes no Vector pass with motion blur
        r.use_compositing = False
        r.use_sequencer = False
        r.use_file_extension = True
        r.use_stamp = False
        compat.set_multilayer_exr(r.image_settings)
        tmp.cycles.samples = int(samples)
        tmp.cycles.use_adaptive_sampling = False
        tmp.cycles.use_denoising = False
        tmp.cycles.device = 'CPU'
        tmp.frame_current = frame
        vl = tmp.view_layers[0]
        for other in tmp.view_layers:
            other.use = other == vl
        vl.use_pass_combined = vl.use_pass_normal = vl.use_pass_z = True
        vl.use_pass_vector = True
        vl.use_pass_cryptomatte_object = True
        vl.pass_cryptomatte_depth = 2
        r.use_freestyle = bool(freestyle)
        vl.use_freestyle = bool(freestyle)
        if freestyle:
            vl.freestyle_settings.as_render_pass = True
            ensure_line_styles(vl)
        r.filepath = os.path.join(str(folder), "freestyle_%04d.exr" % frame)
        bpy.ops.render.render(write_still=True, scene=tmp.name, layer=vl.name)
        channels, _ = exr.read_channels(r.filepath)
        p = passes.from_render_file(r.filepath, tmp, frame)
        key = vl.name + ".Vector."
        if key + "X" not in channels:
            raise RuntimeError("no Vector pass in the render (channels: %s)" % sorted(channels))
        vector = np.stack([channels[key + c] for c in "XYZW"], axis=2)
        fs = None
        if freestyle:
            names = [vl.name + ".Freestyle." + c for c in "RGBA"]
            if names[3] not in channels:
                raise RuntimeError("Freestyle was on but the render has no Freestyle pass "
                                   "(channels: %s)" % sorted(channels))
            fs = np.stack([channels.get(n, np.zeros_like(channels[names[3]])) for n in names],
                          axis=2).astype(np.float32)
    finally:
        bpy.data.scenes.remove(tmp)
    return p, vector, fs


def over_white(rgba):
    """Premultiplied RGBA over white paper (RGB)."""
    a = np.clip(rgba[..., 3:4], 0, 1)
    return np.clip(rgba[..., :3] + (1.0 - a), 0, 1)


def preset_slug(name):
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_")


def preset_line_layers(scene, preset_path, inputs_of):
    """The line layers of the preset at ``preset_path`` through the product's
    code path: the preset applied to ``scene`` (its settings and line layers;
    not its style, which only changes the beauty), ``LinesSettings.from_scene``
    and ``lines_stage.draw`` on ``inputs_of(settings)``. Returns
    ``(preset, settings, [(spec, RGBA premultiplied)])``; empty for a preset
    without lines. The scene needs the add-on registered."""
    from expressive_addon.blender.pipeline import presets
    preset = presets.load(preset_path)
    presets.apply(scene, preset, [])
    settings = lines_stage.LinesSettings.from_scene(scene)
    if not settings.enabled:
        return preset, settings, []
    _comp, layers = lines_stage.draw(inputs_of(settings), settings)
    return preset, settings, layers


def render_scan_extras(scene, frame, out_dir, blend_path, percentage, samples, log):
    """Freestyle's lines and every shipped preset on the scan (see the module doc)."""
    import tempfile
    import expressive_addon
    from expressive_addon import cli
    from expressive_addon.blender.pipeline import presets
    written = []
    registered_here = not expressive_addon._registered
    if registered_here:
        expressive_addon.register()
    tmp = tempfile.mkdtemp(prefix="expressive_scan_")
    try:
        t0 = time.time()
        p, _vec, fs = render_with_freestyle(scene, frame, tmp, percentage=percentage,
                                            samples=samples)
        written.append(images.write_png(os.path.join(out_dir, "scan_freestyle.png"),
                                        over_white(fs)))
        log("  scan Freestyle: %.1f s, %dx%d" % (time.time() - t0, p.shape[1], p.shape[0]))
        written += render_scan_compositor(scene, frame, out_dir, percentage, samples, log)
        matrices = lines_stage.object_matrices(scene, p.object_names)
        shipped = presets.shipped()
        for name, path in sorted(shipped.items()):
            t0 = time.time()
            _pre, _settings, layers = preset_line_layers(
                scene, path, lambda st: lines_stage.frame_inputs(p, st, matrices=matrices))
            if layers:
                paper = line_layers_compose([l for _, l in layers])
                written.append(images.write_png(
                    os.path.join(out_dir, "scan_lines_%s.png" % preset_slug(name)), paper))
            log("  scan lines of %r: %.1f s" % (name, time.time() - t0))
    finally:
        if registered_here:
            expressive_addon.unregister()
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)
    # The product's own command, one preset at a time (it opens the file itself).
    for name in sorted(presets.shipped()):
        t0 = time.time()
        folder = os.path.join(out_dir, "scan_preset_frames", preset_slug(name))
        argv = ["render", blend_path, "--frames", str(frame), "--output", folder, "--engine",
                "CYCLES", "--samples", str(samples), "--resolution-percentage", str(percentage),
                "--preset", name, "--overwrite"]
        code = cli.main(argv)
        src = os.path.join(folder, "frame_%04d.png" % frame)
        if code != 0 or not os.path.isfile(src):
            log("  warning: preset %r: the render command exited %d" % (name, code))
            continue
        dst = os.path.join(out_dir, "scan_preset_%s.png" % preset_slug(name))
        os.replace(src, dst)
        written.append(dst)
        log("  scan preset %r (render command): %.1f s" % (name, time.time() - t0))
    import shutil
    shutil.rmtree(os.path.join(out_dir, "scan_preset_frames"), ignore_errors=True)
    return written


def render_scan_compositor(scene, frame, out_dir, percentage, samples, log):
    """The compositor path on the scan: Set Up Expressive Compositing with a contour
    and a ridge layer, then Blender's own render (what F12 and ``blender -b -a``
    write), plain and with the deferred radiance scaling. Blender 5.x draws the
    lines; 4.5 gets the deferred style only."""
    from expressive_addon.blender.compositor import groups, setup
    written = []
    r = scene.render
    saved = (r.filepath, r.image_settings.file_format, r.resolution_percentage, scene.frame_current,
             r.compositor_device, scene.expressive.descriptor_scale)
    st = scene.expressive
    st.line_layers.clear()
    st.descriptor_scale = 0.006          # the scan's fine noise is below this scale
    r.compositor_device = 'CPU'          # this machine's GPU device is software OpenGL
    for kind, size, colour, threshold in (("contour", 3.0, (0.0, 0.0, 0.0), 0.1),
                                          ("ridge", 1.5, (0.25, 0.12, 0.05), 0.4)):
        layer = st.line_layers.add()
        layer.name, layer.kind, layer.size, layer.color = kind.title(), kind, size, colour
        layer.threshold = threshold
    try:
        r.image_settings.file_format = 'PNG'
        r.resolution_percentage = int(percentage)
        scene.frame_set(frame)
        scene.cycles.samples = samples
        for style, name in (('NONE', "scan_compositor.png"),
                            ('RADIANCE_SCALING', "scan_compositor_deferred_rs.png")):
            st.deferred_style = style
            st.deferred_diffuse_strength = st.deferred_specular_strength = 3.0
            t0 = time.time()
            setup.setup(scene)
            r.filepath = os.path.join(out_dir, name)
            bpy.ops.render.render(write_still=True)
            written.append(r.filepath)
            log("  scan compositor (%s%s): %.1f s" % (
                style.lower(), "" if groups.lines_supported() else ", no lines on 4.5",
                time.time() - t0))
    finally:
        setup.remove(scene)
        st.deferred_style = 'NONE'
        st.line_layers.clear()
        r.filepath, r.image_settings.file_format, r.resolution_percentage, _f, dev, scale = saved
        r.compositor_device, st.descriptor_scale = dev, scale
        scene.frame_set(_f)
    return written


def line_layers_compose(layers):
    """Premultiplied line layers, bottom to top, over white paper (RGB)."""
    from expressive_addon.core import line_layers
    return line_layers.compose(layers, "PAPER", paper_color=(1.0, 1.0, 1.0))[..., :3]


def write_index(out_dir, files):
    """``index.html``: a contact sheet of the PNGs, one row per scene."""
    import html
    pngs = [os.path.relpath(f, out_dir) for f in files if f.endswith((".png", ".gif"))]
    rows = {}
    for f in pngs:
        rows.setdefault(f.split("_")[0], []).append(f)
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>Expressive Rendering "
             "gallery</title><style>body{font-family:sans-serif;background:#222;color:#eee}"
             "figure{display:inline-block;margin:4px}img{width:240px}"
             "figcaption{font-size:12px}</style></head><body><h1>Expressive Rendering gallery</h1>"]
    for scene, items in rows.items():
        parts.append("<h2>%s</h2>" % html.escape(scene))
        for f in items:
            parts.append("<figure><img src='%s' alt='%s'><figcaption>%s</figcaption></figure>"
                         % (html.escape(f), html.escape(f), html.escape(f.rsplit(".", 1)[0])))
    parts.append("</body></html>")
    path = os.path.join(out_dir, "index.html")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(parts))
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "out"))
    ap.add_argument("--blend-dir", default=build_demos.DEMO_DIR,
                    help="where the demo .blend files are built")
    ap.add_argument("--percentage", type=int, default=None,
                    help=f"resolution percentage (default {DEFAULT_PERCENTAGE} %% of 640x480; "
                         "the scan: 100 %% of 960x720)")      # argparse formats %% itself
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--engine", default="CYCLES", choices=["CYCLES", "EEVEE"])
    ap.add_argument("--only", default="", help="comma-separated scene names")
    ap.add_argument("--style-engines", default="CYCLES,EEVEE",
                    help="engines of the shading-style renders (comma-separated; empty: none)")
    ap.add_argument("--no-animation", action="store_true",
                    help="skip the turntable animation with lines (GIF and MP4)")
    args = ap.parse_args(argv)

    names = [n for n, _ in GALLERY]
    only = [s for s in args.only.split(",") if s]
    bad = sorted(set(only) - set(names))
    if bad:
        ap.error("unknown scene(s) %s; choose from %s" % (", ".join(bad), ", ".join(names)))
    todo = [(n, f) for n, f in GALLERY if not only or n in only]
    t_start = time.time()
    weights = {n: SCENE_MINUTES.get(n, 1.0) * (1.0 if args.style_engines or n not in STYLED
                                               else 0.3) for n, _ in todo}
    if not args.no_animation and "turntable" in weights:
        weights["animation"] = SCENE_MINUTES["animation"]
    finished = []          # the parts done (scene names, "animation")

    def log(msg):
        """Every line with the elapsed time and an estimate of what remains (from the
        parts' rough weights, scaled by this run's speed once a part is done)."""
        elapsed = time.time() - t_start
        done_w = sum(weights[k] for k in finished)
        left_w = sum(w for k, w in weights.items() if k not in finished)
        size = ((args.percentage or DEFAULT_PERCENTAGE) / DEFAULT_PERCENTAGE) ** 2
        left = left_w * (elapsed / done_w if done_w else 60.0 * min(1.0, size))
        print("[%d:%02d, about %d min left] %s" % (elapsed // 60, elapsed % 60,
                                                   int(round(left / 60.0)), msg), flush=True)

    os.makedirs(os.path.join(args.out, "passes"), exist_ok=True)
    log("building demo scenes into %s" % args.blend_dir)
    build_demos.main(["--out", args.blend_dir, "--only", ",".join(n for n, _ in todo)])
    written = []
    for i, (name, frames) in enumerate(todo):
        log("[%d/%d] %s" % (i + 1, len(todo), name))
        pct = args.percentage or SCENE_PERCENTAGE.get(name, DEFAULT_PERCENTAGE)
        written += render_scene(name, frames, args.out, args.blend_dir, pct,
                                args.samples, args.engine, log,
                                tuple(e for e in args.style_engines.split(",") if e))
        finished.append(name)
    if not args.no_animation and any(n == "turntable" for n, _ in todo):
        log("turntable animation with lines (%d frames)" % len(ANIMATION_FRAMES))
        written += render_turntable_animation(args.out, args.blend_dir,
                                              args.percentage or DEFAULT_PERCENTAGE,
                                              args.samples, args.engine, log)
        finished.append("animation")
    written.append(write_index(args.out, written))
    log("wrote %d files into %s" % (len(written), args.out))
    return written


if __name__ == "__main__":
    main()
