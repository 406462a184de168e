"""Fixtures for tests that drive Blender through the bpy module."""

import math

import pytest

bpy = pytest.importorskip("bpy")

import expressive_addon  # noqa: E402
from expressive_addon.blender import compat
from bpy_scenes import reset, add_camera, add_sphere, add_light  # noqa: E402


@pytest.fixture
def sphere_scene():
    """A unit sphere at the origin, a sun, and a camera 5 units away on +Z."""
    def make(projection='ORTHO', engine='CYCLES', size=(64, 48), rotated=False):
        scene = reset()
        if rotated:
            # Camera on +X looking at the origin: camera space is not world space.
            add_camera(scene, projection, location=(5, 0, 0), rotation=(math.pi / 2, 0, math.pi / 2))
        else:
            add_camera(scene, projection)
        add_sphere(scene)
        add_light(scene)
        scene.render.engine = compat.normalise_engine(engine)
        scene.render.resolution_x, scene.render.resolution_y = size
        scene.render.resolution_percentage = 100
        return scene
    return make


@pytest.fixture
def registered():
    """The add-on registered as Blender registers it, for the length of the test."""
    expressive_addon.register()
    yield
    expressive_addon.unregister()
