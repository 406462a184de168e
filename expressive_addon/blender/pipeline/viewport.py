"""The live viewport descriptor: the 3D view's own descriptor in the images the styles read.

The screen-space styles read the descriptor images (``Expressive Curvature``,
``Expressive Directions``, ``Expressive Singularities``) at the *Window*
texture coordinate. In a 3D view that coordinate spans the view's region, so
the images must hold the descriptor of that region, from its own view and
projection matrices, at its own size. This module computes it.

The core is :func:`refresh_view` (explicit matrices and size, no window
needed): it rasters the evaluated meshes (:func:`raster.raster_view`),
computes the descriptor with the scene's settings, and writes the images.
The Blender glue around it is thin:

- a ``SpaceView3D`` draw handler that only *records* each region's matrices,
  size and shading, and flags the state dirty when they changed (it never
  computes anything and never writes images);
- ``depsgraph_update_post`` and ``frame_change_post`` handlers that flag it
  dirty (updates of images, materials, node trees, worlds and lights do not:
  they move no pixel of the normal or depth, and our own image writes must
  not start a refresh loop);
- a ``bpy.app.timers`` function, armed only while the state is dirty, that
  does at most one refresh per call, throttled.

Rules (see docs/viewport.md):

- **Owner.** One view owns the images: among the 3D views in Material
  Preview or Rendered shading, the one whose matrices or size changed last
  (the one the artist navigates); a tie goes to the largest. In quad view
  only the user-perspective quadrant (``space.region_3d``) may own. A view
  not drawn for :data:`FORGET_S` seconds is forgotten. Other views in those
  shadings show a note that their styles follow the owner view.
- **Camera view** rasters the whole region, passepartout included (the
  Window coordinate spans the region); the diffusion scale follows the
  camera frame's height in the region.
- **Scale.** ``s`` = (camera frame or region height) / render height.
  Diffusion: iterations ``round(I * s**2)``: the diffusion's reach grows as
  the square root of the iterations, in pixels, so the same reach in render
  pixels needs ``s**2`` times the steps. Per-pixel curvature is given per
  *render* pixel (``pixel_size = 1/s``), so tanh-mapped styles look as in
  the final frame.
- **Throttle.** At most one refresh every ``max(MIN_INTERVAL_S, 2 x the
  last refresh's time)``: the interface keeps at least two thirds of the
  time however slow the refresh.
- **Budget.** Above ``scene.expressive.viewport_triangle_budget`` triangles
  in view the refresh is skipped and the panel says so (no freeze).
- **Renders.** A render never sees the viewport's descriptor when it is
  started from the main thread (F12 / Ctrl+F12 keys, the add-on's
  operators, scripts, ``blender -b``): :func:`release` puts the camera
  descriptor back first (the copy kept when the viewport took the images,
  else a fresh camera raster). While any render runs, no refresh happens.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ...core import descriptor as core_descriptor
from .. import compat
from ..descriptor import descriptor_backend, descriptor_frames
from ..passes_io import images, passes, raster
from ..nodes import node_builder

__all__ = ["ViewInfo", "Report", "refresh_view", "view_camera", "view_scale",
           "scaled_iterations", "camera_frame_height", "release", "status_line",
           "note_view", "note_depsgraph_update", "tick", "register", "unregister"]

#: Custom property on the descriptor images: who wrote them ('camera' or 'viewport').
SOURCE_KEY = descriptor_frames.SOURCE_KEY

#: The images the styles read (the coloured ``view`` image stays the camera's).
DATA_KEYS = ("curvature", "directions", "singular")

#: Shortest time between two refreshes (seconds).
MIN_INTERVAL_S = 0.2
#: A view not drawn for this long is forgotten (closed area, other shading).
FORGET_S = 2.0
#: Delay from the first change to the first refresh (lets a drag settle).
FIRST_DELAY_S = 0.05

_LIVE_SHADINGS = ('MATERIAL', 'RENDERED')


# ---------------------------------------------------------------------------
# Pure parts: matrices and sizes in, numbers out


@dataclass
class ViewInfo:
    """What the draw handler records of one 3D view region."""
    key: tuple                       # (area pointer, region pointer)
    view_matrix: np.ndarray          # 4x4 world -> view
    projection_matrix: np.ndarray    # 4x4 view -> clip (RegionView3D.window_matrix)
    width: int
    height: int
    shading: str = 'MATERIAL'        # View3DShading.type
    perspective: str = 'PERSP'       # RegionView3D.view_perspective
    quad_side: bool = False          # a locked quadrant of quad view (never owns)
    camera_frame_height: float = 0.0  # camera view: camera frame height in region pixels
    engine: str = ''                 # scene engine ('' : EEVEE rules, Material Preview)

    def signature(self):
        """What must stay equal for the images to stay right for this view."""
        return (self.width, self.height, self.shading,
                tuple(np.round(self.view_matrix, 7).ravel()),
                tuple(np.round(self.projection_matrix, 7).ravel()),
                round(self.camera_frame_height, 3))

    @property
    def eligible(self):
        return (self.shading in _LIVE_SHADINGS and not self.quad_side
                and self.width > 0 and self.height > 0)


@dataclass
class Report:
    """The outcome of one :func:`refresh_view`."""
    status: str                  # 'LIVE', 'EMPTY' (no surface in view), 'SKIPPED', 'ERROR'
    message: str
    width: int = 0
    height: int = 0
    seconds: float = 0.0
    triangles: int = 0
    iterations: int = 0
    scale: float = 1.0
    backend: str = ''
    passes: object = None        # passes.Passes of the view (LIVE / EMPTY)
    descriptor: object = None    # core.descriptor.Descriptor written (LIVE / EMPTY)
    warnings: list = field(default_factory=list)

    @property
    def written(self):
        return self.status in ('LIVE', 'EMPTY')


def view_camera(view_matrix, projection_matrix, width, height):
    """A :class:`passes.CameraInfo` for an arbitrary view (e.g. a 3D view region).

    view_matrix: 4x4 world-to-view (rigid); projection_matrix: 4x4 OpenGL
    view-to-clip; width, height: pixels. The clip range is read back from
    the projection.
    """
    v = np.array(view_matrix, dtype=np.float64).reshape(4, 4)
    p = np.array(projection_matrix, dtype=np.float64).reshape(4, 4)
    w, h = int(width), int(height)
    if w < 1 or h < 1:
        raise ValueError("the view has no pixels (%dx%d)" % (w, h))
    if not (np.isfinite(v).all() and np.isfinite(p).all()):
        raise ValueError("the view or projection matrix is not finite")
    ortho = abs(p[3, 3] - 1.0) < 1e-9 and abs(p[3, 2]) < 1e-12
    a, b = p[2, 2], p[2, 3]
    if ortho:
        near, far = (b + 1.0) / a, (b - 1.0) / a
    else:
        near, far = b / (a - 1.0), b / (a + 1.0)
    return passes.CameraInfo('ORTHO' if ortho else 'PERSP', np.linalg.inv(v), v, p, (w, h),
                             (0, 0, w, h), float(near), float(far))


def camera_frame_height(perspective_matrix, frame_corners_world, region_height):
    """Height in region pixels of the camera frame seen in camera view.

    perspective_matrix: the region's window @ view matrix; frame_corners_world:
    the camera's four frame corners in world space (``Camera.view_frame``
    through the camera's world matrix). Returns 0.0 when they cannot be
    projected.
    """
    m = np.array(perspective_matrix, dtype=np.float64).reshape(4, 4)
    c = np.asarray(frame_corners_world, dtype=np.float64).reshape(-1, 3)
    hom = np.c_[c, np.ones(len(c))] @ m.T
    wq = hom[:, 3]
    if not (np.abs(wq) > 1e-12).all():
        return 0.0
    y = hom[:, 1] / wq
    return float((y.max() - y.min()) * 0.5 * region_height)


def view_scale(view_height, render_height, camera_frame_px=0.0):
    """``s``: how many view pixels one render pixel spans (1 at render size).

    Camera view: the camera frame's height in the region over the render
    height; any other view: the region height over the render height.
    """
    if render_height <= 0:
        return 1.0
    ref = camera_frame_px if camera_frame_px and camera_frame_px > 0 else view_height
    return max(float(ref) / float(render_height), 1e-6)


def scaled_iterations(iterations, scale):
    """Diffusion steps for a view at scale ``s``: ``round(iterations * s**2)``.

    The explicit diffusion spreads the gradient over about ``sqrt(2 * steps *
    step_size)`` pixels; the same reach in render pixels is ``s`` times as many
    view pixels, hence ``s**2`` times the steps (the one rule of
    :func:`core.descriptor.rescaled_iterations`, which the resolution
    percentage follows too).
    """
    return core_descriptor.rescaled_iterations(iterations, scale)


def _render_size(scene):
    r = scene.render
    pct = r.resolution_percentage / 100.0
    return max(int(r.resolution_x * pct), 0), max(int(r.resolution_y * pct), 0)


def count_triangles(depsgraph):
    """Triangles the raster would draw (mesh objects; instances counted each time).

    Read from the evaluated meshes' loop and face counts (a face of n corners
    gives n - 2 triangles), without triangulating anything; objects that are
    not meshes (curves, text, metaballs) are counted after conversion by the
    raster itself, not here.
    """
    total = 0
    for inst in depsgraph.object_instances:
        if not inst.show_self:
            continue
        ob = inst.object
        if ob.type != 'MESH':
            continue
        me = ob.data
        total += max(len(me.loops) - 2 * len(me.polygons), 0)
    return total


def refresh_view(scene, depsgraph, view_matrix, projection_matrix, width, height, *,
                 render_size=None, camera_frame_px=0.0, engine=None, write=True,
                 triangle_budget=None):
    """Descriptor of one view, written into the images the styles read. Returns a :class:`Report`.

    scene, depsgraph: what to draw (the depsgraph evaluates the scene).
    view_matrix, projection_matrix: 4x4 (RegionView3D.view_matrix, .window_matrix);
    width, height: the region in pixels. render_size: (W, H) the final frame
    (default the scene's, after percentage) that sets the scale (see
    :func:`view_scale`, :func:`scaled_iterations`). camera_frame_px: camera
    view only, the camera frame's height in the region. engine: whose shading
    normals ('EEVEE' default, Material Preview; 'CYCLES' in Rendered shading
    with Cycles). write: False computes without touching the images.
    triangle_budget: skip (status 'SKIPPED') above this many triangles
    (default ``scene.expressive.viewport_triangle_budget``; 0: no limit).

    Never raises on bad input: a region of size zero, too many triangles or
    no GPU give a report saying so, and the images are left as they were.
    """
    t0 = time.perf_counter()
    w, h = int(width), int(height)
    if w < 1 or h < 1:
        return Report('SKIPPED', "the view has no pixels (%dx%d): nothing to refresh" % (w, h),
                      w, h)
    st = getattr(scene, "expressive", None)
    if triangle_budget is None:
        triangle_budget = int(getattr(st, "viewport_triangle_budget", 0) or 0)
    tris = count_triangles(depsgraph)
    if triangle_budget and tris > triangle_budget:
        return Report('SKIPPED', "paused: %s triangles in view, over the budget of %s"
                      % (_count(tris), _count(triangle_budget)), w, h,
                      seconds=time.perf_counter() - t0, triangles=tris)
    rw, rh = render_size if render_size is not None else _render_size(scene)
    s = view_scale(h, rh, camera_frame_px)
    settings = descriptor_frames.DescriptorSettings.from_scene(scene) if st is not None \
        else descriptor_frames.DescriptorSettings()
    # the render's own steps (its relative scale, or its steps at its percentage), then the view's
    iters = scaled_iterations(settings.iterations_for(rh), s)
    try:
        cam = view_camera(view_matrix, projection_matrix, w, h)
        p = raster.raster_view(depsgraph, cam, engine=engine)
    except (raster.RasterError, RuntimeError, SystemError) as exc:
        return Report('ERROR', "no GPU raster here (%s): the images keep the camera descriptor"
                      % exc, w, h, seconds=time.perf_counter() - t0, triangles=tris, scale=s)
    except ValueError as exc:
        return Report('ERROR', str(exc), w, h, seconds=time.perf_counter() - t0,
                      triangles=tris, scale=s)
    _ortho_depth_shift(p)
    if settings.units == 'WORLD':
        pixel_size = p.pixel_size
    else:
        pixel_size = None if abs(s - 1.0) < 1e-9 else 1.0 / s
    try:
        imp = descriptor_frames.importance_map(p, settings)
        desc, used, _msg = descriptor_backend.compute(
            p.normal, p.depth, backend=settings.backend,
            foreshortening=settings.foreshortening, iterations=iters, importance=imp,
            pixel_size=pixel_size)
    except (ValueError, RuntimeError) as exc:
        return Report('ERROR', "descriptor not computed: %s" % exc, w, h,
                      seconds=time.perf_counter() - t0, triangles=tris, scale=s)
    empty = not p.coverage.any()
    if write:
        write_images(desc)
    secs = time.perf_counter() - t0
    status = 'EMPTY' if empty else 'LIVE'
    msg = ("no surface in view" if empty else
           "live, %dx%d, %d ms" % (w, h, int(round(secs * 1000))))
    return Report(status, msg, w, h, seconds=secs, triangles=tris, iterations=iters, scale=s,
                  backend=used, passes=p, descriptor=desc, warnings=list(p.warnings))


def _ortho_depth_shift(p):
    """Orthographic views: depth is measured from the view's eye, which may sit inside
    the scene (Blender's orthographic clip range is centred on it). Pixels at or behind
    the eye would be invalid, so when the nearest surface is closer than 0.1 all depths
    are shifted to put it at 1 (an orthographic projection does not change with the
    shift; only the silhouette ramp on log depth sees it). The view matrix is moved
    back by the same amount so the passes stay consistent."""
    if p.camera.projection != 'ORTHO' or not p.coverage.any():
        return
    dmin = float(p.depth[p.coverage].min())
    if dmin >= 0.1:
        return
    off = 1.0 - dmin
    p.depth[p.coverage] += np.float32(off)
    t = np.eye(4)
    t[2, 3] = -off
    p.camera.view_matrix = t @ p.camera.view_matrix
    p.camera.matrix_world = np.linalg.inv(p.camera.view_matrix)
    t[2, 3] = off
    p.camera.projection_matrix = p.camera.projection_matrix @ t


def _count(n):
    if n >= 1_000_000:
        return "%.1fM" % (n / 1e6)
    if n >= 1000:
        return "%dk" % int(round(n / 1e3))
    return str(n)


# ---------------------------------------------------------------------------
# The images: the viewport's writes and the camera descriptor kept aside

_kept = {}      # key -> (w, h, float32 RGBA pixels, bottom-up) of the camera descriptor


def _image(key):
    return images.find_own_image(descriptor_frames.IMAGE_NAMES[key])


def images_source():
    """'viewport', 'camera' or '' (no descriptor images) of the images the styles read."""
    img = _image("curvature")
    if img is None:
        return ''
    return 'viewport' if img.get(SOURCE_KEY) == 'viewport' else 'camera'


def _keep_camera_images():
    """Copy the camera descriptor aside before the viewport first writes over it."""
    for key in DATA_KEYS:
        img = _image(key)
        if img is None or img.get(SOURCE_KEY) == 'viewport' or not img.size[0]:
            continue
        w, h = img.size
        buf = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(buf)
        _kept[key] = (w, h, buf)


def _put(key, w, h, flat, source):
    """Write pixels (bottom-up RGBA) into our image ``key``, resized in place."""
    name = descriptor_frames.IMAGE_NAMES[key]
    img = _image(key)
    if img is not None and not img.is_float:
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
        img[images.OWNER_KEY] = name
        img.colorspace_settings.name = 'Non-Color'
        img.alpha_mode = 'CHANNEL_PACKED'
        if hasattr(img, "use_half_precision"):
            img.use_half_precision = False
    elif tuple(img.size) != (w, h):
        # In place: the node groups keep pointing at it, so no shader is rebuilt.
        img.scale(w, h)
    img.pixels.foreach_set(flat)
    img.update()
    img[SOURCE_KEY] = source
    return img


def write_images(desc):
    """Write the viewport's descriptor into the images the styles read."""
    _keep_camera_images()
    planes = {
        "curvature": np.dstack([desc.k1, desc.k2, desc.mean, desc.gaussian]),
        "directions": np.dstack([desc.dir1, desc.dir2]),
        "singular": np.dstack([desc.silhouette, desc.crease, desc.conductance,
                               desc.valid.astype(np.float32)]),
    }
    for key, arr in planes.items():
        h, w = arr.shape[:2]
        flat = np.ascontiguousarray(arr[::-1], dtype=np.float32).ravel()
        _put(key, w, h, flat, 'viewport')
    node_builder.bind_images()


def release(scene=None):
    """Put the camera descriptor back into the images (before a render). Main thread only.

    Returns what was done: '' (nothing to do), 'kept' (the copy kept when the
    viewport took the images), 'raster' (no copy: a camera raster at render
    size) or an error message starting with 'not restored'.
    """
    _state["dirty"] = True          # the owner view takes the images back afterwards
    if images_source() != 'viewport':
        return ''
    if threading.current_thread() is not threading.main_thread():
        return "not restored: off the main thread"
    if all(k in _kept for k in DATA_KEYS):
        for key in DATA_KEYS:
            w, h, flat = _kept[key]
            _put(key, w, h, flat, 'camera')
        return 'kept'
    scene = scene or bpy.context.scene
    try:
        p = raster.raster_passes(scene)
        settings = descriptor_frames.DescriptorSettings.from_scene(scene)
        desc = descriptor_frames.compute(p, settings, backend='NUMPY')
        descriptor_frames.store_images(desc)
        for key in DATA_KEYS:
            img = _image(key)
            if img is not None:
                img[SOURCE_KEY] = 'camera'
    except Exception as exc:  # a render must still start: say why
        msg = "not restored: %s: %s" % (type(exc).__name__, exc)
        _state["last"] = Report('ERROR', "camera descriptor %s" % msg)
        return msg
    return 'raster'


# ---------------------------------------------------------------------------
# State and the thin glue

_state = {"views": {}, "owner": None, "dirty": False, "rendering": False, "last": None,
          "next_at": 0.0, "timer": False, "problem": "", "settings": None}


def _uses_screen_space(scene):
    """True when some visible object has a styled material reading the screen-space images."""
    from ..shading import materials
    for ob in scene.objects:
        if ob.type not in raster.MESH_LIKE_TYPES:
            continue
        for slot in getattr(ob, "material_slots", ()):
            mat = slot.material
            if mat is None or not mat.get(materials.STYLE_KEY) or mat.node_tree is None:
                continue
            for node in mat.node_tree.nodes:
                sock = node.inputs.get("Object Space") if node.type == 'GROUP' else None
                if sock is not None and (sock.is_linked or sock.default_value < 0.999):
                    return True
    return False


def note_view(view, now=None):
    """Record a view drawn now; True when it changed (the state is then dirty)."""
    now = time.monotonic() if now is None else now
    views = _state["views"]
    sig = view.signature()
    old = views.get(view.key)
    changed = old is None or old[1] != sig
    views[view.key] = (view, sig, now if changed else old[2], now)
    if changed and view.eligible:
        _state["dirty"] = True
    return changed


def choose_owner(now=None):
    """The view that owns the images now (see the module rules), or None."""
    now = time.monotonic() if now is None else now
    views = _state["views"]
    for key in [k for k, v in views.items() if now - v[3] > FORGET_S]:
        del views[key]
    best = None
    for view, _sig, changed_at, _seen in views.values():
        if not view.eligible:
            continue
        rank = (changed_at, view.width * view.height)
        if best is None or rank > best[0]:
            best = (rank, view)
    return None if best is None else best[1]


_IGNORED_UPDATES = ("Image", "Material", "NodeTree", "World", "Light", "Texture", "Brush",
                    "Palette", "Screen", "WindowManager", "WorkSpace", "Text")


def _settings_signature(scene):
    """What of the scene itself changes the viewport descriptor: its settings, the render
    size (the scale) and the frame. A Scene in the depsgraph updates dirties the state
    only when this changed (Blender lists the scene for many unrelated edits)."""
    st = getattr(scene, "expressive", None)
    d = descriptor_frames.DescriptorSettings.from_scene(scene) if st is not None else None
    vals = () if d is None else (d.foreshortening, d.iterations, d.units, d.importance_mode,
                                 getattr(d.importance_image, "name", None), d.focus_distance,
                                 d.focus_falloff, d.backend,
                                 int(getattr(st, "viewport_triangle_budget", 0)))
    return vals + (_render_size(scene), int(scene.frame_current))


def note_depsgraph_update(depsgraph, scene=None):
    """Dirty unless every update is one that moves no pixel of normal or depth. True if dirty.

    Ignored: images, materials, node trees, worlds, lights (and other data that only
    shade), shading-only updates of objects and meshes (Blender sends them to the
    objects whose images we write), and the scene unless its descriptor settings,
    render size or frame changed."""
    for u in depsgraph.updates:
        rna = type(u.id).__name__
        if rna.endswith(_IGNORED_UPDATES):
            continue
        if not (u.is_updated_transform or u.is_updated_geometry) and rna != "Scene":
            continue                # shading only: e.g. objects whose images we just wrote
        if rna == "Scene":
            if scene is None:
                continue
            sig = _settings_signature(scene.original if hasattr(scene, "original") else scene)
            if sig == _state.get("settings"):
                continue
            _state["settings"] = sig
        _state["dirty"] = True
        return True
    return False


def live_enabled(scene):
    st = getattr(scene, "expressive", None)
    return st is not None and st.viewport_descriptor


def tick(scene, depsgraph, now=None):
    """One step of the timer: at most one refresh. Returns ``(report or None, wait)``;
    ``wait`` is the seconds until the next step, None when nothing is pending."""
    now = time.monotonic() if now is None else now
    if _state["rendering"]:
        return None, 0.5
    owner = choose_owner(now)
    if owner is None or not live_enabled(scene) or not _uses_screen_space(scene):
        _state["owner"] = None
        if images_source() == 'viewport':
            release(scene)
        _state["dirty"] = False
        return None, None
    if owner.key != _state["owner"]:
        _state["owner"] = owner.key
        _state["dirty"] = True
    if not _state["dirty"]:
        return None, None
    if now < _state["next_at"]:
        return None, _state["next_at"] - now
    _state["dirty"] = False
    _state["settings"] = _settings_signature(scene)
    rep = refresh_view(scene, depsgraph, owner.view_matrix, owner.projection_matrix,
                       owner.width, owner.height, camera_frame_px=owner.camera_frame_height,
                       engine=owner.engine or None)
    _state["last"] = rep
    _state["next_at"] = now + max(MIN_INTERVAL_S, 2.0 * rep.seconds)
    if rep.status == 'ERROR':
        _report(rep.message)
    return rep, (None if not _state["dirty"] else max(MIN_INTERVAL_S, 2.0 * rep.seconds))


def status_line(scene):
    """One line for the panel: which source the viewport shows now."""
    if not live_enabled(scene):
        return "Viewport: camera descriptor (live viewport descriptor off)"
    if _state["rendering"]:
        return "Viewport: paused while rendering"
    rep = _state["last"]
    src = images_source()
    if src == 'viewport' and rep is not None and rep.written:
        stale = " (updating)" if _state["dirty"] else ""
        if rep.status == 'EMPTY':
            return "Viewport: live, %dx%d, no surface in view" % (rep.width, rep.height)
        return "Viewport: live, %dx%d, %d ms%s" % (rep.width, rep.height,
                                                   int(round(rep.seconds * 1000)), stale)
    if rep is not None and not rep.written:
        return "Viewport: camera descriptor (%s)" % rep.message
    if _state["owner"] is None:
        return "Viewport: camera descriptor (no 3D view in Material Preview or Rendered)"
    return "Viewport: camera descriptor (stale view, refresh pending)"


def _report(msg):
    if msg != _state["problem"]:
        _state["problem"] = msg
        print("Expressive viewport: " + msg, file=sys.stderr)


def view_from_context(context):
    """A :class:`ViewInfo` of the 3D view region being drawn, or None."""
    area, region, space, rv3d = (getattr(context, k, None) for k in
                                 ("area", "region", "space_data", "region_data"))
    if area is None or region is None or space is None or rv3d is None \
            or getattr(space, "type", "") != 'VIEW_3D':
        return None
    quad_side = bool(len(getattr(space, "region_quadviews", ()) or ())) and \
        space.region_3d is not None and rv3d.as_pointer() != space.region_3d.as_pointer()
    frame_px = 0.0
    scene = context.scene
    if rv3d.view_perspective == 'CAMERA' and scene is not None and scene.camera is not None:
        cam = scene.camera
        mw = np.array(cam.matrix_world, dtype=np.float64)
        corners = [mw @ np.array([*c, 1.0]) for c in cam.data.view_frame(scene=scene)]
        frame_px = camera_frame_height(np.array(rv3d.perspective_matrix),
                                       [c[:3] for c in corners], region.height)
    shading = space.shading.type
    engine = scene.render.engine if shading == 'RENDERED' and scene is not None else ''
    return ViewInfo((area.as_pointer(), region.as_pointer()), np.array(rv3d.view_matrix),
                    np.array(rv3d.window_matrix), int(region.width), int(region.height),
                    shading, rv3d.view_perspective, quad_side, frame_px, engine)


def _draw_callback():
    """Draw handler: record the view, arm the timer if it changed; draw a note if not owner."""
    try:
        context = bpy.context
        view = view_from_context(context)
        if view is None or not live_enabled(context.scene):
            return
        note_view(view)
        if view.eligible and _settings_signature(context.scene) != _state["settings"]:
            _state["dirty"] = True      # a setting changed without a depsgraph update
        if _state["dirty"]:
            _arm()
        if view.eligible and _state["owner"] is not None and _state["owner"] != view.key \
                and images_source() == 'viewport':
            _note("Expressive: styles here follow another 3D view's descriptor")
        elif view.eligible and _state["owner"] == view.key:
            rep = _state["last"]
            if rep is not None and not rep.written:
                _note("Expressive: camera descriptor, not this view (%s)" % rep.message)
    except Exception as exc:  # never break drawing
        _report("draw handler: %s: %s" % (type(exc).__name__, exc))


def _note(text):
    import blf
    blf.size(0, 12)
    blf.position(0, 12, 12, 0)
    blf.color(0, 1.0, 0.8, 0.3, 1.0)
    blf.draw(0, text)


def _timer():
    try:
        scene = bpy.context.scene
        if scene is None:
            _state["timer"] = False
            return None
        depsgraph = bpy.context.evaluated_depsgraph_get()
        _rep, wait = tick(scene, depsgraph)
    except Exception as exc:  # a timer that raises is dropped by Blender: report, stop
        _report("refresh: %s: %s" % (type(exc).__name__, exc))
        wait = None
    if wait is None:
        _state["timer"] = False
        return None
    return max(wait, 0.01)


def _arm():
    if _state["timer"] or bpy.app.background:
        return
    _state["timer"] = True
    bpy.app.timers.register(_timer, first_interval=FIRST_DELAY_S, persistent=True)


@bpy.app.handlers.persistent
def _on_depsgraph_update(scene, depsgraph=None):
    if not _state["views"] or depsgraph is None or _state["rendering"]:
        return
    if note_depsgraph_update(depsgraph, scene):
        _arm()


@bpy.app.handlers.persistent
def _on_frame_change(scene, depsgraph=None):
    if not _state["views"] or _state["rendering"]:
        return
    if depsgraph is not None and depsgraph.mode == 'RENDER':
        return
    _state["dirty"] = True
    _arm()


@bpy.app.handlers.persistent
def _on_render_init(scene, *_args):
    # Python state only off the main thread (interface renders run on a job thread).
    _state["rendering"] = True
    if threading.current_thread() is threading.main_thread():
        release(scene)
    elif images_source() == 'viewport':
        _report("a render started from Blender's own menu ran off the main thread while "
                "the viewport held the descriptor images: it used the viewport's descriptor. "
                "Render with F12 / Ctrl+F12 or the Expressive operators instead")


@bpy.app.handlers.persistent
def _on_render_done(scene, *_args):
    _state["rendering"] = False
    _state["dirty"] = True


@bpy.app.handlers.persistent
def _on_load_pre(*_args):
    reset()


def reset():
    """Forget views, the kept camera copy and the last report (new file, tests)."""
    _kept.clear()
    # The timer is persistent (kept across file loads); ask rather than assume.
    _state.update(views={}, owner=None, dirty=False, rendering=False, last=None, next_at=0.0,
                  problem="", settings=None, timer=bpy.app.timers.is_registered(_timer))


HANDLERS = (("depsgraph_update_post", _on_depsgraph_update),
            ("frame_change_post", _on_frame_change),
            ("render_init", _on_render_init),
            ("render_complete", _on_render_done),
            ("render_cancel", _on_render_done),
            ("load_pre", _on_load_pre))

_draw_handle = []
_exit_hooks = []


def on_toggle(settings, context=None):
    """Update of ``viewport_descriptor``: off gives the images back to the camera now."""
    _state["last"] = None
    if not settings.viewport_descriptor and images_source() == 'viewport':
        release(getattr(context, "scene", None))
    else:
        _state["dirty"] = True
        _arm()


def register():
    unregister()
    compat.add_handlers(HANDLERS, _exit_hooks)
    if not bpy.app.background:
        _draw_handle.append(bpy.types.SpaceView3D.draw_handler_add(
            _draw_callback, (), 'WINDOW', 'POST_PIXEL'))


def unregister():
    compat.remove_handlers(HANDLERS, _exit_hooks)
    while _draw_handle:
        bpy.types.SpaceView3D.draw_handler_remove(_draw_handle.pop(), 'WINDOW')
    if bpy.app.timers.is_registered(_timer):
        bpy.app.timers.unregister(_timer)
    _state["timer"] = False
    try:
        if images_source() == 'viewport':
            release()
    except Exception:  # restricted context while add-ons unregister
        pass
    reset()
