"""Choose where the curvature descriptor is computed: NumPy or the GPU module.

:func:`compute` takes the arguments of :func:`core.descriptor.compute` plus
``backend``:

- ``'NUMPY'``: the NumPy reference, always.
- ``'GPU'``: :mod:`.gpu_descriptor` when a GPU context exists here; otherwise
  (or if the GPU run fails) NumPy, with a message that says why.
- ``'AUTO'``: the GPU on a hardware GPU; NumPy on a software rasteriser
  (Mesa llvmpipe and the like, slower than NumPy) or when no GPU context
  exists. The message names the choice and its reason.

It never falls back silently: the message is always returned, and it is not
empty whenever the backend used differs from the one asked for.
"""

from __future__ import annotations

from ...core import descriptor as np_descriptor

BACKENDS = ("AUTO", "NUMPY", "GPU")

__all__ = ["BACKENDS", "compute"]


def compute(normal, depth, backend="AUTO", **kw):
    """``(Descriptor, backend_used, message)``; backend_used is 'NUMPY' or 'GPU'.

    ``kw``: the keyword arguments of :func:`core.descriptor.compute`
    (``workers`` only reaches the NumPy path). Bad arguments raise ValueError
    whatever the backend.
    """
    key = str(backend).upper()
    if key not in BACKENDS:
        raise ValueError("backend must be one of %s; got %r" % (", ".join(BACKENDS), backend))
    if key == "NUMPY":
        return np_descriptor.compute(normal, depth, **kw), "NUMPY", "NumPy (as asked)"

    from . import gpu_descriptor

    ok, reason = gpu_descriptor.available()
    if not ok:
        msg = "%s; computed with NumPy instead" % reason
        return np_descriptor.compute(normal, depth, **kw), "NUMPY", msg
    if key == "AUTO" and gpu_descriptor.is_software_renderer():
        msg = ("AUTO chose NumPy: the GPU is a software rasteriser (%s), slower than NumPy; "
               "ask for backend 'GPU' to use it anyway" % reason)
        return np_descriptor.compute(normal, depth, **kw), "NUMPY", msg
    try:
        desc = gpu_descriptor.compute(normal, depth, **kw)
    except ValueError:
        raise
    except Exception as exc:  # a GPU failure: report it and use NumPy
        msg = ("GPU descriptor failed (%s: %s); computed with NumPy instead"
               % (type(exc).__name__, exc))
        return np_descriptor.compute(normal, depth, **kw), "NUMPY", msg
    return desc, "GPU", "GPU (%s)" % reason
