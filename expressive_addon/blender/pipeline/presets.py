"""Presets in Blender: the shipped looks and the user's own, through Blender's preset menus.

Shipped presets live in ``expressive_addon/presets/*.json``; presets the
user saves go to ``<user scripts>/presets/expressive_rendering/``. Both are
listed by a preset menu (``Menu.path_menu``, as Blender's own presets are),
but the files are JSON checked by :mod:`core.presets`, never Python to run.
Applying a preset sets the scene's Expressive settings, replaces the line
layers, and gives the chosen meshes the preset's style as *copies* of their
materials (Restore Original Materials undoes it).

A style with a deferred (compositor) form on this Blender
(:data:`DEFERRED_FORMS`) is applied in that form instead where the scene
renders through Expressive Compositing (form ``'AUTO'``), or always (form
``'DEFERRED'``: the compositing is set up if it is not, which adds our nodes
and touches none of the user's): the scene's Deferred Style is set, and no
material is copied.
"""

import os

import bpy

from ...core import presets as core_presets
from ..compositor import setup as compositing
from ..shading import materials

#: Material style -> (its deferred style, the scene settings that make it that style).
DEFERRED_FORMS = {
    'RADIANCE_SCALING': ('RADIANCE_SCALING', {}),
    'XTOON': ('XTOON', {}),
    'MEAN_CURVATURE_CARTOON': ('MEAN_CURVATURE_CARTOON', {}),
    'MINIMAL': ('MINIMAL', {}),
    'RELIEF_MAP': ('RELIEF_MAP', {"deferred_base_colour": (0.0, 0.0, 0.0),
                                  "deferred_detail_colour": (1.0, 1.0, 1.0)}),
    'PENCIL': ('RELIEF_MAP', {"deferred_base_colour": (1.0, 1.0, 1.0),
                              "deferred_detail_colour": (0.0, 0.0, 0.0)}),
}
FORMS = ('AUTO', 'DEFERRED', 'MATERIAL')


def deferred_form(style):
    """``(deferred style, settings)`` of material ``style`` where its deferred form
    runs on this Blender, else None."""
    form = DEFERRED_FORMS.get(style)
    return form if form is not None and compositing.deferred_supported(form[0]) else None


def uses_deferred(scene, preset, form='AUTO'):
    """Whether :func:`apply` gives ``scene`` the deferred form of ``preset``'s style."""
    if form not in FORMS:
        raise ValueError("form must be one of %s; got %r" % (", ".join(FORMS), form))
    if preset.style is None or form == 'MATERIAL' or deferred_form(preset.style) is None:
        return False
    return form == 'DEFERRED' or compositing.is_set_up(scene)


def adopt_styles(scene):
    """Move the screen-space material styles of ``scene``'s meshes (a preset
    applied before Set Up Expressive Compositing, or Add Expressive Material)
    to the scene's deferred style, so that the frame Blender writes shows the
    same look whichever order the user took (issue 19).

    A style with a deferred form on this Blender becomes the scene's Deferred
    Style (with its settings, and the material's own values of the inputs both
    forms have where they differ from the style group's defaults, as
    :func:`apply` sets a preset's ``style_inputs``) when the scene has none
    yet, or when it is already that style; the object's original materials
    are then put back (as Restore Original Materials does). A second,
    different style, and styles without a deferred form (Light Warping, the
    Phong and lit-sphere radiance scaling), are left as they are;
    :func:`left_styles` says why. Returns ``[(object name, style id)]``
    moved."""
    st = scene.expressive
    chosen = None if st.deferred_style == 'NONE' else st.deferred_style
    chosen_style = None
    moved, restore = [], []
    for obj, mat, style, node in materials.screen_space_styles(scene):
        form = deferred_form(style)
        if form is None:
            continue
        key, settings = form
        if chosen is None:
            chosen, chosen_style = key, style
            st.deferred_style = key
            for prop, value in settings.items():
                setattr(st, prop, value)
            for prop in compositing.DEFERRED_SETTINGS.get(key, ()):
                name = compositing.DEFERRED_INPUTS[prop]
                sock = node.inputs.get(name) if node else None
                if sock is None or sock.is_linked or prop in settings:
                    continue
                value = sock.default_value
                if _is_group_default(node, name, value):
                    continue            # as apply() does: only the values a preset or user set
                current = getattr(st, prop)
                if hasattr(current, "__len__"):
                    setattr(st, prop, tuple(value)[:len(current)])
                else:
                    setattr(st, prop, type(current)(value))
        elif key != chosen or (chosen_style is not None and style != chosen_style):
            continue
        moved.append((obj.name, style))
        if obj not in restore:
            restore.append(obj)
    for obj in restore:
        materials.restore(obj)
    return moved


def _is_group_default(node, name, value):
    item = next((i for i in node.node_tree.interface.items_tree
                 if getattr(i, "item_type", None) == 'SOCKET' and i.in_out == 'INPUT'
                 and i.name == name), None)
    if item is None or not hasattr(item, "default_value"):
        return False
    a = tuple(value) if hasattr(value, "__len__") else (value,)
    b = tuple(item.default_value) if hasattr(item.default_value, "__len__") else (item.default_value,)
    return len(a) == len(b) and all(abs(float(x) - float(y)) < 1e-6 for x, y in zip(a, b))


def left_styles(scene):
    """``[(object name, style label, why)]``: the screen-space material styles
    that Blender's own render shows without their descriptor (see
    :func:`adopt_styles`), each with a sentence on what the written frame
    shows and how to get the full look."""
    st = scene.expressive
    out = []
    for obj, _mat, style, _node in materials.screen_space_styles(scene):
        label = materials.style_label(style)
        form = deferred_form(style)
        if form is None:
            why = ("it has no compositor form on this Blender, so the frame Blender writes "
                   "(F12, blender -b, a farm) shows it with flat or missing curvature (dark "
                   "areas). For its full look render with the Python stage: Render Lines "
                   "(Expressive > Lines) or 'python -m expressive_addon render FILE'; or choose a "
                   "style that has a deferred form (%s)"
                   % ", ".join(sorted({materials.style_label(k) for k in DEFERRED_FORMS
                                       if deferred_form(k) is not None})))
        else:
            why = ("the frame has one deferred style (%s), so its %s material reads descriptor "
                   "images that Blender's own render does not fill (dark areas). Restore Original "
                   "Materials on it to give it the scene's deferred style"
                   % (compositing.deferred_label(st.deferred_style)
                      if st.deferred_style != 'NONE' else "none", label))
        out.append((obj.name, label, why))
    return out


SHIPPED_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                           "presets")
USER_SUBDIR = os.path.join("presets", "expressive_rendering")


def user_dir(create=False):
    return bpy.utils.user_resource('SCRIPTS', path=USER_SUBDIR, create=create)


def search_dirs():
    dirs = [SHIPPED_DIR]
    u = user_dir()
    if u and os.path.isdir(u):
        dirs.append(u)
    return dirs


def style_ids():
    return {sid for sid, _g, _st in materials.styles()}


def load(path):
    return core_presets.load(path, styles=style_ids())


def shipped():
    """``{name: path}`` of the shipped presets."""
    out = {}
    for f in sorted(os.listdir(SHIPPED_DIR)):
        if f.endswith(".json"):
            out[load(os.path.join(SHIPPED_DIR, f)).name] = os.path.join(SHIPPED_DIR, f)
    return out


def apply(scene, preset, objects=(), form='AUTO'):
    """Apply a :class:`core.presets.Preset` to ``scene`` (and its style to ``objects``,
    or as the scene's deferred style: see the module doc and :func:`uses_deferred`).
    Returns the styled materials made (none for the deferred form). Raises
    ``compositor.setup.SetupError`` where form ``'DEFERRED'`` needs a set-up that
    the scene cannot have (no camera); the scene is then unchanged."""
    deferred = uses_deferred(scene, preset, form)
    if deferred and not compositing.is_set_up(scene):
        errors = [m for level, m in compositing.check(scene, passes=False) if level == 'ERROR']
        if errors:
            raise compositing.SetupError(errors[0])
    st = scene.expressive
    for key, value in preset.settings.items():
        setattr(st, key, value)
    st.line_layers.clear()
    for spec in preset.lines:
        st.line_layers.add().from_spec(spec)
    st.line_layer_index = max(0, len(st.line_layers) - 1)
    made = []
    if deferred:
        key, settings = deferred_form(preset.style)
        st.deferred_style = key
        for prop, value in settings.items():
            setattr(st, prop, value)
        names = {v: k for k, v in compositing.DEFERRED_INPUTS.items()}
        for name, value in preset.style_inputs.items():       # the inputs both forms have
            prop = names.get(name)
            if prop in compositing.DEFERRED_SETTINGS[key] and not hasattr(getattr(st, prop), "__len__"):
                setattr(st, prop, type(getattr(st, prop))(value))
        if compositing.is_set_up(scene):
            compositing.sync(scene)
        else:
            compositing.setup(scene)
    elif preset.style is not None:
        for obj in objects:
            if obj.type != 'MESH':
                continue
            for mat in materials.apply_style(obj, preset.style):
                made.append(mat)
                for node in mat.node_tree.nodes:
                    if node.bl_idname != 'ShaderNodeGroup':
                        continue
                    for name, value in preset.style_inputs.items():
                        sock = node.inputs.get(name)
                        if sock is not None and hasattr(sock, "default_value"):
                            sock.default_value = value
    if not deferred and compositing.is_set_up(scene):
        compositing.sync(scene)     # the new line layers reach the nodes now, not at the next redraw
    if st.enabled:     # the pipeline is on: run the stages the new look uses
        st.lines_on_render = any(l.enabled for l in st.line_layers)
        if made:
            st.refresh_descriptor = True
    return made


def from_scene(scene, name, description="", style=None):
    """The scene's current look as a :class:`core.presets.Preset`."""
    st = scene.expressive
    settings = {}
    for key, spec in core_presets.SETTINGS.items():
        v = getattr(st, key)
        settings[key] = [float(c) for c in v] if spec[0] == "color" else v
    data = {"format": core_presets.FORMAT, "name": name, "description": description,
            "settings": settings, "style": style, "style_inputs": {},
            "lines": [l.to_spec().to_dict() for l in st.line_layers]}
    for d in data["lines"]:
        d.pop("extra", None)
    return core_presets.parse(data, styles=style_ids(), where=name)


def file_name(name):
    safe = "".join(c if c.isalnum() or c in " -_()" else "_" for c in name).strip()
    return (safe or "preset") + ".json"
