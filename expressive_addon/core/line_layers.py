"""Line layers: one line definition and one brush style each, composed in
order over the render, over paper or over transparency (thesis 8.1, fig. 8.8).

A :class:`LayerSpec` is plain data (what the Blender UI list, presets and the
``lines`` command line all fill in); :func:`render_layer` turns one spec and
one frame's inputs into a premultiplied RGBA image with
:mod:`expressive_addon.core.lines` (features, singularities, profiles) and
:mod:`expressive_addon.core.brushes` (weight, brush, splat, tone map);
:func:`compose` stacks the layers. Everything here depends only on the frame
given, so a frame range split over processes gives the same frames.

Heights are in each feature's own units (table 7.1), rescaled so that one
default works across scenes:

===============  ==========================================================
contour          |grad depth| / mean depth of the frame (a relative depth
                 step per pixel: 0.1 is a 10 % jump between neighbours)
surface_edge     |g_n| (change of the normal's slope per pixel)
luminance_edge   |grad luminance| per pixel, luminance in [0, 1]
ridge, valley    k_max, -k_min of the descriptor (1 / pixel at 100 %: times
                 ``pixel_scale``; or 1 / world unit when the descriptor is in
                 world units)
inflection       |grad mean curvature| (1 / pixel^2 at 100 %)
===============  ==========================================================

``height_scale`` is the height at which a line is at full strength (pencil
weight, height-driven size, ramp end); profiles lower than ``threshold *
height_scale`` are not drawn.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np

from . import brushes, descriptor, lines

__all__ = ["LayerSpec", "FrameInputs", "DEFAULT_HEIGHT_SCALE", "DEFAULT_SCALE", "COLOR_SOURCES",
           "BACKGROUNDS",
           "render_layer", "render_layers", "compose", "needs"]

_F32 = np.float32

COLOR_SOURCES = ("FIXED", "RENDER", "RAMP")
BACKGROUNDS = ("RENDER", "PAPER", "TRANSPARENT")

#: Height at which a line is at full strength, per kind (units: module docstring).
DEFAULT_HEIGHT_SCALE = {
    "contour": 0.05,
    "surface_edge": 0.3,
    "luminance_edge": 0.05,
    "ridge": 0.05,
    "valley": 0.05,
    "inflection": 0.005,
}


@dataclass
class LayerSpec:
    """One line layer. Every field is validated by :meth:`validate`, which
    names the field in its error."""

    name: str = "Lines"
    kind: str = "contour"            # lines.KINDS
    enabled: bool = True
    iterations: int = 0              # scale: diffusion of the feature field
    scale: float = None              # scale as a fraction of the frame height (overrides
                                     # iterations); None: iterations, or the kind's default
    samples: int = 4                 # k: 2k + 1 profile samples (k >= 2 for a cubic)
    mode: str = "ink"                # brushes.MODES except 'custom'
    footprint: str = "disk"          # brushes.FOOTPRINTS, or a path handled by the caller
    size: float = 3.0                # footprint size in pixels
    ink_width: float = 1.5           # ink: pixels within ink_width / 2 of the skeleton (1.5: no
                                     # gaps where the skeleton falls between two pixels)
    pencil_sigma: float = 1.0        # pencil: Gaussian width around the skeleton (px)
    height_scale: float = 0.0        # 0: DEFAULT_HEIGHT_SCALE[kind]
    threshold: float = 0.2           # skip profiles below threshold * height_scale
    strong: float = 0.5              # hysteresis: a line must reach strong * height_scale somewhere
    min_length: float = 8.0          # lines shorter than this (px along the line) are specks
    scale_with_height: bool = False  # brush size follows profile height (fig. 8.3b)
    color_source: str = "FIXED"      # COLOR_SOURCES
    color: tuple = (0.0, 0.0, 0.0)   # display-referred RGB
    ramp_low: tuple = (0.0, 0.0, 0.0)
    ramp_high: tuple = (0.0, 0.0, 0.0)
    opacity: float = 1.0
    paper: float = 0.0               # noise amounts in [0, 1]
    interruptions: float = 0.0
    color_jitter: float = 0.0        # in [0, 1]: hue/value variation of the brush colour
    wobble: float = 0.0              # pixels: brush displacement along the profile
    wobble_rotation: float = 0.0     # radians: footprint rotation
    noise_scale: float = 8.0
    seed: int = 0
    extra: dict = field(default_factory=dict)   # further brushes.render keywords (noise, ...)

    @classmethod
    def from_dict(cls, d, *, where="layer"):
        """A validated spec from a mapping (presets, JSON). Unknown keys are refused."""
        if not isinstance(d, dict):
            raise ValueError(f"{where} must be a mapping of field names to values; got {type(d).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}; "
                             f"known: {', '.join(sorted(names))}")
        spec = cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})
        spec.validate(where)
        return spec

    def to_dict(self):
        d = asdict(self)
        for k in ("color", "ramp_low", "ramp_high"):
            d[k] = list(d[k])
        return d

    def validate(self, where="layer"):
        def bad(name, what):
            raise ValueError(f"{where}.{name} {what}; got {getattr(self, name)!r}")

        def number(name, lo=None, hi=None, lo_open=False, integer=False):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                bad(name, "must be a number")
            if integer and float(v) != int(v):
                bad(name, "must be an integer")
            if not np.isfinite(float(v)):
                bad(name, "must be finite")
            if lo is not None and (v <= lo if lo_open else v < lo):
                bad(name, f"must be {'>' if lo_open else '>='} {lo:g}")
            if hi is not None and v > hi:
                bad(name, f"must be <= {hi:g}")

        if not isinstance(self.name, str):
            bad("name", "must be a string")
        if self.kind not in lines.KINDS:
            bad("kind", f"must be one of {', '.join(lines.KINDS)}")
        if not isinstance(self.enabled, bool):
            bad("enabled", "must be true or false")
        if not isinstance(self.scale_with_height, bool):
            bad("scale_with_height", "must be true or false")
        number("iterations", 0, 500, integer=True)
        if self.scale is not None:
            number("scale", 0, 0.1)
        number("samples", 2, 16, integer=True)
        if self.mode not in ("ink", "pencil", "airbrush"):
            bad("mode", "must be one of ink, pencil, airbrush")
        if not isinstance(self.footprint, str) or not self.footprint:
            bad("footprint", f"must be one of {', '.join(brushes.FOOTPRINTS)} or an image path")
        number("size", 0, 512, lo_open=True)
        number("ink_width", 0, 64, lo_open=True)
        number("pencil_sigma", 0, 64, lo_open=True)
        number("height_scale", 0)
        number("threshold", 0, 1)
        number("strong", 0, 1)
        number("min_length", 0, 10000)
        number("opacity", 0, 1)
        number("paper", 0, 1)
        number("interruptions", 0, 1)
        number("color_jitter", 0, 1)
        number("wobble", 0, 64)
        number("wobble_rotation", 0, 3.2)
        number("noise_scale", 0, lo_open=True)
        number("seed", 0, 2 ** 31 - 1, integer=True)
        if self.color_source not in COLOR_SOURCES:
            bad("color_source", f"must be one of {', '.join(COLOR_SOURCES)}")
        for name in ("color", "ramp_low", "ramp_high"):
            v = getattr(self, name)
            try:
                a = np.asarray(v, np.float64)
            except (TypeError, ValueError):
                bad(name, "must be three numbers in [0, 1]")
            if a.shape != (3,) or not np.all(np.isfinite(a)) or a.min() < 0 or a.max() > 1:
                bad(name, "must be three numbers in [0, 1]")
        if not isinstance(self.extra, dict):
            bad("extra", "must be a mapping of brush keywords")
        return self

    def effective_iterations(self, height, pixel_scale=1.0):
        """Diffusion steps of this layer on a frame ``height`` px high:
        ``scale`` as a fraction of the height when it is set (see
        :func:`descriptor.iterations_for_scale`), else ``iterations`` (steps
        at 100 %, times ``pixel_scale`` squared: the diffusion's reach grows as
        the square root of the steps) when it is > 0, else the kind's
        :data:`DEFAULT_SCALE` (luminance edges: 0.6 % of the height, which
        turns fur, grain and sensor noise of photographs into clean drawings
        at any resolution)."""
        scale = self.scale
        if scale is None:
            if self.iterations > 0:
                return descriptor.rescaled_iterations(self.iterations, pixel_scale)
            scale = DEFAULT_SCALE.get(self.kind, 0.0)
        return descriptor.iterations_for_scale(scale, int(height))

    @property
    def reference_height(self):
        return float(self.height_scale) if self.height_scale > 0 else DEFAULT_HEIGHT_SCALE[self.kind]


@dataclass
class FrameInputs:
    """One frame's images (top-down rows, float32). Any may be None when the
    layers asked for do not need it (see :func:`needs`).

    normal      (H, W, 3) camera-space unit normals
    depth       (H, W) view-axis distance, inf / NaN / <= 0 on background
    luminance   (H, W) or (H, W, C) for luminance edges: display-encoded values in
                [0, 1], averaged over the channels. From a render (the Blender
                stage, the ``lines`` command on EXR passes) it is the scene-linear
                colour through the fixed sRGB transfer (``colour.srgb_encode``),
                whatever the view transform, as the compositor's lines group
                computes it: the same lines under Standard, AgX or Filmic. Plain
                images (PNG, JPEG) are used as they are.
    color       (H, W, 3) display-referred render, for colour from the render
                and the RENDER background
    descriptor  a :class:`core.descriptor.Descriptor`, or a callable returning
                one (computed once, on first use, for ridges / valleys /
                inflections)
    anchor      (H, W, D) coordinates for coherent noise (e.g. world position)
    pixel_scale the size of this frame relative to the frame at 100 % (Blender's
                resolution percentage / 100). The layers' sizes in pixels (brush
                size, pencil softness, wobble, minimum length) and their diffusion
                steps are defined at 100 % and follow it, so a 50 % preview shows
                the same lines as the final frame, only smaller. Curvature
                heights (ridges, valleys, inflections) are per pixel at 100 %
                too, unless ``world_units``.
    world_units True when the descriptor's curvatures are per world unit
                (``pixel_size`` given): they do not change with the resolution.
    keep_profiles  True: :func:`profiles_of` keeps each line definition's
                profiles on this object, so the raster layer and its vector
                tracing (``--svg``) compute them once (about 50 MB per layer
                at 1920x1080, held as long as the object).
    """

    normal: np.ndarray = None
    depth: np.ndarray = None
    luminance: np.ndarray = None
    color: np.ndarray = None
    descriptor: object = None
    anchor: np.ndarray = None
    video: bool = False
    pixel_scale: float = 1.0
    world_units: bool = False
    keep_profiles: bool = False
    profiles_cache: dict = field(default_factory=dict, repr=False, compare=False)

    def get_descriptor(self):
        if callable(self.descriptor):
            self.descriptor = self.descriptor()
        return self.descriptor

    @property
    def shape(self):
        for a in (self.depth, self.normal, self.luminance, self.color):
            if a is not None:
                return np.shape(a)[:2]
        raise ValueError("the frame has no image: give depth, normal, luminance or color")


#: Default feature scale per kind as a fraction of the frame height, used
#: when a layer sets neither ``scale`` nor ``iterations`` (the other kinds
#: have none: contours and edges are sharp, ridges and valleys take the
#: descriptor's scale).
DEFAULT_SCALE = {"luminance_edge": 0.006}


def needs(kind):
    """The :class:`FrameInputs` fields a line kind reads, as a tuple of names."""
    return {
        "contour": ("depth",),
        "surface_edge": ("normal",),
        "luminance_edge": ("luminance",),
        "ridge": ("descriptor",),
        "valley": ("descriptor",),
        "inflection": ("descriptor",),
    }[kind]


def _check_inputs(spec, inp):
    missing = [n for n in needs(spec.kind) if getattr(inp, n) is None]
    if spec.color_source == "RENDER" and inp.color is None:
        missing.append("color")
    if missing:
        raise ValueError(f"layer {spec.name!r} ({spec.kind}) needs the {' and '.join(missing)} "
                         f"pass{'es' if len(missing) > 1 else ''}, which this frame does not have")


def contour_depth_scale(depth):
    """What contour heights (depth steps) are divided by, so that their
    strength is relative to the scene's size: the mean of the finite,
    positive depths (1 where there are none). The mean, not the median: the
    compositor's "Expressive Lines (Compositor)" computes the same from
    frame averages (Levels), which a compositor has and medians it has not."""
    d = np.asarray(depth, np.float64)
    ok = np.isfinite(d) & (d > 0)
    return max(float(d[ok].mean()), 1e-12) if ok.any() else 1.0


def _feature(spec, inp):
    kind = spec.kind
    iterations = spec.effective_iterations(inp.shape[0], inp.pixel_scale)
    if kind == "contour":
        h, theta = lines.features("contour", depth=inp.depth, iterations=iterations)
        h = h / _F32(contour_depth_scale(inp.depth))
    elif kind == "surface_edge":
        h, theta = lines.features("surface_edge", normal=inp.normal, depth=inp.depth,
                                  iterations=iterations)
    elif kind == "luminance_edge":
        h, theta = lines.features("luminance_edge", luminance=inp.luminance,
                                  iterations=iterations)
    else:
        h, theta = lines.features(kind, descriptor=inp.get_descriptor(), iterations=iterations)
        # Curvatures are per pixel: measured in pixels at 100 %, the same lines
        # are drawn at any resolution percentage (a frame at 200 % halves them).
        if not inp.world_units:
            h = h * _F32(_pixel_scale(inp) ** (2 if kind == "inflection" else 1))
    return h.astype(_F32), theta


def profiles_of(spec, inp):
    """The :class:`lines.Profiles` of one layer's line definition on a frame,
    with the pixels of specks made invalid (:func:`lines.hysteresis`: a
    line is drawn where it stays above ``threshold * height_scale``, reaches
    ``max(strong, threshold) * height_scale`` somewhere and is at least
    ``min_length`` px long) and the skeleton positions agreed between
    neighbouring pixels (:func:`lines.smooth_skeleton`). With
    ``inp.keep_profiles`` they are computed once per line definition and
    frame (the caller must not modify them)."""
    key = None
    if getattr(inp, "keep_profiles", False):
        key = (spec.kind, spec.iterations, spec.scale, spec.samples, spec.height_scale,
               spec.threshold, spec.strong, spec.min_length)
        if key in inp.profiles_cache:
            return inp.profiles_cache[key]
    p = _profiles_of(spec, inp)
    if key is not None:
        inp.profiles_cache[key] = p
    return p


def _profiles_of(spec, inp):
    h, theta = _feature(spec, inp)
    gamma = lines.singularity(theta, depth=None if inp.video else inp.depth, video=inp.video)
    p = lines.extract_profiles(h, theta, gamma, samples=int(spec.samples))
    ref = spec.reference_height
    low = float(spec.threshold) * ref
    high = max(float(spec.strong), float(spec.threshold)) * ref
    min_length = float(spec.min_length) * _pixel_scale(inp)
    keep = lines.hysteresis(_length_profiles(p) if min_length > 0 else p, low, high,
                            min_length=min_length)
    drop = p.valid & ~keep
    if drop.any():
        for a in (p.offset, p.height, p.curvature):
            a[drop] = 0
        p.direction[drop] = 0
        p.valid = keep
    return lines.smooth_skeleton(p)


def _length_profiles(p):
    """The profiles :func:`lines.hysteresis` measures a line's length on (its
    pixels within half a pixel of their skeleton, about one per pixel of
    line). On an axis-aligned silhouette the skeleton lies on the boundary
    between two pixels, which the cubic fit alone puts 0.66 px from both: no
    pixel counted, and the whole line was dropped as a speck. Where the
    smoothed skeleton (:func:`lines.smooth_skeleton`) is within half a pixel
    and the fit's is not, the pixel counts with the smoothed offset when its
    skeleton lies ahead of it along its direction (both offsets > 0): of the two
    pixels either side of a boundary, one counts. Every other pixel, and the
    profiles drawn, are the fit's."""
    s = lines.smooth_skeleton(p)
    fix = p.valid & (p.offset > 0.5) & (p.offset <= 1.0)
    fix &= (s.offset > 0) & (s.offset <= _F32(0.5 + 1e-3))
    if not fix.any():
        return p
    return lines.Profiles(offset=np.where(fix, _F32(0.5), p.offset).astype(_F32), height=p.height,
                          curvature=p.curvature, step=p.step, direction=p.direction, valid=p.valid)


def render_layer(spec, inp, *, footprint_image=None, profiles=None):
    """Premultiplied RGBA (H, W, 4) float32 of one layer, opacity applied.

    ``footprint_image``: an (h, w) array used when ``spec.footprint`` is not a
    built-in footprint name (the caller loads the image). ``profiles``: this
    layer's :func:`profiles_of` on this frame when the caller has them (the
    vector tracing reads the same ones), so they are not computed twice."""
    spec.validate(f"layer {spec.name!r}")
    shape = inp.shape
    _check_inputs(spec, inp)
    H, W = shape
    if spec.size > max(H, W):
        raise ValueError(f"layer {spec.name!r}: footprint size {spec.size:g} px is larger than the "
                         f"{W}x{H} image")
    p = profiles_of(spec, inp) if profiles is None else profiles
    ref = spec.reference_height
    px = _pixel_scale(inp)
    fp = spec.footprint
    if fp not in brushes.FOOTPRINTS:
        if footprint_image is None:
            raise ValueError(f"layer {spec.name!r}: footprint {fp!r} is not one of "
                             f"{', '.join(brushes.FOOTPRINTS)} and no image was given for it")
        fp = footprint_image
    kw = dict(footprint=fp, size=float(spec.size) * px, anchor=inp.anchor,
              paper=float(spec.paper), interruptions=float(spec.interruptions),
              color_jitter=float(spec.color_jitter), wobble=float(spec.wobble) * px,
              wobble_rotation=float(spec.wobble_rotation),
              noise_scale=float(spec.noise_scale), seed=int(spec.seed),
              min_height=float(spec.threshold) * ref)
    if spec.scale_with_height:
        kw["scale_with_height"] = ref
    if spec.mode == "ink":
        kw["ink_width"] = float(spec.ink_width)
    elif spec.mode == "pencil":
        kw.update(height_scale=ref, pencil_sigma=float(spec.pencil_sigma) * px)
    if spec.color_source == "RAMP":
        kw.update(ramp=np.array([spec.ramp_low, spec.ramp_high], _F32),
                  ramp_range=(float(spec.threshold) * ref, ref))
    elif spec.color_source == "RENDER":
        kw["color_image"] = np.asarray(inp.color, _F32)[..., :3]
    else:
        kw["color"] = tuple(float(c) for c in spec.color)
    kw.update(spec.extra)
    out = brushes.render(p, spec.mode, **kw)
    if spec.opacity < 1:
        out *= _F32(spec.opacity)
    return out


def _pixel_scale(inp):
    s = float(inp.pixel_scale)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"pixel_scale must be finite and > 0; got {inp.pixel_scale!r}")
    return s


def render_layers(specs, inp, *, footprint=None, progress=None):
    """``[(spec, rgba)]`` for the enabled specs, in order. ``footprint(spec)``
    gives the (h, w) image of a layer whose footprint is not built in (or None).
    ``progress(i, n, name)`` is called before each layer (for progress bars and
    cancel: it may raise to stop)."""
    todo = [s for s in specs if s.enabled]
    out = []
    for i, s in enumerate(todo):
        if progress is not None:
            progress(i, len(todo), s.name)
        img = None if footprint is None else footprint(s)
        out.append((s, render_layer(s, inp, footprint_image=img)))
    return out


def compose(layers, background="RENDER", *, color=None, paper_color=(1.0, 1.0, 1.0)):
    """Stack premultiplied RGBA layers in order (first at the bottom).

    background 'RENDER': over ``color`` ((H, W, 3|4) display-referred render,
    opaque); 'PAPER': over ``paper_color``; 'TRANSPARENT': over nothing.
    Returns (H, W, 4) float32 straight (not premultiplied) RGBA in [0, 1],
    ready to write as an image (alpha 1 except on TRANSPARENT).
    """
    if background not in BACKGROUNDS:
        raise ValueError(f"background must be one of {', '.join(BACKGROUNDS)}; got {background!r}")
    imgs = [np.asarray(l, _F32) for l in layers]
    if background == "RENDER":
        if color is None:
            raise ValueError("background 'RENDER' needs the render's colour")
        c = np.asarray(color, _F32)
        shape = c.shape[:2]
        rgb = np.clip(np.nan_to_num(c[..., :3]), 0, 1)
        a = np.ones(shape + (1,), _F32)
    else:
        if not imgs and color is None:
            raise ValueError("compose needs at least one layer or the render's colour for its size")
        shape = imgs[0].shape[:2] if imgs else np.shape(color)[:2]
        if background == "PAPER":
            pc = np.asarray(paper_color, _F32)
            if pc.shape != (3,):
                raise ValueError(f"paper_color must be an RGB triple; got {paper_color!r}")
            rgb = np.broadcast_to(pc, shape + (3,)).copy()
            a = np.ones(shape + (1,), _F32)
        else:
            rgb = np.zeros(shape + (3,), _F32)
            a = np.zeros(shape + (1,), _F32)
    for l in imgs:
        if l.shape != shape + (4,):
            raise ValueError(f"every layer must have shape {shape + (4,)}; got {l.shape}")
        la = l[..., 3:4]
        rgb = l[..., :3] + (1 - la) * rgb
        a = la + (1 - la) * a
    straight = np.where(a > 1e-6, rgb / np.maximum(a, 1e-6), 0)
    return np.clip(np.concatenate((straight, a), axis=2), 0, 1).astype(_F32)
