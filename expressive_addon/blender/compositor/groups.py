"""Build parameters of the compositor groups, and the groups themselves.

A compositor graph cannot loop, so the diffusion steps, the profile's
samples and the line kind are fixed when a group is built; each parameter
set gets its own tree (see :func:`node_builder.ensure_group`). The numbers
come from the same core functions the Python path uses
(:func:`core.lines.cubic_fit_weights`, :func:`core.descriptor.rescaled_iterations`).
"""

import bpy

from ...core import lines as core_lines
from .. import compat
from ..nodes import node_builder

DESCRIPTOR = "Expressive Descriptor (Compositor)"
LINES = "Expressive Lines (Compositor)"
#: Line kinds the compositor draws (all of table 7.1).
KINDS = core_lines.KINDS
#: Brush weights the compositor draws (see core.line_gather.ink, pencil, and
#: core.brushes.profile_gathered for the airbrush).
MODES = ("ink", "pencil", "airbrush")
#: Where a line's colour comes from.
COLOURS = ("fixed", "render", "ramp")


def lines_supported():
    """The lines group needs bilinear displacement (Blender 5.x)."""
    return compat.IS_5


PYRAMID = "Expressive Pyramid Level (Compositor)"


def pyramid_supported():
    """The multiscale groups read their levels through Scale nodes with a
    bilinear, extended resampling that only 5.x's Scale node lets us choose;
    4.5 keeps the explicit diffusion (see docs/how-it-works.md)."""
    return compat.IS_5


def pyramid_params(the_plan):
    """Build parameters of the levels of :class:`core.multiscale.Plan`
    ``the_plan``, nested: each finer level holds its coarser ``child``. The
    numbers are the plan's (and so the NumPy path's, ``core.multiscale``)."""
    from ...core import multiscale
    child = None
    for r in range(the_plan.levels + 1):
        level = the_plan.levels - r
        p = {"remaining": r, "pre": the_plan.pre, "post": the_plan.post,
             "coarse_steps": the_plan.coarse_steps, "coarse_dt": float(the_plan.coarse_dt),
             "child": child,
             "level_out": "coarse.Gradient" if r == 0 else "post.Gradient",
             "post_steps": [float(the_plan.pre + j) for j in range(1, the_plan.post + 1)],
             "time_shift": -0.25 * (the_plan.pre + the_plan.post)}
        if r > 0:
            p["inv_span"], p["span_shift"] = multiscale.level_blend(the_plan, level)
        child = p
    return child


def descriptor_params(iterations, shape=None):
    """Build parameters of the descriptor group: the explicit step count on
    4.5, the multiscale plan of ``iterations`` steps on 5.x."""
    if float(iterations) < 0:
        raise ValueError("iterations must be >= 0; got %r" % iterations)
    if not pyramid_supported():
        return {"mode": "explicit", "steps": int(round(float(iterations))), "sobel_compat": 1}
    from ...core import multiscale
    pl = multiscale.plan(float(iterations), shape=shape)
    return {"mode": "pyramid", "sobel_compat": 0 if compat.IS_5 else 1,
            "iterations": float(iterations), "iterations_or_one": max(float(iterations), 1e-6),
            "pyramid": pyramid_params(pl)}


def lines_params(kind, samples=4, steps=0, colour="fixed", mode="ink", shape=None, *,
                 min_length=8.0, size=3.0, noise=True):
    """Build parameters of one line layer's group: ``steps`` diffusion steps
    of its height field (run as the multiscale plan of ``core.multiscale``
    for a frame of ``shape`` (H, W); ridges and valleys take the
    descriptor's), and the gathers of ``core.line_gather`` for a layer of
    ``min_length`` px whose lines reach ``size`` px across (the brush, or a
    pencil's ``2 line_gather.pencil_reach``) at that frame size: the pointer-
    jumping levels that follow its lines and the ink's spreading passes.
    ``noise``: whether the group draws paper and interruptions (a layer
    without either, never animated, gets a group without the noise, which
    the compositor would otherwise evaluate per pixel)."""
    if mode not in MODES:
        raise ValueError("mode must be one of %s; got %r" % (", ".join(MODES), mode))
    if kind not in KINDS:
        raise ValueError("kind must be one of %s; got %r" % (", ".join(KINDS), kind))
    if colour not in COLOURS:
        raise ValueError("colour must be one of %s; got %r" % (", ".join(COLOURS), colour))
    k = int(samples)
    P = core_lines.cubic_fit_weights(k)
    from ...core import multiscale
    from ...core import line_gather
    steps = int(steps) if kind not in ("ridge", "valley") else 0
    shape = None if shape is None else [int(shape[0]), int(shape[1])]
    levels = line_gather.chain_levels(min_length)
    return {
        "kind": kind, "colour": colour, "mode": mode, "samples": k, "samples_plus_one": float(k + 1),
        "samples_plus_eps": float(k) + 1e-6, "taps": 2 * k + 1,
        "tap_u": [float(u) for u in range(-k, k + 1)],
        "tap_a": [float(v) for v in P[0]], "tap_b": [float(v) for v in P[1]],
        "tap_c": [float(v) for v in P[2]], "tap_d": [float(v) for v in P[3]],
        "steps": steps, "iterations": float(steps), "iterations_or_one": float(max(steps, 1e-6)),
        "pyramid": pyramid_params(multiscale.plan(steps, shape=shape)), "shape": shape,
        "sobel_compat": 0 if compat.IS_5 else 1,
        "chain_levels": levels, "chain_reach": line_gather.chain_reach(levels),
        "spread_passes": line_gather.spread_passes(size),
        "noise": bool(noise),
    }


def ensure_descriptor_group(iterations, shape=None):
    return node_builder.ensure_group(DESCRIPTOR, params=descriptor_params(iterations, shape))


def lines_group(params):
    """The lines group built with ``params`` (:func:`lines_params`)."""
    if not lines_supported():
        raise RuntimeError("the compositor lines need Blender 5.x (4.5's compositor has no bilinear "
                           "displacement); on %s use the Python lines stage" % bpy.app.version_string)
    return node_builder.ensure_group(LINES, params=params)


def ensure_lines_group(kind, samples=4, steps=0, colour="fixed", mode="ink", shape=None, *,
                       min_length=8.0, size=3.0, noise=True):
    return lines_group(lines_params(kind, samples, steps, colour, mode, shape,
                                    min_length=min_length, size=size, noise=noise))
