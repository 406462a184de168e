"""The node groups as an Asset Browser library (blender.asset_library, Create Asset Library)."""

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender.shading import asset_library, relief_maps
from expressive_addon.blender import compat
from expressive_addon.blender.passes_io import images
from expressive_addon.blender.nodes import node_builder

from bpy_scenes import reset  # noqa: E402


@pytest.fixture
def library_dir(tmp_path):
    """A folder for a library; any Preferences entry for it is removed afterwards."""
    folder = tmp_path / "Expressive Library"
    yield folder
    while asset_library.unregister_library(str(folder)):
        pass


def _entries(folder):
    return [lib for lib in bpy.context.preferences.filepaths.asset_libraries
            if lib.path and os.path.realpath(bpy.path.abspath(lib.path)) == os.path.realpath(folder)]


def test_library_holds_every_group_as_an_asset(library_dir):
    reset()
    # A descriptor image (generated, per frame) that the groups read: not carried.
    images.set_image("Expressive Curvature", np.zeros((4, 6, 4), np.float32))
    path = str(library_dir / asset_library.FILE_NAME)
    names = asset_library.write_library(path)
    defs = node_builder.load_definitions()
    assert sorted(names) == sorted(defs) and os.path.isfile(path)
    with bpy.data.libraries.load(path, assets_only=True) as (src, _dst):
        assets = sorted(src.node_groups)
    assert assets == sorted(defs)
    with bpy.data.libraries.load(path) as (src, _dst):
        carried = set(src.images)
    assert relief_maps.relief_image_name(relief_maps.DEFAULT_RELIEF) in carried
    assert "Expressive Curvature" not in carried
    # The current file is as it was: no asset marks, the descriptor image still bound.
    assert all(node_builder.find_group(n).asset_data is None for n in defs)
    desc = node_builder.find_group("Expressive Descriptor")
    assert any(getattr(n, "image", None) is not None and n.image.name == "Expressive Curvature"
               for n in desc.nodes)

    # Appended into a fresh file: metadata, nested groups and packed preset images come along.
    reset()
    with bpy.data.libraries.load(path) as (_src, dst):
        dst.node_groups = ["Expressive Pencil"]
    pencil = bpy.data.node_groups["Expressive Pencil"]
    ad = pencil.asset_data
    assert ad is not None and ad.description == defs["Expressive Pencil"]["description"]
    tags = [t.name for t in ad.tags]
    assert tags[:2] == ["Expressive", "Style"] and defs["Expressive Pencil"]["style"]["label"] in tags
    relief = node_builder.find_group("Expressive Relief Map")   # nested in Pencil
    assert relief is not None and relief.asset_data is not None
    nested = node_builder.find_group("Expressive Descriptor")     # nested in Relief Map
    assert [t.name for t in nested.asset_data.tags] == ["Expressive", "Building Block"]
    img = relief.nodes[relief_maps.TEXTURE_NODES[0]].image
    assert img is not None and img.packed_file is not None and img.get(images.OWNER_KEY)
    # The add-on recognises the appended groups as its own: nothing is rebuilt or duplicated.
    n = len(bpy.data.node_groups)
    assert node_builder.ensure_group("Expressive Pencil") == pencil
    assert len(bpy.data.node_groups) == n


def test_second_write_refuses_without_overwrite(library_dir):
    reset()
    path = library_dir / asset_library.FILE_NAME
    asset_library.write_library(str(path))
    data, mtime = path.read_bytes(), path.stat().st_mtime_ns
    with pytest.raises(FileExistsError, match="Overwrite"):
        asset_library.write_library(str(path))
    assert path.read_bytes() == data and path.stat().st_mtime_ns == mtime
    asset_library.write_library(str(path), overwrite=True)
    with bpy.data.libraries.load(str(path), assets_only=True) as (src, _dst):
        assert len(src.node_groups) == len(node_builder.load_definitions())
    with pytest.raises(ValueError, match="folder"):
        asset_library.write_library(str(library_dir))
    with pytest.raises(ValueError, match=r"\.blend"):
        asset_library.write_library(str(library_dir / "groups.txt"))


def test_register_library_adds_the_folder_once(library_dir):
    library_dir.mkdir()
    before = len(bpy.context.preferences.filepaths.asset_libraries)
    lib, added = asset_library.register_library(str(library_dir))
    assert added and lib.name.startswith(asset_library.LIBRARY_NAME)
    assert lib.import_method == compat.ASSET_LIBRARY_APPEND
    again, added = asset_library.register_library(str(library_dir / asset_library.FILE_NAME))
    assert not added and again.path == lib.path
    assert len(_entries(library_dir)) == 1
    assert len(bpy.context.preferences.filepaths.asset_libraries) == before + 1
    assert asset_library.unregister_library(str(library_dir))
    assert not _entries(library_dir)
    with pytest.raises(ValueError, match="not a folder"):
        asset_library.register_library(str(library_dir / "missing"))


def test_create_asset_library_operator(registered, library_dir):
    reset()
    assert bpy.ops.expressive.create_asset_library(directory=str(library_dir)) == {'FINISHED'}
    path = library_dir / asset_library.FILE_NAME
    assert path.is_file() and len(_entries(library_dir)) == 1
    data = path.read_bytes()
    with pytest.raises(RuntimeError, match="Overwrite"):
        bpy.ops.expressive.create_asset_library(directory=str(library_dir))
    assert path.read_bytes() == data
    assert bpy.ops.expressive.create_asset_library(directory=str(library_dir), overwrite=True) == \
        {'FINISHED'}
    assert len(_entries(library_dir)) == 1
    with pytest.raises(RuntimeError, match="Choose a folder"):
        bpy.ops.expressive.create_asset_library(directory="")
