"""The lines stage: implicit-brush line layers on a rendered frame (thesis ch. 7-8).

From one frame's passes (normal, depth, beauty; the descriptor when a layer
needs it) every enabled line layer of ``scene.expressive.line_layers`` is
drawn (:mod:`core.line_layers`) and composed over the render (converted to
display colours by the scene's colour management), over paper or over
transparency. Written per frame into the Expressive output folder:

``lines.<frame>.png``              the composited frame (RGBA, 8 bit)
``lines_<layer>.<frame>.png``      each layer alone, straight alpha (optional),
                                   for the user's compositor
                                   (:func:`add_to_compositor`)

Every file is written atomically and the composite last, so a frame whose
``lines.<frame>.png`` exists is complete; existing frames are kept unless
Overwrite is on. The output depends on that frame only (no state carried
between frames), so a range split over processes gives the same bytes.

Used by the Render Lines operator (F12-like, current frame or range, with
progress and Esc), by ``render_write`` during Blender's own renders
(:mod:`render_hooks`: Ctrl+F12, ``blender -b -a``) and by the ``lines`` command
line. :class:`LinesSettings` holds plain values read from the scene once, so
the drawing itself never touches bpy (safe on Blender's render thread).
"""

import os
import re

import numpy as np

from ...core import brushes
from ...core import camera as core_camera
from ...core import line_layers
from ...core import lines as core_lines
from ...core.line_layers import FrameInputs, LayerSpec
from ..shading import colour
from .. import compat
from ..descriptor import descriptor_frames
from ..passes_io import exr, images

COMPOSITE_PREFIX = "lines"


class LinesSettings:
    """Everything the stage reads from a scene, as plain data."""

    def __init__(self, specs, *, background="RENDER", paper_color=(1.0, 1.0, 1.0),
                 write_layers=True, view=None, descriptor=None, footprint_paths=None,
                 scene_frame_path=None, overwrite=False, placeholders=False, pixel_scale=1.0):
        self.specs = list(specs)
        #: the frame's size relative to 100 % (resolution percentage / 100): layer sizes
        #: are defined at 100 % and follow it (core.line_layers.FrameInputs.pixel_scale)
        self.pixel_scale = float(pixel_scale)
        #: None: frames are ``lines.<frame>.png`` in the Expressive folder; else a function
        #: frame -> Blender's output path of that frame (the composite takes its name, .png).
        self.scene_frame_path = scene_frame_path
        self.overwrite = bool(overwrite)
        self.placeholders = bool(placeholders)
        self.background = background
        self.paper_color = tuple(float(c) for c in paper_color)
        self.write_layers = bool(write_layers)
        self.view = dict(view or {"display": "sRGB", "view": "Standard", "look": "None",
                                  "exposure": 0.0, "gamma": 1.0})
        self.descriptor = descriptor or descriptor_frames.DescriptorSettings(backend='NUMPY')
        #: Image footprints: layer name -> file ('IMAGE' layers from Blender); other
        #: footprints that are not built in are file paths themselves.
        self.footprint_paths = dict(footprint_paths or {})
        self._footprints = {}
        if background not in line_layers.BACKGROUNDS:
            raise ValueError("background must be one of %s; got %r"
                             % (", ".join(line_layers.BACKGROUNDS), background))

    @classmethod
    def from_scene(cls, scene):
        st = scene.expressive
        specs, paths = [], {}
        for i, item in enumerate(st.line_layers):
            spec = item.to_spec()
            spec.validate("line layer %d (%s)" % (i + 1, item.name))
            specs.append(spec)
            if spec.footprint == "IMAGE":
                paths[spec.name] = _image_path(item.footprint_image, item.name)
        desc = descriptor_frames.DescriptorSettings.from_scene(scene)
        desc.backend = 'NUMPY'
        by_scene = st.lines_naming == 'SCENE'
        render = scene.render
        return cls(specs, background=st.lines_background, paper_color=tuple(st.paper_color),
                   write_layers=st.lines_write_layers, view=colour.view_settings(scene),
                   descriptor=desc, footprint_paths=paths,
                   scene_frame_path=(lambda f: render.frame_path(frame=f)) if by_scene else None,
                   overwrite=render.use_overwrite if by_scene else st.overwrite,
                   placeholders=by_scene and render.use_placeholder,
                   pixel_scale=render.resolution_percentage / 100.0)

    @property
    def enabled(self):
        return [s for s in self.specs if s.enabled]

    def footprint_image(self, spec):
        """The (h, w) footprint image of ``spec`` (None for a built-in footprint), read
        from its file once for all frames. ValueError if it cannot be read."""
        if spec.footprint in brushes.FOOTPRINTS:
            return None
        path = self.footprint_paths.get(spec.name, spec.footprint)
        if path not in self._footprints:
            self._footprints[path] = load_footprint(path)
        return self._footprints[path]


def _image_path(img, layer):
    import bpy
    if img is None:
        raise ValueError("line layer %r uses an image footprint but no image is set" % layer)
    path = bpy.path.abspath(img.filepath, library=img.library) if img.filepath else ""
    if not path or not os.path.isfile(path):
        raise ValueError("line layer %r: footprint image %r has no file on disk (save it first)"
                         % (layer, img.name))
    return path


def load_footprint(path):
    """A greyscale footprint (h, w) in [0, 1] from an image file: its alpha
    when it has one that is not constant, else its luminance."""
    oiio = compat.import_oiio()
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise ValueError("cannot read footprint image %r: %s" % (path, buf.geterror()))
    a = np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.shape[2] in (2, 4) and np.ptp(a[..., -1]) > 0:
        return np.clip(a[..., -1], 0, 1)
    return np.clip(a[..., :3].mean(axis=2) if a.shape[2] >= 3 else a[..., 0], 0, 1)


def object_matrices(scene, names):
    """``{name: world-to-object 4x4}`` of the named objects at the scene's current frame."""
    import bpy
    out = {}
    for name in names:
        ob = bpy.data.objects.get(name)
        if ob is not None:
            out[name] = np.linalg.inv(np.array(ob.matrix_world, np.float64))
    return out


def object_anchor(world, slots, names, matrices):
    """World positions -> each front object's own coordinates (where its matrix is known):
    noise anchored there follows the object as it moves, rotates or scales."""
    if slots is None or not matrices:
        return world
    out = world.copy()
    for i, name in enumerate(names):
        m = matrices.get(name)
        if m is None:
            continue
        mask = slots == i + 1
        if mask.any():
            pts = world[mask].astype(np.float64)
            out[mask] = (pts @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
    return out


def frame_inputs(p, settings, warnings=None, descriptor=None, matrices=None):
    """:class:`core.line_layers.FrameInputs` of a :class:`passes.Passes`. ``descriptor``:
    the frame's descriptor when it is already computed (else computed if a layer needs it).
    ``matrices``: :func:`object_matrices` of the frame, for noise fixed on the objects
    (else it is fixed in world space)."""
    display = colour.to_display(p.beauty[..., :3], settings.view, warnings)
    # luminance edges read the render through the fixed sRGB transfer, whatever the view
    # transform, as the compositor's lines group does (core.lines.display_luminance)
    luminance = core_lines.display_luminance(p.beauty[..., :3])
    cam = p.camera
    try:
        anchor = core_camera.unproject(p.depth, cam.projection, cam.projection_matrix,
                                       cam.matrix_world, cam.full_size, cam.region)
        anchor = object_anchor(anchor, p.object_slots, p.object_names, matrices)
    except ValueError:
        anchor = None
    if descriptor is None:
        def descriptor():
            return descriptor_frames.compute(p, settings.descriptor, backend='NUMPY')
    return FrameInputs(normal=p.normal, depth=p.depth, luminance=luminance, color=display,
                       descriptor=descriptor, anchor=anchor, pixel_scale=settings.pixel_scale,
                       world_units=settings.descriptor.units == 'WORLD')


def draw(inputs, settings, progress=None):
    """``(composite RGBA, [(spec, layer RGBA premultiplied)])`` for one frame."""
    layers = line_layers.render_layers(settings.specs, inputs,
                                       footprint=settings.footprint_image, progress=progress)
    comp = line_layers.compose([l for _, l in layers], settings.background,
                               color=inputs.color, paper_color=settings.paper_color)
    return comp, layers


def layer_file_names(specs):
    """Unique file-safe stems ``lines_<name>`` for the layers, in order."""
    seen, out = set(), []
    for s in specs:
        base = re.sub(r"[^A-Za-z0-9_-]+", "_", s.name).strip("_") or "layer"
        stem, n = "lines_" + base, 2
        while stem in seen:
            stem, n = "lines_%s_%d" % (base, n), n + 1
        seen.add(stem)
        out.append(stem)
    return out


def frame_file(folder, frame, stem=COMPOSITE_PREFIX, ext=".png"):
    return os.path.join(folder, "%s.%04d%s" % (stem, int(frame), ext))


def composite_path(folder, frame, settings=None):
    """Where the composited frame goes: ``<folder>/lines.<frame>.png``, or, when the
    settings follow the scene's output path, Blender's own name for the frame as PNG."""
    if settings is not None and settings.scene_frame_path is not None:
        return os.path.splitext(settings.scene_frame_path(int(frame)))[0] + ".png"
    return frame_file(folder, frame)


def layer_folder(folder, frame, settings=None):
    """The folder of the layer images (that of the composite)."""
    return os.path.dirname(composite_path(folder, frame, settings))


def is_done(folder, frame, settings=None):
    return os.path.exists(composite_path(folder, frame, settings))


def straight(rgba):
    """Premultiplied RGBA -> straight RGBA (what PNG stores)."""
    a = rgba[..., 3:4]
    rgb = np.where(a > 1e-6, rgba[..., :3] / np.maximum(a, 1e-6), 0)
    return np.concatenate((rgb, a), axis=2)


def write_layer_images(folder, frame, layers):
    """``lines_<layer>.<frame>.png`` for each ``(spec, rgba)``. Returns the paths."""
    return [images.write_png(frame_file(folder, frame, stem), straight(rgba))
            for stem, (_, rgba) in zip(layer_file_names([s for s, _ in layers]), layers)]


def write_frame(folder, frame, comp, layers, settings):
    """Write the layer images, then the composite (atomic files). Returns the paths."""
    out = composite_path(folder, frame, settings)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    paths = (write_layer_images(os.path.dirname(out), frame, layers)
             if settings.write_layers else [])
    paths.append(images.write_png(out, comp))
    return paths


class Placeholder:
    """Blender's Placeholders for the lines stage: an empty file marks a frame being
    rendered, so other processes rendering the same range skip it. ``claim()`` is
    False when the frame is taken; the placeholder is removed if the frame fails."""

    def __init__(self, path, enabled):
        self.path, self.enabled, self.mine = path, enabled, False

    def claim(self):
        if not self.enabled:
            return True
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        try:
            with open(self.path, "x"):
                pass
        except FileExistsError:
            return False
        self.mine = True
        return True

    def release_if_unfinished(self):
        if self.mine and os.path.exists(self.path) and os.path.getsize(self.path) == 0:
            os.remove(self.path)


def lines_for_passes(p, settings, folder, *, overwrite=False, progress=None, descriptor=None,
                     matrices=None):
    """Draw and write the lines of one frame's passes. Returns ``(paths, warnings)``;
    ``paths`` is empty when the frame exists and ``overwrite`` is off."""
    if not settings.enabled:
        raise ValueError("no line layer is enabled: add one in Render Properties > Expressive > Lines")
    if is_done(folder, p.frame, settings) and not overwrite:
        return [], []
    warnings = list(p.warnings)
    if not p.coverage.any():
        warnings.append("frame %d shows no surface: its lines are empty" % p.frame)
    inputs = frame_inputs(p, settings, warnings, descriptor, matrices)
    comp, layers = draw(inputs, settings, progress)
    return write_frame(folder, p.frame, comp, layers, settings), warnings
