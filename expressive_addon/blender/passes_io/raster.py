"""Camera-space passes of a frame from a GPU raster of the evaluated meshes.

:func:`raster_passes` gives the same :class:`passes.Passes` as
:func:`passes.render_passes` (normal, depth, coverage, object index; rows
top-down; camera space x right, y up, z toward the camera; depth along the
view axis, ``inf`` on background) without starting a render. A render cannot
be started from inside a render, so this is what refreshes the descriptor
before each frame of an animation render (see :mod:`.frame_refresh`).

How: every visible mesh-like object of the depsgraph (its object instances,
so collection, particle and geometry-node instances included) is turned into
its evaluated mesh (``Object.to_mesh``: modifiers, shape keys and armatures
applied; text, curves, surfaces and metaballs converted), triangulated
(``Mesh.loop_triangles``) and drawn with Blender's ``gpu`` module, one batch
per distinct mesh, into two RGBA32F colour targets with a 32-bit float depth
buffer:

- target 0: camera-space unit normal and view-axis depth (``-z`` of the
  camera-space position, interpolated per fragment, so it is exact on planes);
- target 1: ``Object.pass_index``, a slot number naming the object, coverage.

Normals are the shading normals of the engine that renders the frame, as
its normal pass gives them (measured against Cycles and EEVEE on 4.5 and
5.2): corner normals (``Mesh.corner_normals``: smooth and flat faces, sharp
edges, custom normals, smooth by angle) interpolated over each triangle;
Cycles uses the triangle's own normal instead where the mesh is all flat,
and on 4.x vertex normals in one case (see :func:`_normal_rule`). They are
then flipped to face the camera when the triangle's geometric normal faces
away (Cycles flips both on a backfacing hit). The transforms are exact:
object-to-camera in float64 on the CPU, then float32.

Frame size and region: the same rules as :func:`passes.render_passes`
(resolution percentage; a border with *Crop to Border* gives the border's
pixels only, a border without it the full frame with background outside),
and the same :class:`passes.CameraInfo`, from the evaluated camera.

Limits, stated:

- ``beauty`` is all zeros: no shading is computed.
- Pixels are sampled at their centres (one sample, no filter): on silhouettes
  a render's filtered or jittered sample may land on the other side, so
  coverage can differ by about one pixel along the rim.
- Only mesh-like geometry is drawn: hair curves, point clouds, volumes and
  Grease Pencil are not, and a warning names them. Motion blur, depth of field
  and stereo views are ignored. Displacement done in the shader is not seen.
- The depsgraph decides what is evaluated: a render depsgraph (the one given
  to handlers during a render) has the render's visibility and modifier
  levels; a viewport depsgraph has the viewport's (e.g. Subdivision Surface
  viewport levels). Objects hidden for render are skipped in both.

Call from the main thread (Blender's rule for the ``gpu`` module).
"""

from __future__ import annotations

import bpy
import numpy as np

from .. import compat
from . import passes

__all__ = ["raster_passes", "raster_view", "collect", "RasterError", "MESH_LIKE_TYPES", "ENGINE"]

#: ``Passes.engine`` of a raster.
ENGINE = "RASTER"

#: Object types drawn through their evaluated mesh.
MESH_LIKE_TYPES = {'MESH', 'CURVE', 'SURFACE', 'META', 'FONT'}

#: Renderable types that have no triangles to draw (named in a warning).
_NOT_DRAWN = passes.RENDERABLE_TYPES - MESH_LIKE_TYPES


class RasterError(RuntimeError):
    """The raster cannot run here (no GPU context, image too large); says why."""


# ---------------------------------------------------------------------------
# GLSL

_TYPEDEF = "struct XrObject { mat4 model_view; mat4 normal_matrix; vec4 ids; };"

_VERT = """
void main()
{
  vec4 p = xr_obj.model_view * vec4(pos, 1.0);
  v_pos = p.xyz;
  v_nrm = mat3(xr_obj.normal_matrix) * nrm;
  v_geo = mat3(xr_obj.normal_matrix) * geo;
  gl_Position = proj * p;
}
"""

# ids: x pass index, y slot (1-based), z 1 for an orthographic camera.
_FRAG = """
void main()
{
  vec3 n = v_nrm;
  float len2 = dot(n, n);
  n = (len2 > 1e-30) ? n * inversesqrt(len2) : normalize(v_geo);
  vec3 to_cam = (xr_obj.ids.z > 0.5) ? vec3(0.0, 0.0, 1.0) : -v_pos;
  if (dot(v_geo, to_cam) < 0.0) {
    n = -n;
  }
  out_nd = vec4(n, -v_pos.z);
  out_id = vec4(xr_obj.ids.x, xr_obj.ids.y, 1.0, 0.0);
}
"""

_CACHE = {}


def _shader():
    sh = _CACHE.get("shader")
    if sh is not None:
        return sh
    import gpu
    iface = gpu.types.GPUStageInterfaceInfo("expressive_raster_iface")
    iface.smooth('VEC3', 'v_pos')
    iface.smooth('VEC3', 'v_nrm')
    iface.smooth('VEC3', 'v_geo')
    info = gpu.types.GPUShaderCreateInfo()
    info.typedef_source(_TYPEDEF)
    info.uniform_buf(0, 'XrObject', 'xr_obj')
    info.push_constant('MAT4', 'proj')
    info.vertex_in(0, 'VEC3', 'pos')
    info.vertex_in(1, 'VEC3', 'nrm')
    info.vertex_in(2, 'VEC3', 'geo')
    info.vertex_out(iface)
    info.fragment_out(0, 'VEC4', 'out_nd')
    info.fragment_out(1, 'VEC4', 'out_id')
    info.vertex_source(_VERT)
    info.fragment_source(_FRAG)
    sh = gpu.shader.create_from_info(info)
    _CACHE["shader"] = sh
    return sh


# ---------------------------------------------------------------------------
# public entry point


def raster_passes(scene, depsgraph=None, *, resolution_percentage=None, engine=None):
    """Rasterise the evaluated meshes of ``depsgraph`` from ``scene``'s camera.

    depsgraph: the evaluated scene to draw; default the context's evaluated
    depsgraph (``scene`` must then be the context scene) or else the depsgraph
    of ``scene``'s render view layer. In a ``frame_change_post`` handler pass
    the handler's: during a render it is the render's. resolution_percentage:
    override of the scene's, as in :func:`passes.render_passes`. engine:
    whose shading normals to reproduce, 'CYCLES' or 'EEVEE' (default the
    scene's; they differ on flat faces, see :func:`_normal_rule`).

    Returns :class:`passes.Passes` with ``engine`` 'RASTER', ``beauty`` zeros,
    ``object_names`` the objects seen. Raises :class:`passes.PassExportError`
    on bad input (no camera, panoramic camera, empty resolution) and
    :class:`RasterError` when the ``gpu`` module cannot be used here.
    """
    # check_scene also checks the engine: the raster draws the same for any,
    # but only follows the normals of EEVEE and Cycles.
    engine = compat.normalise_engine(engine or scene.render.engine)
    if engine not in compat.SUPPORTED_ENGINES:
        engine = compat.EEVEE  # corner normals, as the viewport and Workbench draw them
    passes.check_scene(scene, engine=engine, resolution_percentage=resolution_percentage)
    depsgraph = _depsgraph(scene, depsgraph)
    sc_eval = depsgraph.scene_eval
    cam_eval = sc_eval.camera
    if cam_eval is None:
        raise passes.PassExportError("the evaluated scene %r has no camera" % scene.name)
    cam = passes._camera_info(sc_eval, resolution_percentage=resolution_percentage)
    _ensure_gpu(depsgraph)

    return _raster(depsgraph, cam, engine, _border_mask(sc_eval.render, cam),
                   int(sc_eval.frame_current), render_visibility=True)


def raster_view(depsgraph, cam, *, engine=None, items=None):
    """Rasterise the evaluated meshes of ``depsgraph`` as seen by ``cam``, any view.

    ``cam``: a :class:`passes.CameraInfo` with explicit matrices and size, e.g.
    a 3D view's (see :mod:`.viewport`); its whole ``full_size`` is drawn.
    Visibility is the viewport's: objects hidden for render are drawn, those
    the depsgraph does not show are not. engine: whose shading normals
    ('EEVEE', the default, or 'CYCLES'). items: what :func:`collect` gave for
    this depsgraph and camera, to draw without reading the meshes again.

    Returns :class:`passes.Passes` as :func:`raster_passes`. Raises
    :class:`RasterError` when the ``gpu`` module cannot be used here.
    """
    engine = compat.normalise_engine(engine or compat.EEVEE)
    if engine not in compat.SUPPORTED_ENGINES:
        engine = compat.EEVEE
    w, h = cam.full_size
    if w < 1 or h < 1:
        raise ValueError("the view has no pixels (%dx%d)" % (w, h))
    _ensure_gpu(depsgraph)
    return _raster(depsgraph, cam, engine, None, int(depsgraph.scene_eval.frame_current),
                   render_visibility=False, items=items)


def collect(depsgraph, cam, engine=None, *, render_visibility=False):
    """``(items, warnings)``: the meshes :func:`raster_view` would draw (read once)."""
    return _collect(depsgraph, cam, compat.normalise_engine(engine or compat.EEVEE),
                    render_visibility=render_visibility)


def _raster(depsgraph, cam, engine, mask, frame, *, render_visibility, items=None):
    _x0, _y0, w, h = cam.region
    import gpu
    limit = gpu.capabilities.max_texture_size_get()
    if max(w, h) > limit:
        raise RasterError("frame %dx%d exceeds the GPU's largest texture (%d)" % (w, h, limit))

    if items is None:
        items, warnings = _collect(depsgraph, cam, engine, render_visibility=render_visibility)
    else:
        items, warnings = items[0], list(items[1])
    nd, ids = _draw(items, cam)

    coverage = ids[..., 2] > 0.5
    if mask is not None:
        coverage &= mask
    normal = np.where(coverage[..., None], nd[..., :3], np.float32(0.0)).astype(np.float32)
    depth = np.where(coverage, nd[..., 3], np.float32(np.inf)).astype(np.float32)
    object_index = np.where(coverage, np.rint(ids[..., 0]), 0).astype(np.int32)
    slots = np.unique(np.rint(ids[..., 1][coverage]).astype(np.int64))
    names = sorted({items[s - 1][0] for s in slots if 1 <= s <= len(items)})
    if not coverage.any():
        warnings.append("frame %d is all background: no object is in view of the camera" % frame)
    return passes.Passes(normal=normal, depth=depth, coverage=coverage,
                         beauty=np.zeros((h, w, 4), np.float32), object_index=object_index,
                         camera=cam, frame=frame, engine=ENGINE, object_names=names,
                         warnings=warnings)


# ---------------------------------------------------------------------------
# internals


def _depsgraph(scene, depsgraph):
    if depsgraph is not None:
        if depsgraph.scene.as_pointer() != scene.original.as_pointer():
            raise ValueError("the depsgraph is of scene %r, not of %r"
                             % (depsgraph.scene.name, scene.name))
        return depsgraph
    ctx = bpy.context
    if ctx.scene == scene:
        return ctx.evaluated_depsgraph_get()
    vl = passes._render_view_layer(scene)
    dg = vl.depsgraph
    if dg is None:
        raise ValueError("scene %r is not the context scene and has no depsgraph: "
                         "pass the depsgraph to raster" % scene.name)
    vl.update()
    return dg


def _ensure_gpu(depsgraph):
    if compat.gpu_is_initialised():
        return
    if depsgraph.mode == 'RENDER' and compat.gpu_start_needs_render():
        raise RasterError(
            "the gpu module is not initialised and Blender %s can only start it by rendering, "
            "which cannot be done inside a render: it is started when Refresh Descriptor Each "
            "Frame is turned on or a file with it on is loaded" % bpy.app.version_string)
    try:
        compat.ensure_gpu()
    except RuntimeError as exc:
        raise RasterError(str(exc)) from exc


def _f32(a):
    return np.ascontiguousarray(a, dtype=np.float32)


def _read(coll, attr, n, dtype, width=1):
    a = np.empty(n * width, dtype)
    coll.foreach_get(attr, a)
    return a if width == 1 else a.reshape(n, width)


def _attribute(me, name, domain_len, dtype, prop="value"):
    """A mesh attribute as an array, or None when the mesh has none of that name."""
    att = me.attributes.get(name)
    if att is None or len(att.data) != domain_len:
        return None
    return _read(att.data, prop, domain_len, dtype, 3 if prop == "vector" else 1)


def _normal_rule(me, engine):
    """How ``engine`` shades this mesh: 'FACE', 'CORNER' or 'POINT_SHARP_FACES'.

    EEVEE (and the viewport) use the corner normals everywhere. Cycles uses
    the triangle's own normal when every face is flat or every edge sharp
    ('FACE'), else the corner normals, except on 4.x for a mesh whose only
    sharpness is some flat faces (no sharp edges, no custom normals): vertex
    normals on its smooth faces, the triangle normal on its flat ones
    (``compat.CYCLES_SHARP_FACES_USE_VERTEX_NORMALS``).
    """
    if engine != compat.CYCLES:
        return 'CORNER'
    domain = me.normals_domain
    if domain == 'FACE':
        return 'FACE'
    if domain == 'CORNER' and compat.CYCLES_SHARP_FACES_USE_VERTEX_NORMALS \
            and not me.has_custom_normals:
        sharp_edge = _attribute(me, "sharp_edge", len(me.edges), bool)
        if sharp_edge is None or not sharp_edge.any():
            return 'POINT_SHARP_FACES'
    return 'CORNER'


def _mesh_arrays(me, engine):
    """(pos, nrm, geo): (3T, 3) float32 per triangle corner, in object space.

    geo is the triangle's own normal (its winding, for the backface test),
    nrm the shading normal of ``engine`` (see :func:`_normal_rule`).
    """
    tris = me.loop_triangles
    nt = len(tris)
    if nt == 0:
        return None
    n_corners, n_verts = len(me.loops), len(me.vertices)
    corners = _read(tris, "loops", nt * 3, np.int32)
    # Attribute reads are much faster than the RNA collections; both are kept
    # in case a mesh lacks the (internal) attribute.
    corner_vert = _attribute(me, ".corner_vert", n_corners, np.int32)
    if corner_vert is None:
        corner_vert = _read(me.loops, "vertex_index", n_corners, np.int32)
    co = _attribute(me, "position", n_verts, np.float32, prop="vector")
    if co is None:
        co = _read(me.vertices, "co", n_verts, np.float32, 3)
    verts = corner_vert[corners]
    pos = co[verts]

    p = pos.reshape(nt, 3, 3)
    tri_n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    length = np.sqrt(np.einsum("ij,ij->i", tri_n, tri_n))
    np.divide(tri_n, length[:, None], out=tri_n, where=length[:, None] > 0)
    geo = np.repeat(tri_n, 3, axis=0)

    rule = _normal_rule(me, engine)
    if rule == 'FACE':
        nrm = geo
    elif rule == 'CORNER':
        nrm = _read(me.corner_normals, "vector", n_corners, np.float32, 3)[corners]
    else:
        nrm = _read(me.vertices, "normal", n_verts, np.float32, 3)[verts]
        tri_face = _read(me.loop_triangle_polygons, "value", nt, np.int32)
        sharp = _attribute(me, "sharp_face", len(me.polygons), bool)
        if sharp is not None:
            flat = np.repeat(sharp[tri_face], 3)
            nrm[flat] = geo[flat]
    return _f32(pos), _f32(nrm), _f32(geo)


def _hidden_for_render(inst):
    src = inst.parent if inst.is_instance and inst.parent is not None else inst.object
    src = src.original
    return src.hide_render or not getattr(src, "visible_camera", True)


def _collect(depsgraph, cam, engine, *, render_visibility=True):
    """``(items, warnings)``: what to draw, one item per visible object instance.

    An item is ``(name, pass_index, model_view (4x4 float64, object to
    camera), arrays)``; ``arrays`` (see :func:`_mesh_arrays`) is shared by the
    instances of one evaluated object, so each mesh is read once.
    """
    view = cam.view_matrix
    items, warnings, skipped, cache = [], [], set(), {}
    for inst in depsgraph.object_instances:
        if not inst.show_self:
            continue
        ob = inst.object
        if ob.type not in MESH_LIKE_TYPES:
            if ob.type in _NOT_DRAWN:
                skipped.add("%s (%s)" % (ob.name, ob.type.lower()))
            continue
        if render_visibility and _hidden_for_render(inst):
            continue
        data = getattr(ob, "data", None)
        key = (ob.original.as_pointer(), data.as_pointer() if data is not None else 0, ob.type)
        arrays = cache.get(key, False)
        if arrays is False:
            try:
                me = ob.to_mesh()
            except RuntimeError as exc:
                warnings.append("%s has no mesh to draw: %s" % (ob.name, exc))
                me = None
            arrays = None
            if me is not None:
                try:
                    arrays = _mesh_arrays(me, engine)
                finally:
                    ob.to_mesh_clear()
            cache[key] = arrays
        if arrays is None:
            continue
        model = np.array(inst.matrix_world, dtype=np.float64)
        items.append((ob.name, int(ob.pass_index), view @ model, arrays))
    if skipped:
        warnings.append("not rasterised (no mesh surface): %s" % ", ".join(sorted(skipped)))
    return items, warnings


def _region_projection(cam):
    """The full-frame projection restricted to the rendered region (border crop)."""
    wf, hf = cam.full_size
    x0, y0, w, h = cam.region
    ax, bx = 2.0 * x0 / wf - 1.0, 2.0 * (x0 + w) / wf - 1.0
    ay, by = 1.0 - 2.0 * (y0 + h) / hf, 1.0 - 2.0 * y0 / hf
    sx, cx = 0.5 * (bx - ax), 0.5 * (bx + ax)
    sy, cy = 0.5 * (by - ay), 0.5 * (by + ay)
    a = np.eye(4)
    a[0, 0], a[0, 3] = 1.0 / sx, -cx / sx
    a[1, 1], a[1, 3] = 1.0 / sy, -cy / sy
    return a @ cam.projection_matrix


def _border_mask(r, cam):
    """Inside-the-border mask when a border is used without cropping, else None."""
    if not r.use_border or r.use_crop_to_border:
        return None
    wf, hf = cam.full_size
    x0 = int(round(r.border_min_x * wf))
    x1 = int(round(r.border_max_x * wf))
    y0b = int(round(r.border_min_y * hf))
    y1b = int(round(r.border_max_y * hf))
    mask = np.zeros((hf, wf), bool)
    mask[hf - y1b:hf - y0b, x0:x1] = True
    return mask


def _ubo_data(model_view, pass_index, slot, ortho):
    n3 = np.linalg.inv(model_view[:3, :3]).T
    nm = np.eye(4)
    nm[:3, :3] = n3
    ids = np.array([pass_index, slot, 1.0 if ortho else 0.0, 0.0])
    # std140: a mat4 is 16 floats, column by column.
    return _f32(np.concatenate([model_view.T.ravel(), nm.T.ravel(), ids]))


def _draw(items, cam):
    """Draw ``items``; returns the two targets as top-down (H, W, 4) float32 arrays."""
    import gpu
    import mathutils
    from gpu_extras.batch import batch_for_shader

    _x0, _y0, w, h = cam.region
    shader = _shader()
    proj = mathutils.Matrix(_region_projection(cam).tolist())
    ortho = cam.projection == 'ORTHO'
    t_nd = gpu.types.GPUTexture((w, h), format='RGBA32F')
    t_id = gpu.types.GPUTexture((w, h), format='RGBA32F')
    t_depth = gpu.types.GPUTexture((w, h), format='DEPTH_COMPONENT32F')
    fb = gpu.types.GPUFrameBuffer(color_slots=(t_nd, t_id), depth_slot=t_depth)
    batches = {}
    blend = gpu.state.blend_get()
    depth_test = gpu.state.depth_test_get()
    depth_mask = gpu.state.depth_mask_get()
    try:
        with fb.bind():
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            gpu.state.viewport_set(0, 0, w, h)
            gpu.state.blend_set('NONE')
            gpu.state.face_culling_set('NONE')
            gpu.state.depth_test_set('LESS_EQUAL')
            gpu.state.depth_mask_set(True)
            shader.bind()
            shader.uniform_float("proj", proj)
            for slot, (_name, pass_index, model_view, arrays) in enumerate(items, start=1):
                batch = batches.get(id(arrays))
                if batch is None:
                    pos, nrm, geo = arrays
                    batch = batch_for_shader(shader, 'TRIS', {"pos": pos, "nrm": nrm, "geo": geo})
                    batches[id(arrays)] = batch
                data = _ubo_data(model_view, pass_index, slot, ortho)
                ubo = gpu.types.GPUUniformBuf(gpu.types.Buffer('FLOAT', data.size, data))
                shader.uniform_block("xr_obj", ubo)
                batch.draw(shader)
            # Flat Buffers: see gpu_descriptor._read (4.5 strides).
            buf_nd = gpu.types.Buffer('FLOAT', w * h * 4)
            buf_id = gpu.types.Buffer('FLOAT', w * h * 4)
            fb.read_color(0, 0, w, h, 4, 0, 'FLOAT', data=buf_nd)
            fb.read_color(0, 0, w, h, 4, 1, 'FLOAT', data=buf_id)
    finally:
        gpu.state.blend_set(blend)
        gpu.state.depth_test_set(depth_test)
        gpu.state.depth_mask_set(depth_mask)
    nd = np.asarray(buf_nd, dtype=np.float32).reshape(h, w, 4)[::-1]
    ids = np.asarray(buf_id, dtype=np.float32).reshape(h, w, 4)[::-1]
    return np.ascontiguousarray(nd), np.ascontiguousarray(ids)
