"""Pick a shape on the rendered object into the apparent relief map (thesis 3.1,
5.1.1: "users paint the map, or pick a shape on the object to select it").

A pixel of the frame's descriptor (the ``Expressive Curvature`` image of
Compute Descriptor) has principal curvatures (k1, k2); the Expressive Relief
Map group reads its relief value at (x, y) = (tanh(alpha k1), tanh(alpha k2))
of the map. :func:`pick` raises (or lowers) the map around that point with
:func:`core.relief_paint.raise_shape`, so every pixel of that shape type gets
the new relief value.

Pixels are given in the descriptor image's coordinates, origin at the
bottom-left pixel as everywhere in Blender's images (``pixel_y = 0`` is the
bottom row of the render).

Which images are edited (never a user's image by surprise):

* a relief-map preset of ours (``Expressive Relief Map ...``, marked by
  :func:`images.set_image` and ``relief_maps.PRESET_KEY``); once edited it is
  marked ``relief_maps.MODIFIED_KEY`` so even ``ensure_presets(reset=True)``
  keeps the edit;
* the image that the Expressive Relief Map group reads, whoever made it: the
  user assigned it to the group (``relief_maps.use_image`` or by hand), and
  editing the map the group reads is the point of picking. A user's image is
  edited in memory (re-packed if it was packed): save it from the Image
  Editor to keep the change on disk. Undo reverts picks in packed images
  (all our presets; an undo handler re-reads them) only: Blender keeps the
  pixels of unpacked images across undo; :func:`restore_if_stale` keeps
  Adjust Last Operation right for them;
* no other image: any other user image, and our non-relief images (descriptor,
  X-Toon, lit spheres), are refused with an error.

The map is its red channel (the group reads red); the result is written into
R, G and B, alpha is kept. The stored values are edited: a user's map in an
sRGB colour space is read by the group after conversion, so keep maps
Non-Color (as our presets are).

From the mouse (the Pick Shape operator's invoke): in the Image Editor the
View2D view coordinates are the image's normalised coordinates, mapped onto
the descriptor image's size (so the editor may show the Render Result or any
descriptor image); in a 3D viewport in camera view, the camera frame's
projected corners give them. Both assume the descriptor covers the whole
frame (no border render).
"""

import numpy as np

import bpy

from ...core import relief_paint, toon
from ..descriptor import descriptor_frames
from ..pipeline import handlers
from ..passes_io import images
from ..nodes import node_builder
from . import relief_maps

RELIEF_GROUP = "Expressive Relief Map"
SCALE_INPUT = "Curvature Scale"


class PickError(ValueError):
    """Picking cannot be done: the message says why and what to do."""


# --------------------------------------------------------------------------
# The relief-map group of a material

def _reads_group(tree, name, seen=None):
    """Whether node tree ``tree`` is our group ``name`` or nests it (at any depth)."""
    if tree is None:
        return False
    if tree.get(node_builder.NAME_KEY) == name:
        return True
    seen = set() if seen is None else seen
    if tree.name in seen:
        return False
    seen.add(tree.name)
    return any(n.bl_idname == 'ShaderNodeGroup' and _reads_group(n.node_tree, name, seen)
               for n in tree.nodes)


def _nested_group(tree, name):
    """Our group ``name`` inside ``tree`` (``tree`` itself if it is that group)."""
    if tree.get(node_builder.NAME_KEY) == name:
        return tree
    for n in tree.nodes:
        if n.bl_idname == 'ShaderNodeGroup' and _reads_group(n.node_tree, name):
            return _nested_group(n.node_tree, name)
    return None


def relief_node(material):
    """``(group node, relief-map tree)`` of the first group node in ``material`` that is
    (or nests) the Expressive Relief Map group (a Relief Map, Pencil, X-Toon or Minimal
    style), or ``(None, None)``."""
    if material is None or material.node_tree is None:
        return None, None
    for node in material.node_tree.nodes:
        if node.bl_idname == 'ShaderNodeGroup' and _reads_group(node.node_tree, RELIEF_GROUP):
            return node, _nested_group(node.node_tree, RELIEF_GROUP)
    return None, None


def active_relief_node(obj):
    """:func:`relief_node` of ``obj``'s active material (``(None, None)`` without one)."""
    mat = getattr(obj, "active_material", None) if obj is not None else None
    return relief_node(mat)


def group_image(tree):
    """The image the relief-map tree reads (its first texture node), or None."""
    if tree is None:
        return None
    node = tree.nodes.get(relief_maps.TEXTURE_NODES[0])
    return node.image if node is not None else None


def default_curvature_scale(node):
    """alpha of the group node ``node``'s Curvature Scale input (unlinked value), else
    the default of the Relief Map definition."""
    sock = node.inputs.get(SCALE_INPUT) if node is not None else None
    if sock is not None:
        return float(sock.default_value)
    defn = node_builder.load_definitions()[RELIEF_GROUP]
    return float(next(i["default"] for i in defn["inputs"] if i["name"] == SCALE_INPUT))


def reads_object_space(node):
    """Whether the group node reads object-space curvature (its Object Space input)."""
    sock = node.inputs.get("Object Space") if node is not None else None
    return sock is not None and (sock.is_linked or sock.default_value > 0.5)


# --------------------------------------------------------------------------
# Which image may be edited

def is_relief_preset(img):
    """Whether ``img`` is one of our relief-map preset images."""
    return bool(img.get(images.OWNER_KEY)) and img.get(relief_maps.PRESET_KEY) in toon.RELIEF_PRESETS


def check_editable(img, relief_tree):
    """Raise :class:`PickError` unless ``img`` may be edited (see the module doc):
    one of our relief-map presets, or the image ``relief_tree`` reads."""
    if is_relief_preset(img):
        return
    if relief_tree is not None and any(
            relief_tree.nodes[n].image == img for n in relief_maps.TEXTURE_NODES):
        return
    if img.get(images.OWNER_KEY):
        raise PickError("%r is not a relief map (it is the add-on's %r image): choose an "
                        "'Expressive Relief Map ...' image" % (img.name, img.get(images.OWNER_KEY)))
    raise PickError("%r is your image and the Expressive Relief Map group does not read it: it "
                    "is left alone. Make the group read it first (set it on the group's image "
                    "nodes), or pick into an 'Expressive Relief Map ...' preset" % img.name)


def resolve_image(name, obj):
    """``(image, group node, relief tree)`` that picking edits for image ``name`` (empty:
    the image the active material's relief-map group reads, else our default preset,
    made if missing), checked by :func:`check_editable`."""
    node, tree = active_relief_node(obj)
    if tree is None:
        tree = node_builder.find_group(RELIEF_GROUP)
    if name:
        img = bpy.data.images.get(name)
        if img is None:
            raise PickError("no image named %r" % name)
    else:
        img = group_image(tree) if node is not None else None
        if img is None:
            img = relief_maps.relief_map_image()
    check_editable(img, tree)
    return img, node, tree


# --------------------------------------------------------------------------
# The descriptor at a pixel

def curvatures_at(pixel_x, pixel_y):
    """``(k1, k2)`` of the descriptor at pixel (pixel_x, pixel_y) of the ``Expressive
    Curvature`` image (origin bottom-left). PickError when there is no descriptor,
    the pixel is outside it, or it is background or invalid (``Expressive
    Singularities`` alpha)."""
    curv = images.find_own_image(descriptor_frames.IMAGE_NAMES["curvature"])
    sing = images.find_own_image(descriptor_frames.IMAGE_NAMES["singular"])
    if curv is None or sing is None or not curv.size[0] or not curv.size[1]:
        raise PickError("No descriptor image %r: run Compute Descriptor first"
                        % descriptor_frames.IMAGE_NAMES["curvature" if curv is None else "singular"])
    w, h = curv.size
    if not (0 <= pixel_x < w and 0 <= pixel_y < h):
        raise PickError("pixel (%d, %d) is outside the descriptor image (%d x %d)"
                        % (pixel_x, pixel_y, w, h))
    row = h - 1 - pixel_y                        # image_to_array is top-down
    k = images.image_to_array(curv)[row, pixel_x]
    valid = images.image_to_array(sing, (h, w), channel=3)[row, pixel_x]
    k1, k2 = float(k[0]), float(k[1])
    if not valid > 0.5 or not (np.isfinite(k1) and np.isfinite(k2)):
        raise PickError("pixel (%d, %d) is background or has no valid curvature: pick a pixel "
                        "on an object" % (pixel_x, pixel_y))
    return k1, k2


# --------------------------------------------------------------------------
# Editing

def write_map(img, relief_map):
    """Write the (H, W) map into ``img``'s R, G and B (alpha kept) and re-pack a packed
    image: the packed copy is what a save keeps, and what undo restores."""
    rgba = images.image_to_array(img)
    rgba[:, :, 0] = rgba[:, :, 1] = rgba[:, :, 2] = relief_map
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1]).ravel())
    img.update()
    if img.packed_file is not None:
        img.pack()


def edit_map(img, x, y, *, radius=0.15, amount=1.0, symmetric=True):
    """Apply :func:`core.relief_paint.raise_shape` at (x, y) to ``img``'s red channel, in
    place (:func:`write_map`), and mark our presets modified. Returns the (H, W) map
    before and after."""
    before = images.image_to_array(img, channel=0)
    after = relief_paint.raise_shape(before, x, y, radius=radius, amount=amount,
                                     symmetric=symmetric)
    write_map(img, after)
    relief_maps.mark_modified(img)
    _EDITED.add(img.name)
    return before, after


#: Names of the images picks edited in this session (see :func:`_resync_after_undo`).
_EDITED = set()


@bpy.app.handlers.persistent
def _resync_after_undo(*_args):
    """After undo / redo, re-read the packed images a pick edited from their packed data.

    Undo restores an image's packed data, but Blender keeps the pixels it shows
    when the image is in use (read by a material of the scene, measured on 4.5
    and 5.2): without this the picture would keep the undone pick while a save
    would drop it. Images with unsaved changes (painted since) are left alone.
    """
    for name in list(_EDITED):
        img = bpy.data.images.get(name)
        if img is None or img.packed_file is None or img.is_dirty:
            continue
        try:
            img.reload()
        except RuntimeError:
            pass


def restore_if_stale(image_name, before, after):
    """Put ``before`` back into the image ``image_name`` if it still holds ``after``.

    Undo restores a packed image (its packed data is file data) but not the pixels
    of an unpacked one (Blender keeps image buffers across undo): before the
    Adjust Last Operation panel runs a pick again, this takes back the previous
    run's edit where undo did not. Returns whether it did."""
    img = bpy.data.images.get(image_name)
    if img is None or not img.size[0]:
        return False
    current = images.image_to_array(img, channel=0)
    if current.shape != after.shape or not np.array_equal(current, after):
        return False
    write_map(img, before)
    return True


def pick(pixel_x, pixel_y, *, image="", obj=None, alpha=None, radius=0.15, amount=1.0,
         lower=False):
    """Raise (``lower``: lower) the relief map at the shape of pixel (pixel_x, pixel_y).

    ``image``: the map to edit by name ('' chooses as :func:`resolve_image`);
    ``obj``: whose active material's group decides the default image and
    ``alpha`` (None: that node's Curvature Scale). Returns a dict with the
    image, alpha, the curvatures, the shape point (x, y), the maps before and
    after, and ``object_space`` (the group reads object-space curvature, so
    the descriptor's shape point may not be the one it shows).
    """
    k1, k2 = curvatures_at(int(pixel_x), int(pixel_y))
    img, node, _tree = resolve_image(image, obj)
    if alpha is None:
        alpha = default_curvature_scale(node)
    x, y = relief_paint.shape_at(k1, k2, alpha)
    before, after = edit_map(img, x, y, radius=radius, amount=-amount if lower else amount)
    return {"image": img, "alpha": float(alpha), "k1": k1, "k2": k2, "x": x, "y": y,
            "before": before, "after": after, "object_space": reads_object_space(node)}


# --------------------------------------------------------------------------
# From the mouse to a pixel

def uv_to_pixel(u, v, width, height):
    """Pixel (column, row from the bottom) of normalised image coordinates (u, v)
    in [0, 1]^2 (origin bottom-left), or None outside the image."""
    if not (0.0 <= u < 1.0 and 0.0 <= v < 1.0):
        return None
    return min(int(u * width), width - 1), min(int(v * height), height - 1)


def image_editor_uv(region, mouse_region_x, mouse_region_y):
    """(u, v) of the Image Editor's image under a point of its main region: View2D view
    coordinates, in which the image spans [0, 1]^2."""
    u, v = region.view2d.region_to_view(mouse_region_x, mouse_region_y)
    return float(u), float(v)


def camera_view_uv(region, rv3d, scene, mouse_region_x, mouse_region_y):
    """(u, v) in the scene camera's frame of a point of a 3D viewport region that looks
    through the camera (camera view), or None when it does not (or the scene has no
    camera)."""
    from bpy_extras import view3d_utils
    cam = scene.camera
    if cam is None or rv3d is None or getattr(rv3d, "view_perspective", 'CAMERA') != 'CAMERA':
        return None
    corners = [cam.matrix_world @ c for c in cam.data.view_frame(scene=scene)]
    pts = [view3d_utils.location_3d_to_region_2d(region, rv3d, c) for c in corners]
    if any(p is None for p in pts):
        return None
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    if x1 - x0 <= 0 or y1 - y0 <= 0:
        return None
    return (mouse_region_x - x0) / (x1 - x0), (mouse_region_y - y0) / (y1 - y0)


def descriptor_size():
    """(width, height) of the ``Expressive Curvature`` image, or None without one."""
    curv = images.find_own_image(descriptor_frames.IMAGE_NAMES["curvature"])
    if curv is None or not curv.size[0]:
        return None
    return tuple(curv.size)


HANDLERS = (("undo_post", _resync_after_undo), ("redo_post", _resync_after_undo))


def register():
    handlers.install(HANDLERS)


def unregister():
    handlers.remove(HANDLERS)
