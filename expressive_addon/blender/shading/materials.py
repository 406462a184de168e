"""Put an expressive style on objects without destroying their materials.

A styled material is a *copy* of the object's material (or a new one for an
empty slot) with the style's node group wired to the Material Output; the
original stays in the file, protected by a fake user while it has no other
user, and :func:`restore` puts it back. The copy records its original and its
style in custom properties.
"""

import bpy

from .. import compat
from . import lit_spheres, osl_support, relief_maps
from ..nodes import node_builder

ORIGINAL_KEY = "expressive_original"
STYLE_KEY = "expressive_style"
FAKE_KEY = "expressive_set_fake_user"


def styles():
    """``[(id, group name, style dict)]`` of every definition that declares a ``style``."""
    out = []
    for name, d in sorted(node_builder.load_definitions().items()):
        st = d.get("style")
        if st:
            out.append((st["id"], name, st))
    return out


def style_by_id(style_id):
    for sid, name, st in styles():
        if sid == style_id:
            return name, st
    raise ValueError("unknown style %r; known: %s" % (style_id, ", ".join(s[0] for s in styles())))


def _base_colour_source(mat):
    """(linked output socket or None, default RGBA) of the material's Principled base colour."""
    if not mat or not mat.node_tree:
        return None, (0.8, 0.8, 0.8, 1.0)
    for node in mat.node_tree.nodes:
        if node.bl_idname == 'ShaderNodeBsdfPrincipled':
            sock = node.inputs.get("Base Color")
            if sock.is_linked:
                return sock.links[0].from_socket, tuple(sock.default_value)
            return None, tuple(sock.default_value)
    return None, tuple(getattr(mat, "diffuse_color", (0.8, 0.8, 0.8, 1.0)))


def _output_node(nt):
    outs = [n for n in nt.nodes if n.bl_idname == 'ShaderNodeOutputMaterial']
    active = [n for n in outs if n.is_active_output]
    if active:
        return active[0]
    return outs[0] if outs else nt.nodes.new('ShaderNodeOutputMaterial')


def ensure_default_images():
    """The images the style groups read by default: relief-map / X-Toon presets, lit spheres."""
    relief_maps.ensure_presets()
    lit_spheres.ensure_images()


def styled_copy(mat, style_id, object_space=False):
    """A new material: ``mat`` (or a fresh one) with the style wired to its output."""
    group_name, st = style_by_id(style_id)
    group = node_builder.ensure_group(group_name)
    if mat is None:
        new = bpy.data.materials.new("Expressive %s" % st["label"])
        compat.ensure_node_tree(new)
    else:
        new = mat.copy()
        new.name = "%s (Expressive %s)" % (mat.name, st["label"])
        new[ORIGINAL_KEY] = mat.name
        compat.ensure_node_tree(new)
    new[STYLE_KEY] = style_id
    nt = new.node_tree
    out = _output_node(nt)
    node = nt.nodes.new('ShaderNodeGroup')
    node.node_tree = group
    node.name = node.label = "Expressive %s" % st["label"]
    node.location = (out.location.x - 250, out.location.y + 200)
    src, colour = _base_colour_source(new)
    base = node.inputs.get("Base Colour")
    if base is not None:
        if src is not None:
            nt.links.new(src, base)
        else:
            base.default_value = colour
    if node.inputs.get("Object Space") is not None:
        node.inputs["Object Space"].default_value = 1.0 if object_space else 0.0
    shader = node.outputs.get("Shader") or node.outputs.get("BSDF")
    if shader is None:
        raise ValueError("style group %r has no Shader output" % group_name)
    nt.links.new(shader, out.inputs["Surface"])
    return new


MISSING_NOTE = "expressive_missing_note"


def style_problems(scene, style_id, object_space=False):
    """Why ``style_id`` would not show as intended in ``scene``, as sentences (empty: fine).

    Covers the engine, OSL (Light Warping: Cycles on the CPU with OSL; on
    other devices its group shows a magenta checker), the environment file,
    and missing descriptor images (screen space needs Compute Descriptor).
    """
    group_name, st = style_by_id(style_id)
    problems = []
    engines = [compat.normalise_engine(e) for e in st.get("engines", [])]
    engine = compat.normalise_engine(scene.render.engine)
    if engine not in engines:
        problems.append("%s does not run in %s (it needs %s): the material shows a warning "
                        "colour there" % (st["label"], compat.engine_label(engine),
                                          " or ".join(compat.engine_label(e) for e in engines)))
    elif _uses_osl(node_builder.ensure_group(group_name)):
        problems.extend(osl_support.check(scene))
    missing = node_builder.bind_images()
    if missing and not object_space:
        problems.append("no descriptor images yet (%s): run Compute Descriptor (or use Object "
                        "Space); until then the style sees flat curvature" % ", ".join(missing))
    return problems


def _uses_osl(tree, seen=None):
    seen = seen or set()
    if tree is None or tree.name in seen:
        return False
    seen.add(tree.name)
    for node in tree.nodes:
        if node.bl_idname == 'ShaderNodeScript':
            return True
        if node.bl_idname == 'ShaderNodeGroup' and _uses_osl(node.node_tree, seen):
            return True
    return False


def annotate_missing(mat, missing):
    """A frame in ``mat``'s node tree saying which descriptor images are missing (or none)."""
    nt = mat.node_tree
    note = next((n for n in nt.nodes if n.get(MISSING_NOTE)), None)
    if not missing:
        if note is not None:
            nt.nodes.remove(note)
        return None
    if note is None:
        note = nt.nodes.new('NodeFrame')
        note[MISSING_NOTE] = True
        note.use_custom_color = True
        note.color = (0.8, 0.1, 0.1)
        note.label_size = 20
    note.label = "Missing: %s. Run Compute Descriptor (Render > Expressive)" % ", ".join(missing)
    return note


def refresh_notes(missing):
    """Update (or remove) the missing-image frames of every styled material."""
    for mat in bpy.data.materials:
        if mat.get(STYLE_KEY) and mat.node_tree is not None:
            annotate_missing(mat, missing)


def style_node(mat):
    """The style's group node in a styled material (None if it is not there)."""
    if mat is None or mat.node_tree is None:
        return None
    return next((n for n in mat.node_tree.nodes if n.bl_idname == 'ShaderNodeGroup'
                 and n.name.startswith("Expressive ") and n.node_tree is not None), None)


def screen_space_styles(scene):
    """``[(object, material, style id, style node)]``: the styled materials on
    ``scene``'s meshes that read the descriptor's screen-space images (their
    Object Space input off), by object name then slot. Blender's own render
    (F12, ``blender -b``) does not fill those images."""
    out = []
    for obj in sorted(scene.objects, key=lambda o: o.name):
        if obj.type != 'MESH':
            continue
        for slot in obj.material_slots:
            mat = slot.material
            if mat is None or not mat.get(STYLE_KEY):
                continue
            node = style_node(mat)
            sock = node.inputs.get("Object Space") if node is not None else None
            if sock is not None and sock.default_value > 0.5:
                continue
            out.append((obj, mat, mat[STYLE_KEY], node))
    return out


def style_label(style_id):
    try:
        return style_by_id(style_id)[1]["label"]
    except (KeyError, TypeError, ValueError):
        return str(style_id)


def apply_style(obj, style_id, object_space=False):
    """Give every material slot of ``obj`` a styled copy. Returns the new materials."""
    if obj.type != 'MESH':
        raise ValueError("object %r is a %s: styles go on meshes" % (obj.name, obj.type))
    if not obj.material_slots:
        obj.data.materials.append(None)
    ensure_default_images()
    made = []
    for slot in obj.material_slots:
        old = slot.material
        protected = False
        if old is not None and old.get(STYLE_KEY):  # restyle: start from the original
            protected = bool(old.get(FAKE_KEY))
            # An empty original name: the slot had no material before the first style.
            orig_name = old.get(ORIGINAL_KEY, "")
            old = bpy.data.materials.get(orig_name) if orig_name else None
        new = styled_copy(old, style_id, object_space)
        slot.material = new
        if old is not None and old.users == 0:
            old.use_fake_user = True
            protected = True
        if protected:
            new[FAKE_KEY] = True
        made.append(new)
    if not object_space:
        missing = node_builder.bind_images()
        for new in made:
            annotate_missing(new, missing)
    return made


def restore(obj):
    """Put back the originals of styled materials on ``obj``. Returns how many slots changed."""
    n = 0
    for slot in obj.material_slots:
        mat = slot.material
        if mat is None or not mat.get(STYLE_KEY):
            continue
        orig = bpy.data.materials.get(mat.get(ORIGINAL_KEY, ""))
        slot.material = orig
        if orig is not None and mat.get(FAKE_KEY):
            orig.use_fake_user = False
        n += 1
    return n
