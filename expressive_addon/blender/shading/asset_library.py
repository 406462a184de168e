"""The add-on's node groups as an Asset Browser library.

:func:`write_library` builds every group of ``node_groups/*.json`` in the
current file (``node_builder.ensure_all``), marks each as an asset (the
definition's description, tags, a preview where Blender can make one) and
writes them, with what they use (nested groups, the packed preset images,
the OSL texts), into one .blend file. :func:`register_library` lists that
file's folder among the Asset Browser's libraries in the Preferences.

The current file is left as it was, but for the groups and preset images
that ``ensure_all`` and the presets make anyway: the asset marks added for the
write are cleared again, and image nodes that read per-frame data
(descriptor images: generated, not packed, whose pixels a library could not
keep) are written empty and rebound afterwards; Compute Descriptor or Add
Material binds them in the file the groups are appended to
(``node_builder.bind_images``).

The library is imported by appending ("Append (Reuse Data)" on 4.5,
"Append" on 5.x: ``compat.ASSET_LIBRARY_APPEND``): appended groups are local
copies that the add-on can still upgrade in place (a linked group could not
be rebuilt). The file holds OSL sources prepared for the Blender
line that wrote it (``compat.osl_prelude``); build it with the Blender that
uses it (``tools/build_asset_library.py``).
"""

import os

import bpy

from .. import compat
from . import materials
from ..nodes import node_builder

LIBRARY_NAME = "Expressive Rendering"
FILE_NAME = "expressive_node_groups.blend"
AUTHOR = "Expressive Rendering add-on"
#: How the Asset Browser imports from our library: local copies (see compat).
IMPORT_METHOD = compat.ASSET_LIBRARY_APPEND


def asset_tags(defn):
    """Tags of the asset of definition ``defn``: "Expressive", then "Style" and the
    style's label for the styles of Add Material, "Building Block" otherwise."""
    st = defn.get("style")
    tags = ["Expressive"]
    tags += ["Style", st["label"]] if st else ["Building Block"]
    return tags


def _mark(tree, defn):
    """Mark ``tree`` as an asset with the metadata of ``defn``; True if it was not one."""
    added = tree.asset_data is None
    if added:
        tree.asset_mark()
    ad = tree.asset_data
    ad.description = defn.get("description", "")
    ad.author = AUTHOR
    for tag in asset_tags(defn):
        ad.tags.new(tag, skip_if_exists=True)
    try:
        tree.asset_generate_preview()   # node groups may get none, and headless none renders
    except (RuntimeError, AttributeError, TypeError):
        pass
    return added


def _frame_data_nodes(trees):
    """``[(node, image)]`` of image nodes in ``trees`` that read generated, unpacked images."""
    out = []
    for tree in trees:
        for node in tree.nodes:
            img = getattr(node, "image", None)
            if img is not None and img.packed_file is None and img.source == 'GENERATED':
                out.append((node, img))
    return out


def write_library(path, overwrite=False):
    """Write every Expressive node group, marked as an asset, into the .blend ``path``.

    An existing file is kept unless ``overwrite`` (FileExistsError). The folder is
    made if missing. Returns the sorted names of the groups written.
    """
    path = os.path.abspath(bpy.path.abspath(str(path)))
    if os.path.isdir(path):
        raise ValueError("%s is a folder: give the path of a .blend file" % path)
    if not path.lower().endswith(".blend"):
        raise ValueError("%s: an asset library file must end in .blend" % path)
    if os.path.exists(path) and not overwrite:
        raise FileExistsError("%s exists: enable Overwrite to replace it" % path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    materials.ensure_default_images()  # the groups' default images go into the file with them
    defs = node_builder.load_definitions()
    groups = node_builder.ensure_all()
    marked, emptied = [], []
    try:
        for tree in groups:
            if _mark(tree, defs[tree[node_builder.NAME_KEY]]):
                marked.append(tree)
        emptied = _frame_data_nodes(groups)
        for node, _img in emptied:
            node.image = None
        bpy.data.libraries.write(path, set(groups), fake_user=True)
    finally:
        for node, img in emptied:
            node.image = img
        for tree in marked:
            tree.asset_clear()
    return sorted(t.name for t in groups)


def _same_dir(a, b):
    return os.path.normcase(os.path.realpath(a)) == os.path.normcase(os.path.realpath(b))


def find_library(path):
    """The Preferences' asset library whose folder is ``path`` (a folder or a file in
    it), or None."""
    folder = _folder(path)
    for lib in bpy.context.preferences.filepaths.asset_libraries:
        if lib.path and _same_dir(bpy.path.abspath(lib.path), folder):
            return lib
    return None


def _folder(path):
    path = os.path.abspath(bpy.path.abspath(str(path)))
    return os.path.dirname(path) if path.lower().endswith(".blend") else path


def register_library(path, name=LIBRARY_NAME):
    """List the folder ``path`` (or the folder of the .blend ``path``) as an asset
    library of the Preferences, unless one already has that folder.

    This changes the user's preferences (saved with them, e.g. on exit with
    Auto-Save Preferences): call it only from an explicit user action.
    Returns ``(library, added)``.
    """
    lib = find_library(path)
    if lib is not None:
        return lib, False
    folder = _folder(path)
    if not os.path.isdir(folder):
        raise ValueError("%s is not a folder" % folder)
    lib = bpy.context.preferences.filepaths.asset_libraries.new(name=name, directory=folder)
    lib.import_method = IMPORT_METHOD
    return lib, True


def unregister_library(path):
    """Remove the asset library whose folder is ``path`` from the Preferences.
    Returns whether one was removed."""
    lib = find_library(path)
    if lib is None:
        return False
    bpy.context.preferences.filepaths.asset_libraries.remove(lib)
    return True
