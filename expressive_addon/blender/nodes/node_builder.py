"""Build node groups from the JSON definitions in ``node_groups/``.

A definition is the source of truth of one group; the builder turns it into a
``bpy.types.NodeTree``. Format (all keys but ``name`` optional)::

    {
      "name": "Expressive Mean Curvature Cartoon",
      "version": 1,                      # stored on the tree; a newer one rebuilds it
      "type": "ShaderNodeTree",
      "description": "tooltip of the group",
      "inputs":  [{"name": "Colour", "type": "NodeSocketColor", "default": [1, 1, 1, 1],
                   "min": 0, "max": 1, "subtype": "FACTOR", "description": "tooltip"}],
      "outputs": [{"name": "Shader", "type": "NodeSocketShader"}],
      "nodes": {
        "mix": {"type": "ShaderNodeMix", "props": {"data_type": "RGBA"},
                "inputs": {"Factor": 0.5}, "location": [200, 0]},
        "cart": {"group": "Expressive Descriptor"},          # a nested group
        "tex": {"type": "ShaderNodeTexImage", "image": "Expressive Curvature"},
        "osl": {"type": "ShaderNodeScript", "script": "expressive_light_warping.osl"}
      },
      "links": [["input.Colour", "mix.A"], ["mix.Result", "output.Shader"]]
    }

Compositor groups live apart, in ``node_groups/compositor/``
(:func:`load_definitions` ``("compositor")``). Besides ``nodes`` they may
use ``ops``, a compact list of nodes for arithmetic-heavy graphs, each
``[name, kind, arg, ...]`` (or with a trailing ``{"props": ..., "in":
{socket: arg}}``)::

    ["s", "math:MAXIMUM", "sep.Z", 0.01]     # ShaderNodeMath, operation MAXIMUM
    ["g", "vmath:SCALE", "n", "k"]          # ShaderNodeVectorMath
    ["e", "translate", "g", -1, 0]           # CompositorNodeTranslate (image, X, Y)
    ["ws", "maprange:SMOOTHSTEP", "mag", "lo", "hi"]
    ["xyz", "sep", "n"], ["v", "comb", "x", "y", 0], ["m", "mix:VECTOR", "t", "a", "b"]
    ["step", "group:Expressive Diffusion Step (Compositor)", {"repeat": "steps",
             "carry": {"Gradient": "Gradient"}, "in": {...}}]
    ["n", "node:CompositorNodeRelativeToPixel", {"props": {...}, "in": {...}}]

Positional args fill the node's available inputs in order; an arg is a
number, a list (vector), ``"node"`` (its first available output),
``"node.Socket"``, ``"input.Name"`` or ``"$param"`` (a build parameter).
``outputs_from`` maps group outputs to args. An op with ``"when":
{param: [values]}`` is built only for those parameter values; a group op
may pass ``"params"`` to its group (built once per parameter set); a
``repeat`` op's ``"per_copy": [param]`` gives copy i the i-th item of
those list parameters. A ``repeat`` op is made
``params[repeat]`` times; each copy's ``carry`` outputs feed the next
copy's inputs and later ops read the last copy (or, with no copy, what fed
the first); ``$index`` is the copy's number from 1. Build parameters are
stored on the tree (``expressive_params``): one tree per parameter set,
found again by them. ``blender_min`` / ``blender_max`` ([major, minor])
pick the definition of a group for the running Blender line. An input
key ending in ``?`` names an input that one Blender line's node has and the
other's has not: it is listed in :data:`compat.OPTIONAL_INPUTS`, set where
that table says this line has it, and a node that disagrees with the table
(a socket renamed in a later Blender) raises :class:`DefinitionError`.

A ``script`` key names an OSL source in ``node_groups/osl/``: the script node
gets it as an INTERNAL text datablock, compiled at build time (its sockets
come from the shader's parameters; see ``shading.osl_support``).

Imports go one way: this module imports neither the ``ops`` form
(:mod:`.node_ops`) nor the OSL support (``shading.osl_support``); each of
them registers what it builds with :func:`register_extension` when it is
imported (this package imports :mod:`.node_ops`, the shading package
imports ``osl_support``).

``input`` and ``output`` name the group's own input and output nodes. A
socket is named by its name or identifier (``mix.A``), or by position among
the node's *available* sockets (``mix.#1``). Links go from an output socket to
an input socket.
"""

import json
import os

import bpy

from .. import compat

#: Folder of the definitions: ``node_groups/`` beside ``expressive_addon/``, in the
#: repository and in the installed extension alike.
DEFINITIONS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__))))), "node_groups")

COMPOSITOR_DIR = os.path.join(DEFINITIONS_DIR, "compositor")

VERSION_KEY = "expressive_version"
PARAMS_KEY = "expressive_params"
IMAGE_KEY = "expressive_image"
NAME_KEY = "expressive_definition"


class DefinitionError(ValueError):
    """A node-group definition that cannot be built; says which group and what is wrong."""


#: Every key a definition may hold, by where it sits; any other key is refused when the
#: definitions are loaded (a key nothing reads would be silently ignored). ``style`` is
#: read by the shading materials, the rest by this builder and :mod:`.node_ops`.
KEYS = {
    "definition": {"name", "version", "type", "description", "inputs", "outputs", "nodes",
                   "links", "ops", "outputs_from", "single_values", "drivers", "blender_min",
                   "blender_max", "style"},
    "socket": {"name", "type", "description", "default", "min", "max", "subtype", "hide_value"},
    "node": {"type", "group", "props", "label", "inputs", "location", "image", "script"},
    "op": {"when", "in", "repeat", "carry", "props", "per_copy", "params"},
}

#: ``{key: function}``: what builds the definition keys that live in other modules
#: (``"ops"``: :mod:`.node_ops`; ``"script"``: ``shading.osl_support``).
_EXTENSIONS = {}
_EXTENSION_MODULES = {"ops": "expressive_addon.blender.nodes.node_ops",
                      "script": "expressive_addon.blender.shading.osl_support"}


def register_extension(key, fn):
    """Let ``fn`` build the definition key ``key`` (called by the module that owns it)."""
    _EXTENSIONS[key] = fn


def _extension(key, where):
    fn = _EXTENSIONS.get(key)
    if fn is None:
        raise DefinitionError("%s: the %r key is built by %s, which is not imported"
                              % (where, key, _EXTENSION_MODULES.get(key, "another module")))
    return fn


def unknown_keys(d):
    """``[(where, key)]``: the keys of definition ``d`` that nothing reads (see :data:`KEYS`)."""
    bad = [("definition", k) for k in d if k not in KEYS["definition"] and not k.startswith("_")]
    for item in d.get("inputs", []) + d.get("outputs", []):
        bad += [("socket %r" % item.get("name"), k) for k in item if k not in KEYS["socket"]]
    for name, spec in d.get("nodes", {}).items():
        bad += [("node %r" % name, k) for k in spec if k not in KEYS["node"]]
    for op in d.get("ops", []):
        if isinstance(op, list) and len(op) > 2 and isinstance(op[-1], dict):
            bad += [("op %r" % op[0], k) for k in op[-1] if k not in KEYS["op"]]
    return bad


def optional_input(node, key, where):
    """The input ``key`` (listed in :data:`compat.OPTIONAL_INPUTS`) of ``node``, or None on
    a Blender line whose node has no such input. Raises :class:`DefinitionError` when the
    pair is not listed, or when the node disagrees with the table (a renamed socket)."""
    try:
        want = compat.has_optional_input(node.bl_idname, key)
    except KeyError:
        raise DefinitionError("%s: the optional input %r of %s is not listed in "
                              "compat.OPTIONAL_INPUTS (say there which Blender lines have it)"
                              % (where, key, node.bl_idname)) from None
    has = any(s.name == key or s.identifier == key for s in node.inputs)
    if has != want:
        raise DefinitionError("%s: %s %s an input %r on Blender %s, but compat.OPTIONAL_INPUTS "
                              "says it %s (renamed or added in this Blender?); it has %s" % (
                                  where, node.bl_idname, "has" if has else "has no", key,
                                  bpy.app.version_string, "should" if want else "should not",
                                  ", ".join(repr(s.name) for s in node.inputs)))
    return _socket(node, key, False, where) if has else None


def definition_files(kind="shader"):
    """The JSON files of the shader groups (``node_groups/``) or of the
    compositor groups (``node_groups/compositor/``)."""
    folder = COMPOSITOR_DIR if kind == "compositor" else DEFINITIONS_DIR
    return sorted(os.path.join(folder, f) for f in os.listdir(folder) if f.endswith(".json"))


def _for_this_blender(d):
    return compat.for_this_line(d.get("blender_min"), d.get("blender_max"))


def load_definitions(kind="shader"):
    """``{group name: definition dict}`` of every JSON file of ``kind``
    (``"shader"`` or ``"compositor"``) meant for the running Blender line."""
    defs = {}
    for path in definition_files(kind):
        with open(path, encoding="utf-8") as fh:
            try:
                d = json.load(fh)
            except ValueError as exc:
                raise DefinitionError("%s is not valid JSON: %s" % (path, exc)) from exc
        if "name" not in d:
            raise DefinitionError("%s has no \"name\"" % path)
        bad = unknown_keys(d)
        if bad:
            raise DefinitionError("%s: keys that nothing reads: %s" % (
                path, ", ".join("%s in %s" % (k, w) for w, k in bad)))
        if not _for_this_blender(d):
            continue
        d["_file"] = path
        defs[d["name"]] = d
    return defs


def _available(sockets):
    return [s for s in sockets if getattr(s, "enabled", True) and not getattr(s, "is_unavailable", False)]


def _socket(node, key, outputs, where):
    sockets = _available(node.outputs if outputs else node.inputs)
    if key.startswith("#"):
        i = int(key[1:])
        if i >= len(sockets):
            raise DefinitionError("%s: %s has no %s socket #%d" % (where, node.name,
                                                                  "output" if outputs else "input", i))
        return sockets[i]
    for s in sockets:
        if s.name == key or s.identifier == key:
            return s
    raise DefinitionError("%s: node %s (%s) has no %s socket %r; it has %s" % (
        where, node.name, node.bl_idname, "output" if outputs else "input", key,
        ", ".join(repr(s.name) for s in sockets)))


def _set_value(sock, value, where):
    try:
        if isinstance(value, list):
            sock.default_value = value[:len(sock.default_value)]
        else:
            sock.default_value = value
    except (TypeError, AttributeError, ValueError) as exc:
        raise DefinitionError("%s: cannot set %s to %r: %s" % (where, sock.name, value, exc)) from exc


def _interface(tree, items, in_out, where):
    for item in items:
        sock = tree.interface.new_socket(item["name"], in_out=in_out,
                                         socket_type=item.get("type", "NodeSocketFloat"))
        if "description" in item:
            sock.description = item["description"]
        if "subtype" in item and hasattr(sock, "subtype"):
            sock.subtype = item["subtype"]
        for key, attr in (("min", "min_value"), ("max", "max_value")):
            if key in item and hasattr(sock, attr):
                setattr(sock, attr, item[key])
        if "default" in item and hasattr(sock, "default_value"):
            _set_value(sock, item["default"], where)
        if item.get("hide_value") and hasattr(sock, "hide_value"):
            sock.hide_value = True


def build(defn, defs=None, tree=None, params=None):
    """Build (or rebuild in place) the group of ``defn`` with build
    ``params`` (see the module docstring). Nested groups are ensured first."""
    where = "node group %r" % defn["name"]
    if tree is None:
        tree = bpy.data.node_groups.new(defn["name"], defn.get("type", "ShaderNodeTree"))
    else:
        tree.nodes.clear()
        tree.interface.clear()
    tree[NAME_KEY] = defn["name"]
    tree[VERSION_KEY] = int(defn.get("version", 1))
    if "description" in defn and hasattr(tree, "description"):
        tree.description = defn["description"]
    _interface(tree, defn.get("inputs", []), 'INPUT', where)
    _interface(tree, defn.get("outputs", []), 'OUTPUT', where)

    nodes = {"input": tree.nodes.new('NodeGroupInput'), "output": tree.nodes.new('NodeGroupOutput')}
    nodes["input"].location = (-600, 0)
    nodes["output"].location = (800, 0)
    params = dict(params or {})
    tree[PARAMS_KEY] = json.dumps(params, sort_keys=True)
    for key, spec in defn.get("nodes", {}).items():
        here = "%s, node %r" % (where, key)
        if "group" in spec:
            node = tree.nodes.new(spec.get("type", _group_node_type(tree)))
            node.node_tree = ensure_group(spec["group"], defs)
        else:
            try:
                node = tree.nodes.new(spec["type"])
            except (KeyError, RuntimeError) as exc:
                raise DefinitionError("%s: cannot create node type %r" % (here, spec.get("type"))) from exc
        node.name = node.label = key
        if "label" in spec:
            node.label = spec["label"]
        for prop, value in spec.get("props", {}).items():
            try:
                setattr(node, prop, value)
            except (AttributeError, TypeError) as exc:
                raise DefinitionError("%s: cannot set %s = %r: %s" % (here, prop, value, exc)) from exc
        if "image" in spec:
            node[IMAGE_KEY] = spec["image"]
            node.image = _image(spec["image"])
        if "script" in spec:
            _extension("script", here)(node, spec["script"], here)
        for sock_key, value in spec.get("inputs", {}).items():
            if sock_key.endswith("?"):
                sock = optional_input(node, sock_key[:-1], here)
                if sock is not None:
                    _set_value(sock, value, here)
                continue
            _set_value(_socket(node, sock_key, False, here), value, here)
        if "location" in spec:
            node.location = spec["location"]
        nodes[key] = node
    for a, b in defn.get("links", []):
        here = "%s, link %s -> %s" % (where, a, b)
        (na, _, sa), (nb, _, sb) = a.partition("."), b.partition(".")
        if na not in nodes or nb not in nodes:
            raise DefinitionError("%s: unknown node %r" % (here, na if na not in nodes else nb))
        tree.links.new(_socket(nodes[na], sa, True, here), _socket(nodes[nb], sb, False, here))
    if "ops" in defn or "outputs_from" in defn:
        _extension("ops", where)(tree, defn, nodes, params, defs, where)
    return tree


def _image(name):
    """The add-on's own image ``name`` (see ``images.set_image``), else any image of that name."""
    from ..passes_io import images
    return images.find_own_image(name) or bpy.data.images.get(name)


def bind_images():
    """Point every empty image node of our groups at the image its definition names.

    Images are made later than groups (Compute Descriptor, presets), and are
    remade (so the node empties) when the frame size changes; this keeps the
    groups reading them. A node whose image the user changed is not touched.
    Returns the names still missing.
    """
    missing = set()
    for tree in bpy.data.node_groups:
        if tree.get(NAME_KEY) is None:
            continue
        for node in tree.nodes:
            name = node.get(IMAGE_KEY)
            if name and node.image is None:  # an image the user chose is left alone
                node.image = _image(name)
                if node.image is None:
                    missing.add(name)
    return sorted(missing)


#: Node types that cost nothing when a tree is evaluated (layout and group sockets).
LAYOUT_NODES = ('NodeFrame', 'NodeReroute', 'NodeGroupInput', 'NodeGroupOutput')


def evaluated_nodes(tree):
    """The nodes Blender evaluates for ``tree``: every node but frames,
    reroutes and group sockets, each group node counted with its contents
    (issue 18's cost measure)."""
    total = 0
    for node in tree.nodes:
        if node.bl_idname in LAYOUT_NODES:
            continue
        total += 1
        if getattr(node, "node_tree", None) is not None:
            total += evaluated_nodes(node.node_tree)
    return total


def _group_node_type(tree):
    return {"ShaderNodeTree": "ShaderNodeGroup", "CompositorNodeTree": "CompositorNodeGroup",
            "GeometryNodeTree": "GeometryNodeGroup"}[tree.bl_idname]


def find_group(name, params=None):
    """Our group built from definition ``name`` (by its stored definition
    name) with build ``params`` (any, when None), or None."""
    want = None if params is None else json.dumps(dict(params), sort_keys=True)
    for tree in bpy.data.node_groups:
        if tree.get(NAME_KEY) == name and (want is None or tree.get(PARAMS_KEY, "{}") == want):
            return tree
    return None


def ensure_group(name, defs=None, params=None, kind=None):
    """The group ``name`` built with ``params``: found, built if missing
    (one tree per parameter set: a descriptor of 10 steps and one of 30 live
    side by side), rebuilt in place if its version is older.

    Rebuilding in place keeps every material that uses the group working
    (old .blend files upgrade). A user's own group of the same name is never
    touched: ours gets a new name.
    """
    if defs is None:
        defs = load_definitions(kind or ("compositor" if name.endswith(("(Compositor)", "(Deferred)"))
                                         else "shader"))
    if name not in defs:
        raise DefinitionError("no node-group definition named %r in %s" % (name, DEFINITIONS_DIR))
    defn = defs[name]
    tree = find_group(name, params)
    if tree is None:
        return build(defn, defs, params=params)
    if int(tree.get(VERSION_KEY, 0)) < int(defn.get("version", 1)):
        return build(defn, defs, tree, params=params)
    return tree


def ensure_all():
    defs = load_definitions()
    return [ensure_group(name, defs) for name in defs]
