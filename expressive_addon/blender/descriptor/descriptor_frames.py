"""The descriptor of a rendered frame, as Blender images and EXR AOVs."""

import numpy as np

from ...core import aov, descriptor, importance
from . import descriptor_backend
from ..passes_io import images
from ..shading import materials
from ..nodes import node_builder


class DescriptorSettings:
    """Plain parameters of the descriptor, taken from ``scene.expressive`` or given directly."""

    def __init__(self, foreshortening=0.4, iterations=10, units='PIXEL', importance_mode='NONE',
                 importance_image=None, focus_distance=5.0, focus_falloff=2.0, backend='NUMPY',
                 scale=0.0, pixel_scale=1.0):
        self.backend = backend
        self.foreshortening = float(foreshortening)
        self.iterations = int(iterations)
        self.scale = float(scale)
        #: the frame's size relative to 100 % (resolution percentage / 100)
        self.pixel_scale = float(pixel_scale)
        self.units = units
        self.importance_mode = importance_mode
        self.importance_image = importance_image
        self.focus_distance = float(focus_distance)
        self.focus_falloff = float(focus_falloff)

    @classmethod
    def from_scene(cls, scene):
        st = scene.expressive
        return cls(st.foreshortening, st.iterations, st.units, st.importance_mode,
                   st.importance_image, st.focus_distance, st.focus_falloff, st.backend,
                   st.descriptor_scale, scene.render.resolution_percentage / 100.0)

    def iterations_for(self, height):
        """Diffusion steps on a frame ``height`` px high: from ``scale`` (a
        fraction of the frame height, so the look holds at any resolution)
        when it is > 0, else ``iterations``, which are steps at 100 %, for
        the frame's resolution percentage (:func:`descriptor.rescaled_iterations`)."""
        if self.scale > 0:
            return descriptor.iterations_for_scale(self.scale, int(height))
        return descriptor.rescaled_iterations(self.iterations, self.pixel_scale)

    def metadata(self):
        return {"descriptor": {
            "foreshortening": self.foreshortening, "iterations": self.iterations,
            "scale": self.scale, "units": self.units, "importance": self.importance_mode}}


def importance_map(passes, settings):
    """The (H, W) importance of ``settings`` for this frame, or None."""
    mode = settings.importance_mode
    if mode == 'NONE':
        return None
    if mode == 'DEPTH':
        return importance.from_depth(passes.depth, settings.focus_distance, settings.focus_falloff)
    if mode == 'IMAGE':
        img = settings.importance_image
        if img is None:
            raise ValueError("importance mode is Image but no importance image is chosen")
        return images.image_to_array(img, passes.shape, channel=0)
    raise ValueError("unknown importance mode %r" % (mode,))


def compute_with_report(passes, settings, backend=None):
    """``(descriptor, backend_used, message)`` for ``passes`` with ``settings``.

    ``backend`` overrides ``settings.backend`` ('AUTO', 'NUMPY' or 'GPU');
    the message says which backend ran and why (see :mod:`descriptor_backend`).
    """
    pixel_size = passes.pixel_size if settings.units == 'WORLD' else None
    return descriptor_backend.compute(
        passes.normal, passes.depth, backend=backend or settings.backend,
        foreshortening=settings.foreshortening, iterations=settings.iterations_for(passes.shape[0]),
        importance=importance_map(passes, settings), pixel_size=pixel_size)


def compute(passes, settings, backend=None):
    """The :class:`core.descriptor.Descriptor` of ``passes`` with ``settings``."""
    return compute_with_report(passes, settings, backend)[0]


def aov_layers(passes, settings, backend=None):
    """``(layers, metadata)`` of the descriptor, for :meth:`Passes.save`."""
    desc, used, _msg = compute_with_report(passes, settings, backend)
    return aov_layers_of(desc, settings, used)


def aov_layers_of(desc, settings, backend_used):
    """``(layers, metadata)`` of a descriptor already computed with ``settings``."""
    meta = settings.metadata()
    meta["descriptor"]["backend"] = backend_used
    return aov.descriptor_layers(desc), meta


#: Blender images filled by :func:`store_images`: name -> (fields, colour data?)
IMAGE_NAMES = {
    "curvature": "Expressive Curvature",      # R k1, G k2, B mean, A gaussian
    "directions": "Expressive Directions",    # R,G dir1 (x, y-up); B,A dir2
    "singular": "Expressive Singularities",   # R silhouette, G crease, B conductance, A valid
    "view": "Expressive Descriptor View",     # thesis fig 4.7 colours (sRGB)
}


#: Custom property on the descriptor images: who wrote them ('camera' or 'viewport').
SOURCE_KEY = "expressive_source"


def store_images(desc):
    """Fill the float, non-colour images of the descriptor and its coloured view.

    Returns ``{key: bpy.types.Image}``. Images of the same name made by the
    user (not by this add-on) are never overwritten: a new name is used.
    """
    planes = {
        "curvature": np.dstack([desc.k1, desc.k2, desc.mean, desc.gaussian]),
        "directions": np.dstack([desc.dir1, desc.dir2]),
        "singular": np.dstack([desc.silhouette, desc.crease, desc.conductance,
                               desc.valid.astype(np.float32)]),
    }
    out = {key: images.set_image(IMAGE_NAMES[key], arr, float_buffer=True, non_color=True)
           for key, arr in planes.items()}
    view = descriptor.visualise(desc)
    out["view"] = images.set_image(IMAGE_NAMES["view"], view, float_buffer=False, non_color=False)
    for img in out.values():
        img[SOURCE_KEY] = "camera"      # the viewport's own writes say 'viewport' (viewport.py)
    missing = node_builder.bind_images()
    materials.refresh_notes(missing)
    return out
