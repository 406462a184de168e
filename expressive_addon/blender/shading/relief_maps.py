"""Preset images of the relief-map styles (thesis 5.1): relief maps and X-Toon textures.

Each preset of :mod:`core.toon` becomes a float, Non-Color Blender image
(``Expressive Relief Map Convex``, ``Expressive X-Toon Hard``, ...) that the
node groups ``Expressive Relief Map`` and ``Expressive X-Toon`` read, and that
the user may paint. Our images carry the ``images.OWNER_KEY`` mark of
:func:`images.set_image`: an image of the same name that the user made is
never touched (ours gets a ``.001`` name and the groups still find ours).

The images are packed into the .blend (float EXR, lossless) and have a fake
user, so presets survive a save whether or not a material uses them.
"""

import bpy

from ...core import toon
from ..passes_io import images
from ..nodes import node_builder

RELIEF_PREFIX = "Expressive Relief Map "
XTOON_PREFIX = "Expressive X-Toon "

#: Custom property on our images: which preset they were made from.
PRESET_KEY = "expressive_preset"

#: Custom property on our preset images that the user edited through the add-on
#: (Pick Shape): ``ensure_presets(reset=True)`` keeps them too. Delete the
#: property (or the image) to let a reset bring the preset back.
MODIFIED_KEY = "expressive_user_modified"

#: Groups that read one of these images. Each reads it through four image
#: nodes (Closest fetches blended bilinearly in nodes: EEVEE's Linear sampling
#: goes through mipmaps) and needs its size in the node ``SIZE_NODE``.
TEXTURE_GROUPS = ("Expressive Relief Map", "Expressive X-Toon")
TEXTURE_NODES = ("tex_00", "tex_10", "tex_01", "tex_11")
#: The compositor group and image node that read the same map as each material
#: texture group (the deferred styles): one choice of image serves both forms.
DEFERRED_TEXTURES = {"Expressive Relief Map": ("Expressive Relief Value (Compositor)", "relief"),
                     "Expressive X-Toon": ("Expressive X-Toon (Deferred)", "toon")}
SIZE_NODE = "size"

DEFAULT_RELIEF = "all_but_flat_and_saddle"
DEFAULT_XTOON = "hard"


def preset_label(preset):
    """``"all_but_flat_and_saddle"`` -> ``"All But Flat And Saddle"``."""
    return preset.replace("_", " ").title()


def relief_image_name(preset):
    if preset not in toon.RELIEF_PRESETS:
        raise ValueError("unknown relief preset %r; choose one of %s" % (preset, toon.RELIEF_PRESETS))
    return RELIEF_PREFIX + preset_label(preset)


def xtoon_image_name(preset):
    if preset not in toon.XTOON_PRESETS:
        raise ValueError("unknown X-Toon preset %r; choose one of %s" % (preset, toon.XTOON_PRESETS))
    return XTOON_PREFIX + preset_label(preset)


def _make(name, preset, array, reset):
    img = images.find_own_image(name)
    if img is not None and (not reset or img.get(MODIFIED_KEY)):
        return img            # keep it as it is: the user may have painted it
    img = images.set_image(name, array, float_buffer=True, non_color=True)
    img[PRESET_KEY] = preset
    img.use_half_precision = False   # EEVEE would otherwise sample a half-float copy
    img.use_fake_user = True
    img.pack()
    return img


def relief_map_image(preset=DEFAULT_RELIEF, reset=False):
    """Our image of relief-map ``preset``, made if missing (``reset``: remade from
    :func:`core.toon.relief_map_preset`, discarding paint, unless the image is
    marked :data:`MODIFIED_KEY`)."""
    return _make(relief_image_name(preset), preset, toon.relief_map_preset(preset), reset)


def xtoon_image(preset=DEFAULT_XTOON, reset=False):
    """Our RGBA image of X-Toon ``preset`` (:func:`core.toon.xtoon_preset`), as
    :func:`relief_map_image`."""
    return _make(xtoon_image_name(preset), preset, toon.xtoon_preset(preset), reset)


def ensure_presets(reset=False):
    """Make every preset image that is missing (``reset``: remake all but those
    marked :data:`MODIFIED_KEY`), then point our groups' image nodes at them.
    Returns ``{image name: image}``."""
    out = {}
    for p in toon.RELIEF_PRESETS:
        out[relief_image_name(p)] = relief_map_image(p, reset)
    for p in toon.XTOON_PRESETS:
        out[xtoon_image_name(p)] = xtoon_image(p, reset)
    node_builder.bind_images()
    sync_texture_sizes()
    return out


def _groups():
    for tree in bpy.data.node_groups:
        if tree.get(node_builder.NAME_KEY) in TEXTURE_GROUPS:
            yield tree


def sync_texture_sizes():
    """Give the size node of each of our texture groups the size of the image its
    first image node reads (nothing changes where it has none). Returns the
    groups changed."""
    changed = []
    for tree in _groups():
        img = tree.nodes[TEXTURE_NODES[0]].image
        size = tree.nodes[SIZE_NODE]
        if img is None or not img.size[0] or not img.size[1]:
            continue
        w, h = float(img.size[0]), float(img.size[1])
        if (size.inputs["X"].default_value, size.inputs["Y"].default_value) != (w, h):
            size.inputs["X"].default_value, size.inputs["Y"].default_value = w, h
            changed.append(tree)
    return changed


def use_image(group_name, image):
    """Make our group ``group_name`` (``Expressive Relief Map`` or ``Expressive
    X-Toon``) read ``image``: a preset or the user's own map, of any size.

    The choice is recorded on the nodes, so later image binding
    (``node_builder.bind_images``) keeps it. Returns the group.
    """
    if group_name not in TEXTURE_GROUPS:
        raise ValueError("%r reads no image; choose one of %s" % (group_name, TEXTURE_GROUPS))
    tree = node_builder.ensure_group(group_name)
    for name in TEXTURE_NODES:
        node = tree.nodes[name]
        node.image = image
        node[node_builder.IMAGE_KEY] = image.name
    sync_texture_sizes()
    sync_deferred_images()
    return tree


def sync_deferred_images():
    """Give the deferred styles' image nodes (:data:`DEFERRED_TEXTURES`) the image
    their material group reads, where both groups exist. Returns the nodes changed."""
    changed = []
    for group_name, (comp_name, node_name) in DEFERRED_TEXTURES.items():
        src = node_builder.find_group(group_name)
        img = src.nodes[TEXTURE_NODES[0]].image if src is not None else None
        if img is None:
            continue
        for tree in bpy.data.node_groups:
            node = tree.nodes.get(node_name) if tree.get(node_builder.NAME_KEY) == comp_name else None
            if node is not None and node.image != img:
                node.image = img
                node[node_builder.IMAGE_KEY] = img.name
                changed.append(node)
    return changed


def mark_modified(img):
    """Record that the user edited our preset image ``img`` (see :data:`MODIFIED_KEY`);
    images that are not ours are left unmarked. Returns whether it was marked."""
    if img.get(images.OWNER_KEY) and img.get(PRESET_KEY):
        img[MODIFIED_KEY] = True
        return True
    return False
