"""Open Shading Language script nodes: compiling them headless, and saying
when a scene cannot run them.

Cycles renders OSL script nodes on the CPU (and with OptiX) only, and only
with ``scene.cycles.shading_system`` on; EEVEE, Cycles SVM and the other GPU
back-ends skip them. Styles written in OSL (Light Warping) therefore come
with :func:`check`, whose messages operators report, and their node groups
show a visible fallback where the script does not run.

Compiling: a script node in INTERNAL mode holds a text datablock; the Cycles
add-on's ``cycles.osl.update_script_node`` compiles it with Blender's bundled
OSL compiler (``_cycles.osl_compile``), stores the bytecode in the node and
creates its sockets from ``oslquery``. That works in background mode and
under the PyPI bpy module once ``oslquery`` is importable
(:func:`compat.ensure_bundled_modules`); no operator or context is needed.
"""

import os

import bpy

from .. import compat
from ..nodes import node_builder

#: Custom property marking a text datablock this add-on filled from an .osl file.
TEXT_KEY = "expressive_osl_source"

LIGHT_WARPING = "Expressive Light Warping"
NEEDS = "Light Warping needs Cycles on CPU with Open Shading Language enabled"


class OSLCompileError(RuntimeError):
    """An OSL source that Blender's compiler rejected (details on the console)."""


def _cycles_osl():
    compat.ensure_bundled_modules()
    try:
        import oslquery  # noqa: F401
        import cycles.osl
    except ImportError as exc:
        raise OSLCompileError("OSL scripts cannot be compiled in this Blender: %s (looked for "
                              "oslquery in %r)" % (exc, compat.bundled_site_packages())) from exc
    return cycles.osl


def expected_source(path):
    """The text compiled for the .osl file ``path`` on this Blender line:
    :func:`compat.osl_prelude` then the file."""
    with open(path, encoding="utf-8") as fh:
        return compat.osl_prelude() + fh.read()


def source_text(path):
    """The text datablock holding the .osl file ``path`` (after the prelude of this
    Blender line), created or refreshed.

    Ours are found by :data:`TEXT_KEY`; a user's text of the same name is
    never touched (ours then gets a ``.001`` name).
    """
    key = os.path.basename(path)
    source = expected_source(path)
    text = next((t for t in bpy.data.texts if t.get(TEXT_KEY) == key), None)
    if text is None:
        text = bpy.data.texts.new(key)
        text[TEXT_KEY] = key
    if text.as_string() != source:
        text.from_string(source)
    return text


def compile_script_node(node, text=None):
    """Compile ``node`` (a ShaderNodeScript), INTERNAL mode with ``text`` if given.

    Stores the bytecode in the node and syncs its sockets with the shader's
    parameters. Returns the compiler's report messages; raises
    :class:`OSLCompileError` when compilation fails.
    """
    osl = _cycles_osl()
    if text is not None:
        node.mode = 'INTERNAL'
        node.script = text
    messages = []
    ok = osl.update_script_node(node, lambda kind, msg: messages.append("%s: %s" % (
        "/".join(sorted(kind)), msg)))
    if not ok:
        what = node.script.name if node.mode == 'INTERNAL' and node.script else node.filepath
        raise OSLCompileError("OSL compilation of %r failed (compiler errors are on the console): %s"
                              % (what, "; ".join(messages) or "no report"))
    return messages


def compile_file(path):
    """Compile the .osl file ``path`` to a temporary .oso and query it.

    Returns ``(oso_text, parameters)`` where parameters are ``oslquery``
    parameter objects (name, type, isoutput, metadata...). For tests and
    diagnostics; the .oso is removed.
    """
    _cycles_osl()
    import _cycles
    import oslquery
    import tempfile
    fd, oso = tempfile.mkstemp(suffix=".oso")
    os.close(fd)
    try:
        if not _cycles.osl_compile(path, oso):
            raise OSLCompileError("OSL compilation of %r failed (compiler errors are on the console)"
                                  % path)
        with open(oso, encoding="utf-8") as fh:
            code = fh.read()
        query = oslquery.OSLQuery(oso)
        if not query:
            raise OSLCompileError("oslquery cannot read the compiled %r" % path)
        return code, list(query.parameters)
    finally:
        os.remove(oso)


def script_is_current(node, path):
    """Whether script node ``node`` was compiled from the .osl file ``path`` as this
    Blender line needs it (a .blend saved by the other line carries the other prelude)."""
    return (node.mode == 'INTERNAL' and node.script is not None and bool(node.bytecode)
            and node.script.as_string().rstrip("\n") == expected_source(path).rstrip("\n"))


def build_script_node(node, filename, where):
    """The builder's ``script`` key: fill a ShaderNodeScript from ``node_groups/osl/<filename>``
    (INTERNAL mode, a text datablock holding the source), compiled now so its sockets exist
    for the links. Values set with :func:`set_script_input` (file names) survive the rebuild."""
    try:
        text = source_text(os.path.join(node_builder.DEFINITIONS_DIR, "osl", filename))
        compile_script_node(node, text)
        restore_script_inputs(node)
    except (OSError, OSLCompileError) as exc:
        raise node_builder.DefinitionError("%s: %s" % (where, exc)) from exc


def refresh_light_warping(group=None):
    """Recompile the Light Warping script if it is not current. Returns True if it did."""
    group = group or node_builder.find_group(LIGHT_WARPING)
    if group is None or "warp" not in group.nodes:
        return False
    node, path = group.nodes["warp"], light_warping_source()
    if script_is_current(node, path):
        return False
    compile_script_node(node, source_text(path))
    restore_script_inputs(node)
    return True


def light_warping_source():
    return os.path.join(node_builder.DEFINITIONS_DIR, "osl", "expressive_light_warping.osl")


# --------------------------------------------------------------------------
# Can this scene run OSL?

def _compute_device_type():
    addon = bpy.context.preferences.addons.get("cycles")
    if addon is None:
        return 'NONE'
    return getattr(addon.preferences, "compute_device_type", 'NONE')


def check(scene):
    """Problems that stop ``scene`` from rendering OSL script nodes (Light
    Warping), as sentences to report; an empty list when it can.

    Also says when the Light Warping group's environment file cannot be
    read (it then renders with the gradient sky).
    """
    problems = []
    engine = compat.normalise_engine(scene.render.engine)
    if engine != compat.CYCLES:
        problems.append("%s: the render engine is %s (Render Properties > Render Engine: Cycles); "
                        "it shows a magenta checker instead" % (NEEDS, compat.engine_label(engine)))
    else:
        cyc = scene.cycles
        if cyc.device == 'GPU' and _compute_device_type() not in ('NONE', 'OPTIX'):
            problems.append("%s: Cycles renders on the GPU with %s, which skips OSL (Render "
                            "Properties > Device: CPU, or OptiX in Preferences > System)"
                            % (NEEDS, _compute_device_type()))
        if not cyc.shading_system:
            problems.append("%s: Open Shading Language is off (Render Properties > Open Shading "
                            "Language)" % NEEDS)
    try:
        _cycles_osl()
    except OSLCompileError as exc:
        problems.append(str(exc))
    problems.extend(environment_problems(scene))
    problems.extend(stale_problems())
    return problems


def stale_problems():
    group = node_builder.find_group(LIGHT_WARPING)
    if group is None or "warp" not in group.nodes:
        return []
    if script_is_current(group.nodes["warp"], light_warping_source()):
        return []
    return ["The Light Warping script was compiled for another Blender version or source; "
            "refresh it (osl_support.refresh_light_warping) before rendering"]


# --------------------------------------------------------------------------
# Values set on a group's script node (a shader group cannot take a string input)

#: Tree property: {script node name: {socket identifier: value}} kept across rebuilds.
INPUTS_KEY = "expressive_script_inputs"


def set_script_input(node, identifier, value):
    """Set input ``identifier`` of script node ``node`` inside one of our groups, and
    remember it on the group so that a rebuild (version upgrade) keeps it."""
    node.inputs[identifier].default_value = value
    tree = node.id_data
    store = tree.get(INPUTS_KEY)
    values = dict(store.to_dict()) if store is not None else {}
    values.setdefault(node.name, {})[identifier] = value
    tree[INPUTS_KEY] = values


def restore_script_inputs(node):
    """Re-apply the values :func:`set_script_input` recorded for ``node``; unknown sockets are skipped."""
    store = node.id_data.get(INPUTS_KEY)
    values = store.to_dict().get(node.name, {}) if store is not None else {}
    for identifier, value in values.items():
        sock = next((s for s in node.inputs if s.identifier == identifier), None)
        if sock is not None:
            sock.default_value = value


def light_warping_script(group=None):
    """The script node of the Light Warping group (built if needed)."""
    group = group or node_builder.ensure_group(LIGHT_WARPING)
    return group.nodes["warp"]


def set_environment(path, group=None):
    """Light every Light Warping material with the equirectangular image ``path``
    ('' for the gradient sky). Blender-relative paths (``//``) are made absolute,
    since OSL opens the file itself. Returns the path stored."""
    path = bpy.path.abspath(path) if path else ""
    set_script_input(light_warping_script(group), "Environment", path)
    return path


def environment(group=None):
    return light_warping_script(group).inputs["Environment"].default_value


def environment_problems(scene):
    """The Light Warping group's environment file, when set but unreadable."""
    group = node_builder.find_group(LIGHT_WARPING)
    if group is None or "warp" not in group.nodes:
        return []
    path = group.nodes["warp"].inputs["Environment"].default_value
    if not path:
        return []
    if path.startswith("//"):
        return ["Light Warping's environment %r is relative to the .blend; OSL needs an absolute "
                "path (it renders the gradient sky)" % path]
    if not os.path.isfile(path):
        return ["Light Warping's environment file %r is not found (it renders the gradient sky)"
                % path]
    return []


node_builder.register_extension("script", build_script_node)
