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
#: Brush weights the compositor draws (see core.brushes.profile_ink, profile_gathered).
MODES = ("ink", "pencil", "airbrush")
#: Where a line's colour comes from.
COLOURS = ("fixed", "render", "ramp")


def lines_supported():
    """The lines group needs bilinear displacement (Blender 5.x)."""
    return compat.IS_5


def descriptor_params(steps):
    steps = int(steps)
    if steps < 0:
        raise ValueError("steps must be >= 0; got %r" % steps)
    return {"steps": steps}


def lines_params(kind, samples=4, steps=0, colour="fixed", mode="ink"):
    """Build parameters of one line layer's group."""
    if mode not in MODES:
        raise ValueError("mode must be one of %s; got %r" % (", ".join(MODES), mode))
    if kind not in KINDS:
        raise ValueError("kind must be one of %s; got %r" % (", ".join(KINDS), kind))
    if colour not in COLOURS:
        raise ValueError("colour must be one of %s; got %r" % (", ".join(COLOURS), colour))
    k = int(samples)
    P = core_lines.cubic_fit_weights(k)
    steps = int(steps) if kind not in ("ridge", "valley") else 0
    return {
        "kind": kind, "colour": colour, "mode": mode, "samples": k, "samples_plus_one": float(k + 1),
        "samples_plus_eps": float(k) + 1e-6, "taps": 2 * k + 1,
        "tap_u": [float(u) for u in range(-k, k + 1)],
        "tap_a": [float(v) for v in P[0]], "tap_b": [float(v) for v in P[1]],
        "tap_c": [float(v) for v in P[2]], "tap_d": [float(v) for v in P[3]],
        "steps": steps, "steps_or_one": float(max(steps, 1)), "steps_plus_one": float(steps + 1),
    }


def ensure_descriptor_group(steps):
    return node_builder.ensure_group(DESCRIPTOR, params=descriptor_params(steps))


def ensure_lines_group(kind, samples=4, steps=0, colour="fixed", mode="ink"):
    if not lines_supported():
        raise RuntimeError("the compositor lines need Blender 5.x (4.5's compositor has no bilinear "
                           "displacement); on %s use the Python lines stage" % bpy.app.version_string)
    return node_builder.ensure_group(LINES, params=lines_params(kind, samples, steps, colour, mode))
