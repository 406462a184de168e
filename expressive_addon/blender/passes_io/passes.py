"""Render a frame and return camera-space passes as float32 NumPy arrays.

The user's scene is never modified: the frame is rendered from a temporary
copy of the scene (``Scene.copy()`` shares objects, world and materials but
owns its render settings and view layers), which is deleted afterwards. The
copy writes one float32 multilayer EXR into a private temporary folder, which
is read back with OpenImageIO and removed. No compositor tree is created or
touched, so the user's compositor (``scene.node_tree`` on 4.5,
``scene.compositing_node_group`` on 5.x) is left alone on both lines.

Conventions (see ``core``): rows top-down; camera space x right, y up,
z toward the camera; depth along the view axis, ``inf`` on background.
"""

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field

import bpy
import numpy as np

from ...core import camera
from .. import compat
from . import exr


class PassExportError(ValueError):
    """Bad input for the pass export; the message says what was got and what is needed."""


@dataclass
class CameraInfo:
    """What later stages need to map pixels to world units."""
    projection: str            # 'PERSP' or 'ORTHO'
    matrix_world: np.ndarray   # 4x4 camera-to-world (unit scale)
    view_matrix: np.ndarray    # 4x4 world-to-camera
    projection_matrix: np.ndarray  # 4x4 camera-to-clip for the full frame
    full_size: tuple           # (W, H) of the full frame in pixels, after percentage
    region: tuple              # (x0, y0, W, H): rendered region in full-frame pixels, y0 from the top
    clip_start: float
    clip_end: float

    def pixel_size(self, depth=None):
        """World size of one pixel: a float (orthographic) or an (H, W) map from depth.

        Pixels are assumed square; for a non-square pixel aspect the
        horizontal size is returned. Background (``inf`` depth) gives ``inf``.
        """
        w_full = self.full_size[0]
        p00 = float(self.projection_matrix[0, 0])
        if self.projection == 'ORTHO':
            # P00 = 2 / (frame width in world units)
            return 2.0 / (p00 * w_full)
        if depth is None:
            raise ValueError("perspective pixel size needs the depth map")
        # P00 = 2 * focal / sensor width; a pixel spans depth * sensor / (focal * W).
        scale = np.float32(2.0 / (p00 * w_full))
        return (np.asarray(depth, dtype=np.float32) * scale).astype(np.float32)

    def to_dict(self):
        return {
            "projection": self.projection,
            "matrix_world": self.matrix_world.tolist(),
            "view_matrix": self.view_matrix.tolist(),
            "projection_matrix": self.projection_matrix.tolist(),
            "full_size": list(self.full_size),
            "region": list(self.region),
            "clip_start": self.clip_start,
            "clip_end": self.clip_end,
        }

    @classmethod
    def from_dict(cls, d):
        return cls(d["projection"], np.array(d["matrix_world"], np.float64),
                   np.array(d["view_matrix"], np.float64),
                   np.array(d["projection_matrix"], np.float64),
                   tuple(d["full_size"]), tuple(d["region"]),
                   float(d["clip_start"]), float(d["clip_end"]))


@dataclass
class Passes:
    """Camera-space passes of one frame. All images are top-down."""
    normal: np.ndarray        # (H, W, 3) float32 unit normals, camera space; 0 on background
    depth: np.ndarray         # (H, W) float32 view-axis distance; inf on background
    coverage: np.ndarray      # (H, W) bool, True where a surface was hit
    beauty: np.ndarray        # (H, W, 4) float32 scene-linear RGBA
    object_index: np.ndarray  # (H, W) int32 Object.pass_index of the front object; 0 on background
    camera: CameraInfo
    frame: int
    engine: str
    object_names: list = field(default_factory=list)  # names seen in this frame
    warnings: list = field(default_factory=list)
    aovs: dict = field(default_factory=dict)  # shader AOVs asked for, by name
    #: (H, W) int16: 1 + the index in ``object_names`` of the front object, 0 where none
    #: (from Cryptomatte; not saved in EXR files). None when unknown.
    object_slots: np.ndarray = None

    @property
    def shape(self):
        return self.depth.shape

    @property
    def pixel_size(self):
        """Scalar (orthographic) or (H, W) float32 map (perspective) in world units."""
        return self.camera.pixel_size(self.depth)

    # ---- EXR round trip -------------------------------------------------
    def layers(self):
        return {
            "normal": self.normal,
            "depth": self.depth,
            "coverage": self.coverage.astype(np.float32),
            "beauty": self.beauty,
            "object_index": self.object_index.astype(np.float32),
        }

    def metadata(self):
        return {"camera": self.camera.to_dict(), "frame": int(self.frame),
                "engine": self.engine, "object_names": list(self.object_names),
                "warnings": list(self.warnings), "format": "expressive-passes-1"}

    def save(self, path, extra_layers=None, extra_metadata=None):
        """Write the passes (and e.g. descriptor AOVs in ``extra_layers``) as one EXR."""
        layers = self.layers()
        meta = self.metadata()
        for name in extra_layers or {}:
            if name in layers:
                raise ValueError("extra layer %r would replace a pass" % name)
        layers.update(extra_layers or {})
        meta.update(extra_metadata or {})
        return exr.write_layers(path, layers, meta)

    @classmethod
    def load(cls, path):
        layers, meta = exr.read_layers(path)
        missing = [k for k in ("normal", "depth", "coverage", "beauty", "object_index") if k not in layers]
        if missing or "camera" not in meta:
            raise ValueError("%r is not an expressive passes file (missing %s)"
                             % (path, ", ".join(missing or ["camera metadata"])))
        return cls(normal=layers["normal"], depth=layers["depth"],
                   coverage=layers["coverage"] > 0.5, beauty=layers["beauty"],
                   object_index=layers["object_index"].astype(np.int32),
                   camera=CameraInfo.from_dict(meta["camera"]), frame=int(meta["frame"]),
                   engine=meta.get("engine", ""), object_names=meta.get("object_names", []),
                   warnings=meta.get("warnings", []))


# --------------------------------------------------------------------------
# Validation

RENDERABLE_TYPES = {'MESH', 'CURVE', 'SURFACE', 'META', 'FONT', 'CURVES', 'POINTCLOUD', 'VOLUME',
                    'GPENCIL', 'GREASEPENCIL'}


def check_scene(scene, engine=None, resolution=None, resolution_percentage=None):
    """Raise :class:`PassExportError` for input the export cannot serve. Returns the engine id."""
    if scene is None:
        raise PassExportError("no scene given")
    cam = scene.camera
    if cam is None:
        raise PassExportError("scene %r has no active camera: add a camera and make it active "
                              "(Scene properties > Camera)" % scene.name)
    if cam.type != 'CAMERA':
        raise PassExportError("the scene camera %r is a %s object, not a camera" % (cam.name, cam.type))
    if cam.data.type not in ('PERSP', 'ORTHO'):
        raise PassExportError("camera %r is %s: only perspective and orthographic cameras are "
                              "supported (screen-space curvature needs a planar projection)"
                              % (cam.name, {'PANO': 'panoramic'}.get(cam.data.type, cam.data.type)))
    eng = compat.normalise_engine(engine or scene.render.engine)
    if eng not in compat.SUPPORTED_ENGINES:
        raise PassExportError("render engine %s gives no normal and depth passes: choose EEVEE or "
                              "Cycles (Render properties > Render Engine)" % compat.engine_label(eng))
    w, h = _output_size(scene, resolution, resolution_percentage)
    if w < 1 or h < 1:
        raise PassExportError("resolution %dx%d is empty: the export needs at least 1x1 pixels "
                              "(check resolution and percentage)" % (w, h))
    return eng


def _output_size(scene, resolution=None, resolution_percentage=None):
    r = scene.render
    rx, ry = resolution if resolution is not None else (r.resolution_x, r.resolution_y)
    pct = resolution_percentage if resolution_percentage is not None else r.resolution_percentage
    if pct is not None and pct <= 0:
        return 0, 0
    return int(rx * pct // 100), int(ry * pct // 100)


def renderable_objects(scene, view_layer=None):
    vl = view_layer or scene.view_layers[0]
    return [o for o in scene.objects
            if o.type in RENDERABLE_TYPES and not o.hide_render and o.visible_get(view_layer=vl)]


# --------------------------------------------------------------------------
# Export

def render_passes(scene, frame=None, *, engine=None, samples=None, resolution=None,
                  resolution_percentage=None, view_layer=None, aovs=None, material_override=None):
    """Render ``frame`` of ``scene`` and return its :class:`Passes`.

    engine: 'EEVEE' or 'CYCLES' (default: the scene's). samples: render
    samples override (tests use 1). resolution, resolution_percentage:
    overrides of the scene's. aovs: ``{name: 'VALUE' | 'COLOR'}`` shader AOVs
    to add on the temporary copy's view layer, returned in ``Passes.aovs``
    as (H, W) or (H, W, 3) arrays; material_override: a material every object
    renders with, on the copy only (for data prepasses). The scene itself is
    left exactly as it was.
    """
    eng = check_scene(scene, engine, resolution, resolution_percentage)
    frame = scene.frame_current if frame is None else int(frame)
    vl_name = (view_layer or _render_view_layer(scene)).name

    # Evaluate the scene at the frame so the (maybe animated) camera matrices
    # are those of the render, then put the scene back on its own frame, which
    # also re-evaluates its animated values.
    orig_frame, orig_sub = scene.frame_current, scene.frame_subframe
    moved = frame != orig_frame or orig_sub != 0.0
    tmpdir = tmp_scene = None
    try:
        scene.frame_set(frame)
        tmpdir = tempfile.mkdtemp(prefix="expressive_passes_")
        tmp_scene = scene.copy()
        tmp_scene.name = "~expressive_passes"
        st = getattr(tmp_scene, "expressive", None)
        if st is not None:  # the copy's own render must not run the after-frame stages
            st.descriptor_on_render = False
            st.lines_on_render = False
        _configure(tmp_scene, eng, frame, vl_name, samples, resolution, resolution_percentage)
        _add_aovs(tmp_scene.view_layers[vl_name], aovs, material_override)
        cam_info = _camera_info(tmp_scene)
        tmp_scene.render.filepath = os.path.join(tmpdir, "frame.exr")
        bpy.ops.render.render(write_still=True, scene=tmp_scene.name, layer=vl_name)
        path = tmp_scene.render.filepath
        if not os.path.exists(path):
            found = [f for f in os.listdir(tmpdir) if f.endswith(".exr")]
            if not found:
                raise RuntimeError("the render of frame %d wrote no passes file" % frame)
            path = os.path.join(tmpdir, found[0])
        channels, header = exr.read_channels(path)
        vl = tmp_scene.view_layers[vl_name]
        names = {o.name: o.pass_index for o in renderable_objects(tmp_scene, vl)}
        passes = _assemble(channels, header, vl_name, cam_info, frame, eng, names)
        passes.aovs = _read_aovs(channels, vl_name, aovs)
    finally:
        if tmp_scene is not None:
            bpy.data.scenes.remove(tmp_scene)
        if tmpdir is not None:
            shutil.rmtree(tmpdir, ignore_errors=True)
        if moved:
            scene.frame_set(orig_frame, subframe=orig_sub)
    return passes


def _add_aovs(vl, aovs, material_override):
    for name, kind in (aovs or {}).items():
        if kind not in ('VALUE', 'COLOR'):
            raise ValueError("AOV %r: type must be 'VALUE' or 'COLOR', got %r" % (name, kind))
        aov = vl.aovs.add()
        aov.name, aov.type = name, kind
    if material_override is not None:
        vl.material_override = material_override


def _read_aovs(channels, vl, aovs):
    out = {}
    for name, kind in (aovs or {}).items():
        comps = _find(channels, "%s.%s" % (vl, name), "V" if kind == 'VALUE' else "RGB")
        if comps is None:  # some versions name a value AOV's channel X
            comps = _find(channels, "%s.%s" % (vl, name), "X" if kind == 'VALUE' else "XYZ")
        if comps is None:
            raise RuntimeError("the render did not produce AOV %r (channels: %s)"
                               % (name, ", ".join(sorted(channels))))
        out[name] = comps[0] if kind == 'VALUE' else np.stack(comps, axis=2)
    return out


def from_render_file(path, scene, frame=None):
    """:class:`Passes` from a multilayer EXR that Blender rendered for ``scene``.

    The file must hold the Normal, Depth and Combined passes of one view
    layer (``view_layer.use_pass_normal`` and ``use_pass_z``). The camera is
    taken from ``scene`` as it is now (call it at the frame that was rendered,
    e.g. from a ``render_write`` handler).
    """
    if scene.camera is None:
        raise PassExportError("scene %r has no active camera: its passes cannot be mapped to "
                              "the view" % scene.name)
    channels, header = exr.read_channels(path)
    layers = sorted({k.rsplit(".", 2)[0] for k in channels if k.endswith(".Normal.X")})
    if not layers:
        raise PassExportError("%r has no Normal pass: enable the Normal and Z passes of the view "
                              "layer and render to multilayer OpenEXR" % path)
    vl = layers[0]
    frame = scene.frame_current if frame is None else int(frame)
    names = {o.name: o.pass_index for o in renderable_objects(scene)}
    return _assemble(channels, header, vl, _camera_info(scene), frame, compat.normalise_engine(
        scene.render.engine), names)


def _render_view_layer(scene):
    for vl in scene.view_layers:
        if vl.use:
            return vl
    raise PassExportError("scene %r has no view layer enabled for rendering" % scene.name)


def _configure(sc, eng, frame, vl_name, samples, resolution, resolution_percentage):
    r = sc.render
    r.engine = eng
    sc.frame_current = frame
    if resolution is not None:
        r.resolution_x, r.resolution_y = int(resolution[0]), int(resolution[1])
    if resolution_percentage is not None:
        r.resolution_percentage = int(resolution_percentage)
    r.use_compositing = False
    r.use_sequencer = False
    r.use_file_extension = True
    r.use_overwrite = True
    r.use_placeholder = False
    r.use_stamp = False
    r.use_multiview = False
    compat.set_multilayer_exr(r.image_settings)
    for vl in sc.view_layers:
        vl.use = vl.name == vl_name
    vl = sc.view_layers[vl_name]
    vl.use_pass_combined = True
    vl.use_pass_normal = True
    vl.use_pass_z = True
    vl.use_pass_cryptomatte_object = True
    vl.pass_cryptomatte_depth = 2
    if samples is not None:
        if eng == compat.CYCLES:
            sc.cycles.samples = int(samples)
            sc.cycles.use_adaptive_sampling = False
        else:
            compat.set_eevee_samples(sc, samples)


def _camera_info(sc, resolution=None, resolution_percentage=None):
    cam = sc.camera
    r = sc.render
    w_full, h_full = _output_size(sc, resolution, resolution_percentage)
    mw = np.array(cam.matrix_world, dtype=np.float64)
    # Strip scale from the camera matrix: only rotation and translation map spaces.
    rot = mw[:3, :3] / np.linalg.norm(mw[:3, :3], axis=0, keepdims=True)
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = mw[:3, 3]
    # Computed from the camera data, not with calc_matrix_camera: no depsgraph
    # is needed, so this is safe inside render handlers.
    cd = cam.data
    proj = camera.projection_matrix(
        cd.type, lens=cd.lens, sensor_width=cd.sensor_width, sensor_height=cd.sensor_height,
        sensor_fit=cd.sensor_fit, ortho_scale=cd.ortho_scale, shift_x=cd.shift_x,
        shift_y=cd.shift_y, clip_start=cd.clip_start, clip_end=cd.clip_end, width=w_full,
        height=h_full, aspect_x=r.pixel_aspect_x, aspect_y=r.pixel_aspect_y)
    if r.use_border and r.use_crop_to_border:
        x0 = int(round(r.border_min_x * w_full))
        x1 = int(round(r.border_max_x * w_full))
        y0b = int(round(r.border_min_y * h_full))
        y1b = int(round(r.border_max_y * h_full))
        region = (x0, h_full - y1b, x1 - x0, y1b - y0b)
    else:
        region = (0, 0, w_full, h_full)
    return CameraInfo(cam.data.type, m, np.linalg.inv(m), proj, (w_full, h_full), region,
                      float(cam.data.clip_start), float(cam.data.clip_end))


def _find(channels, prefix, comps):
    out = []
    for c in comps:
        key = "%s.%s" % (prefix, c)
        if key not in channels:
            return None
        out.append(channels[key])
    return out


def _assemble(channels, header, vl, cam, frame, eng, names):
    warnings = []
    nrm = _find(channels, vl + ".Normal", "XYZ")
    dep = _find(channels, vl + ".Depth", "Z")
    rgba = _find(channels, vl + ".Combined", "RGBA")
    if nrm is None or dep is None or rgba is None:
        raise RuntimeError("the render did not produce the Normal, Depth and Combined passes "
                           "(channels found: %s)" % ", ".join(sorted(channels)))
    depth = dep[0].astype(np.float32)
    n_world = np.stack(nrm, axis=2).astype(np.float32)
    beauty = np.stack(rgba, axis=2).astype(np.float32)
    h, w = depth.shape

    # Rotate world-space normals into camera space: n_cam = R^T n_world.
    rot = cam.matrix_world[:3, :3].astype(np.float32)
    normal = n_world.reshape(-1, 3) @ rot
    normal = normal.reshape(h, w, 3)
    length = np.sqrt(np.einsum("ijk,ijk->ij", normal, normal))

    # Background: no normal, or depth at/after the far plane (EEVEE writes
    # clip_end, Cycles 1e10), or anything non-finite.
    coverage = (np.isfinite(depth) & (depth > 0) & (depth < cam.clip_end * 0.9999)
                & np.isfinite(length) & (length > 0.5))
    safe = np.where(coverage, length, 1.0).astype(np.float32)
    normal = np.where(coverage[..., None], normal / safe[..., None], 0.0).astype(np.float32)
    depth = np.where(coverage, depth, np.inf).astype(np.float32)

    object_index, seen, slots = _object_index(channels, header, vl, names, (h, w))
    if not coverage.any():
        warnings.append("frame %d is all background: no object is in view of the camera" % frame)
    return Passes(normal=normal, depth=depth, coverage=coverage, beauty=beauty,
                  object_index=object_index, camera=cam, frame=frame, engine=eng,
                  object_names=seen, warnings=warnings, object_slots=slots)


def _object_index(channels, header, vl, names, shape):
    """``(pass_index, names seen, slots)`` of the front-most object per pixel, from
    Cryptomatte rank 0 (slots: 1 + index in the sorted names, 0 where none).

    EEVEE has no IndexOB pass, Cryptomatte works in both engines: its id is a
    hash of the object name, and the file's manifest maps names to hashes.
    """
    ids = _find(channels, vl + ".CryptoObject00", "r")
    if ids is None:
        ids = _find(channels, vl + ".CryptoObject00", "R")
    manifest = None
    for key, value in header.items():
        if key.startswith("cryptomatte/") and key.endswith("/manifest"):
            try:
                manifest = json.loads(value) or None
            except ValueError:
                manifest = None  # Blender writes an empty manifest when nothing is in view
    out = np.zeros(shape, np.int32)
    slots = np.zeros(shape, np.int16)
    if ids is None or manifest is None:
        return out, [], None
    bits = np.ascontiguousarray(ids[0], dtype=np.float32).view(np.uint32)
    masks = {}
    for name, hexhash in manifest.items():
        mask = bits == np.uint32(int(hexhash, 16))
        if mask.any() and name in names:
            out[mask] = names[name]
            masks[name] = mask
    seen = sorted(masks)
    for i, name in enumerate(seen):
        slots[masks[name]] = i + 1
    return out, seen, slots
