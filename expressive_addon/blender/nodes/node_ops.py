"""The ``ops`` of a node-group definition: a compact form for arithmetic-heavy
graphs (the compositor groups of ``node_groups/compositor/``).

See :mod:`node_builder` for the format. Each op becomes one node (or, with
``repeat``, a chain of copies of one group node); its arguments become links
or input values. Kept apart from :mod:`node_builder` so that the JSON format
of the shader groups stays as it was.
"""

import re

from . import node_builder

_WHOLE = re.compile(r"\$[A-Za-z_][A-Za-z0-9_]*")
_EMBEDDED = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")

_KINDS = {
    "math": ("ShaderNodeMath", "operation"),
    "vmath": ("ShaderNodeVectorMath", "operation"),
    "maprange": ("ShaderNodeMapRange", "interpolation_type"),
    "mix": ("ShaderNodeMix", "data_type"),
    "translate": ("CompositorNodeTranslate", None),
    "sep": ("ShaderNodeSeparateXYZ", None),
    "comb": ("ShaderNodeCombineXYZ", None),
    "sepcol": ("CompositorNodeSeparateColor", None),
    "combcol": ("CompositorNodeCombineColor", None),
}


class _Ref:
    """What an op name stands for: a node, or (for a repeat with no copy)
    the sources that fed its carried inputs."""

    def __init__(self, node=None, passthrough=None):
        self.node = node
        self.passthrough = passthrough or {}


def _included(opts, params):
    """An op with ``when`` {param: [values]} is built only where every
    named build parameter has one of its values."""
    for key, values in opts.get("when", {}).items():
        if params.get(key) not in values:
            return False
    return True


def active_ops(defn, params):
    """The ops of ``defn`` built for ``params`` (see ``when``)."""
    out = []
    for op in defn.get("ops", []):
        opts = op[-1] if len(op) > 2 and isinstance(op[-1], dict) else {}
        if _included(opts, params):
            out.append(op)
    return out


def _substitute(x, params):
    """``"h_$kind"`` -> ``"h_ridge"``: build parameters named inside longer strings."""
    if isinstance(x, str) and "$" in x and not _WHOLE.fullmatch(x):
        return _EMBEDDED.sub(lambda m: str(params[m.group(1)]) if m.group(1) in params else m.group(0), x)
    if isinstance(x, list):
        return [_substitute(v, params) for v in x]
    if isinstance(x, dict):
        return {k: (v if k == "when" else _substitute(v, params)) for k, v in x.items()}
    return x


def build_ops(tree, defn, nodes, params, defs, where):
    refs = {k: _Ref(n) for k, n in nodes.items()}
    ops = [_substitute(op, params) for op in active_ops(defn, params)]
    check_domains(dict(defn, ops=ops), where)
    x = -400
    for op in ops:
        if not isinstance(op, list) or len(op) < 2:
            raise node_builder.DefinitionError("%s: op %r must be [name, kind, args...]" % (where, op))
        name, kind = op[0], op[1]
        args = list(op[2:])
        opts = args.pop() if args and isinstance(args[-1], dict) else {}
        here = "%s, op %r" % (where, name)
        if name in refs:
            raise node_builder.DefinitionError("%s: the name is used twice" % here)
        if isinstance(opts.get("params"), str):      # "$child": a whole parameter set
            opts = dict(opts, params=_value(opts["params"], params, here))
        elif "params" in opts:
            opts = dict(opts, params={k: _value(v, params, here) for k, v in opts["params"].items()})
        if "repeat" in opts:
            refs[name] = _repeat(tree, kind, args, opts, refs, params, defs, here, x)
        else:
            node = _new_node(tree, kind, opts, defs, here)
            node.name = node.label = name
            node.location = (x, 0)
            _bind(tree, node, args, opts.get("in", {}), refs, params, here)
            refs[name] = _Ref(node)
        x += 180
    for key, path in defn.get("drivers", {}).items():
        _drive(tree, refs, key, path, where)
    out = nodes["output"]
    for sock, arg in _substitute(defn.get("outputs_from", {}), params).items():
        _feed(tree, out, node_builder._socket(out, sock, False, where), arg, refs, params, where)
    out.location = (x + 200, 0)


def _ref_name(arg):
    if isinstance(arg, str) and not arg.startswith(("'", "$")):
        return arg if arg.startswith("input.") else arg.partition(".")[0]
    return None


def check_domains(defn, where):
    """Refuse ops that would compute on a shifted pixel grid.

    Blender's compositor gives a node the domain of its first input that is
    an image (single values do not count), and Translate only moves the
    domain of its output. A node whose first image input comes from a
    Translate therefore computes on the moved grid, and everything after it
    is shifted by a pixel (measured on 5.2). So a translated image may only
    be read by a node (not a group) as a later input, after an image on the
    frame's own grid; that node resamples it with the Translate's own
    interpolation and extension. Inputs and ops named in ``single_values``
    are single values; an op is one when all its inputs are.
    """
    single = set(defn.get("single_values", []))
    shifted = set()
    for op in defn.get("ops", []):
        name, kind, args = op[0], op[1], list(op[2:])
        opts = args.pop() if args and isinstance(args[-1], dict) else {}
        refs = [_ref_name(a) for a in args] + [_ref_name(a) for a in opts.get("in", {}).values()]
        images = [r for r in refs if r is not None and r not in single]
        if kind == "translate":
            shifted.add(name)
        elif any(r is not None for r in refs) and not images:
            single.add(name)
        elif images and (images[0] in shifted or kind.startswith("group:")) and \
                any(i in shifted for i in images):
            raise node_builder.DefinitionError(
                "%s, op %r: a translated image (%r) is its first image input, or it is a group: it "
                "would compute on a shifted grid; read the translated image after an input on "
                "the frame's grid" % (where, name, next(i for i in images if i in shifted)))
    for sock, arg in defn.get("outputs_from", {}).items():
        if _ref_name(arg) in shifted:
            raise node_builder.DefinitionError("%s: output %r comes from a translated image" % (where, sock))


def _drive(tree, refs, key, path, where):
    """A driver on input ``node.Socket`` reading ``path`` of the active scene:
    a simple expression, evaluated without Python (so on any farm, with
    scripts disabled), that follows whichever scene is rendered."""
    name, _, sock = key.partition(".")
    if name not in refs or refs[name].node is None:
        raise node_builder.DefinitionError("%s: driver on unknown node %r" % (where, name))
    socket = node_builder._socket(refs[name].node, sock, False, where)
    fc = socket.driver_add("default_value")
    drv = fc.driver
    drv.type = 'SCRIPTED'
    var = drv.variables.new()
    var.name = "v"
    var.type = 'CONTEXT_PROP'
    var.targets[0].context_property = 'ACTIVE_SCENE'
    var.targets[0].data_path = path
    drv.expression = "v"
    if not drv.is_simple_expression:
        raise node_builder.DefinitionError("%s: driver %s is not a simple expression" % (where, key))


def _new_node(tree, kind, opts, defs, here):
    family, _, mode = kind.partition(":")
    try:
        if family == "group":
            node = tree.nodes.new(node_builder._group_node_type(tree))
            node.node_tree = node_builder.ensure_group(mode, defs, params=opts.get("params"))
        elif family == "node":
            node = tree.nodes.new(mode)
        elif family in _KINDS:
            idname, prop = _KINDS[family]
            node = tree.nodes.new(idname)
            if mode:
                setattr(node, prop, mode)
            if family == "maprange":
                node.clamp = True
        else:
            raise node_builder.DefinitionError("%s: unknown kind %r" % (here, kind))
    except (RuntimeError, TypeError) as exc:
        raise node_builder.DefinitionError("%s: cannot make a %r node: %s" % (here, kind, exc)) from exc
    for prop, value in opts.get("props", {}).items():
        try:
            setattr(node, prop, value)
        except (AttributeError, TypeError) as exc:
            raise node_builder.DefinitionError("%s: cannot set %s = %r: %s" % (here, prop, value, exc)) from exc
    return node


def _bind(tree, node, args, named, refs, params, here):
    inputs = node_builder._available(node.inputs)
    if len(args) > len(inputs):
        raise node_builder.DefinitionError("%s: %d arguments for %d inputs (%s)" % (
            here, len(args), len(inputs), ", ".join(s.name for s in inputs)))
    for sock, arg in zip(inputs, args):
        _feed(tree, node, sock, arg, refs, params, here)
    for key, arg in named.items():
        if key.endswith("?"):           # an input one Blender line has (compat.OPTIONAL_INPUTS)
            sock = node_builder.optional_input(node, key[:-1], here)
            if sock is not None:
                _feed(tree, node, sock, arg, refs, params, here)
            continue
        _feed(tree, node, node_builder._socket(node, key, False, here), arg, refs, params, here)


def _value(arg, params, here):
    if isinstance(arg, str) and arg.startswith("$"):
        if arg[1:] not in params:
            raise node_builder.DefinitionError("%s: no build parameter %r" % (here, arg[1:]))
        return params[arg[1:]]
    return arg


def _feed(tree, node, sock, arg, refs, params, here):
    arg = _value(arg, params, here)
    if arg is None:
        return
    if isinstance(arg, bool):
        arg = float(arg)
    if isinstance(arg, (int, float, list)):
        if isinstance(sock.default_value, str) and not isinstance(arg, str):
            raise node_builder.DefinitionError("%s: %s takes a menu item, not %r" % (here, sock.name, arg))
        node_builder._set_value(sock, arg, here)
        return
    if not isinstance(arg, str):
        raise node_builder.DefinitionError("%s: bad argument %r" % (here, arg))
    if arg.startswith("'"):                       # a menu item or enum value: 'Extend'
        node_builder._set_value(sock, arg.strip("'"), here)
        return
    src = _source(arg, refs, here)
    tree.links.new(src, sock)


def _source(arg, refs, here):
    name, _, sock = arg.partition(".")
    if name not in refs:
        raise node_builder.DefinitionError("%s: unknown node %r" % (here, name))
    ref = refs[name]
    if ref.node is None:
        if sock not in ref.passthrough:
            raise node_builder.DefinitionError("%s: %r has no copy and no carried %r" % (here, name, sock))
        return ref.passthrough[sock]
    if not sock:
        outs = node_builder._available(ref.node.outputs)
        if not outs:
            raise node_builder.DefinitionError("%s: node %r has no output" % (here, name))
        return outs[0]
    return node_builder._socket(ref.node, sock, True, here)


def _repeat(tree, kind, args, opts, refs, params, defs, here, x):
    count = _value(opts["repeat"] if str(opts["repeat"]).startswith("$") else "$" + opts["repeat"],
                   params, here)
    count = int(count)
    carry = opts.get("carry", {})
    named = dict(opts.get("in", {}))
    if args:
        raise node_builder.DefinitionError("%s: a repeat op takes named inputs only" % here)
    if count <= 0:
        return _Ref(passthrough={out: _source(named[inp], refs, here) for out, inp in carry.items()})
    prev = None
    for i in range(1, count + 1):
        node = _new_node(tree, kind, opts, defs, here)
        node.name = node.label = "%s %d" % (here.rpartition("op ")[2].strip("'"), i)
        node.location = (x + 180 * (i - 1), -300)
        p = dict(params, index=i)
        for key in opts.get("per_copy", []):
            p[key] = params[key][i - 1]
        for key, arg in named.items():
            if prev is not None and key in carry.values():
                continue
            _feed(tree, node, node_builder._socket(node, key, False, here), arg, refs, p, here)
        if prev is not None:
            for out, inp in carry.items():
                tree.links.new(node_builder._socket(prev, out, True, here),
                               node_builder._socket(node, inp, False, here))
        prev = node
    return _Ref(prev)


node_builder.register_extension("ops", build_ops)
