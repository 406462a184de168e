"""Every difference between Blender 4.5 LTS and 5.x lives here.

Other modules ask this one for engine ids, the compositor tree and bundled
modules; none of them tests ``bpy.app.version`` itself.
"""

import os
import sys

import bpy

VERSION = tuple(bpy.app.version)
IS_5 = VERSION >= (5, 0, 0)

#: Render engine id of EEVEE on this Blender line.
EEVEE = "BLENDER_EEVEE" if IS_5 else "BLENDER_EEVEE_NEXT"
CYCLES = "CYCLES"
WORKBENCH = "BLENDER_WORKBENCH"

#: Engines the pass export can drive.
SUPPORTED_ENGINES = (EEVEE, CYCLES)

#: Cycles 4.x shades a mesh whose only sharpness is some flat faces (no sharp
#: edges, no custom normals) with vertex normals on its smooth faces and the
#: triangle normal on its flat ones; Cycles 5.x uses the corner normals there,
#: as EEVEE does on both lines (measured on 4.5 and 5.2).
CYCLES_SHARP_FACES_USE_VERTEX_NORMALS = not IS_5


def engine_label(engine_id):
    return {EEVEE: "EEVEE", CYCLES: "Cycles", WORKBENCH: "Workbench"}.get(engine_id, engine_id)


def normalise_engine(name):
    """Map 'EEVEE', 'BLENDER_EEVEE', 'BLENDER_EEVEE_NEXT' or 'CYCLES' to this line's id."""
    key = str(name).upper()
    if key in ("EEVEE", "BLENDER_EEVEE", "BLENDER_EEVEE_NEXT"):
        return EEVEE
    if key == "CYCLES":
        return CYCLES
    if key in ("WORKBENCH", "BLENDER_WORKBENCH"):
        return WORKBENCH
    return str(name)


def set_multilayer_exr(image_settings):
    """Float32 multilayer OpenEXR output (one file holds every pass)."""
    if IS_5:
        image_settings.media_type = 'MULTI_LAYER_IMAGE'
    image_settings.file_format = 'OPEN_EXR_MULTILAYER'
    image_settings.color_depth = '32'
    image_settings.exr_codec = 'ZIP'


def is_multilayer_exr(image_settings):
    if IS_5 and image_settings.media_type != 'MULTI_LAYER_IMAGE':
        return False
    return image_settings.file_format == 'OPEN_EXR_MULTILAYER'


def set_eevee_samples(scene, samples):
    scene.eevee.taa_render_samples = int(samples)


# --------------------------------------------------------------------------
# Bundled Python modules (OpenImageIO, oslquery)

def bundled_site_packages():
    """The site-packages folder inside Blender's own Python.

    Inside a full Blender it is already on ``sys.path``; under the PyPI bpy
    module it sits inside the bpy package, off ``sys.path``.
    """
    scripts = bpy.utils.system_resource('SCRIPTS')
    lib = os.path.normpath(os.path.join(scripts, os.pardir, "python", "lib"))
    tag = "python%d.%d" % sys.version_info[:2]
    for cand in (os.path.join(lib, tag, "site-packages"), os.path.join(lib, "site-packages")):
        if os.path.isdir(cand):
            return cand
    return None


def ensure_bundled_modules():
    """Make ``OpenImageIO`` and ``oslquery`` importable. Returns the folder added, or None."""
    path = bundled_site_packages()
    if path and path not in sys.path:
        # Appended, not prepended: the user's own packages keep priority.
        sys.path.append(path)
        return path
    return None


def import_oiio():
    """Import Blender's bundled OpenImageIO, with a clear error when it is missing."""
    try:
        import OpenImageIO as oiio  # noqa: N813
    except ImportError:
        ensure_bundled_modules()
        try:
            import OpenImageIO as oiio  # noqa: N813
        except ImportError as exc:
            raise RuntimeError(
                "OpenImageIO, which Blender bundles, could not be imported "
                "(looked in %r): %s" % (bundled_site_packages(), exc)) from exc
    return oiio


# --------------------------------------------------------------------------
# Open Shading Language

#: How Cycles' OSL ``texture(file, s, t, ...)`` reads an image file, per line.
#: 4.5 goes through OpenImageIO's texture system: t = 0 is the image's top row
#: (its own node_environment_texture.osl samples ``1 - v``), the "wrap" options
#: and the derivatives (mip-map filtering) are honoured. 5.x goes through
#: Cycles' image manager: t = 0 is the bottom row (the 5.2 shader samples
#: ``v``), wrap options and derivatives are ignored, and bilinear lookups fade
#: to black over the outer half texel (alpha fades with them). Measured on
#: 4.5.15 and 5.2.3; 5.0 and 5.1 are assumed to be like 5.2.
OSL_TEXTURE_T_UP = IS_5
OSL_TEXTURE_BLACK_BORDER = IS_5
OSL_TEXTURE_FILTERS = not IS_5


def osl_prelude():
    """Lines put before the add-on's OSL sources when they are compiled in this Blender line."""
    return ("// Added by the Expressive add-on for Blender %d.x (compat.osl_prelude)\n"
            "#define EXPRESSIVE_TEXTURE_T_UP %d\n"
            "#define EXPRESSIVE_TEXTURE_BLACK_BORDER %d\n"
            % (VERSION[0], int(OSL_TEXTURE_T_UP), int(OSL_TEXTURE_BLACK_BORDER)))


# --------------------------------------------------------------------------
# Asset libraries of the Preferences

#: Import method that makes local, editable copies of a library's assets (our
#: builder upgrades groups in place, which a linked group forbids). 4.5 offers
#: "Append (Reuse Data)"; 5.x accepts only LINK, APPEND and PACK for a library
#: (PACK, its default, is linked data packed into the file; measured on 5.2.3).
ASSET_LIBRARY_APPEND = 'APPEND' if IS_5 else 'APPEND_REUSE'


# --------------------------------------------------------------------------
# Compositor

def compositor_tree(scene):
    """The scene's compositor node tree, or None when it has none."""
    if IS_5:
        return scene.compositing_node_group
    return scene.node_tree if scene.use_nodes else None


def ensure_compositor_tree(scene):
    """``(tree, output_node, created)``: the scene's compositor tree, made with a
    Render Layers node wired to its output when there is none. ``output_node``
    is the Composite node (4.5) or Group Output (5.x), None if absent."""
    import bpy
    tree = compositor_tree(scene)
    created = tree is None
    if created:
        if IS_5:
            tree = bpy.data.node_groups.new("Compositing", 'CompositorNodeTree')
            tree.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
            rl = tree.nodes.new('CompositorNodeRLayers')
            out = tree.nodes.new('NodeGroupOutput')
            out.location = (400, 0)
            tree.links.new(rl.outputs["Image"], out.inputs[0])
            scene.compositing_node_group = tree
        else:
            scene.use_nodes = True
            tree = scene.node_tree
    return tree, compositor_output(tree), created


#: The node a compositor tree renders into (5.x: the group's output; 4.5: Composite).
COMPOSITOR_OUTPUT = 'NodeGroupOutput' if IS_5 else 'CompositorNodeComposite'


def compositor_output(tree):
    """The output node the compositor renders into, or None: the active one where a tree has
    several (5.x: ``is_active_output``; 4.5 does not expose the flag, so the active node of
    the tree when it is a Composite node, else the first, which 4.5 makes active by default)."""
    outs = [n for n in tree.nodes if n.bl_idname == COMPOSITOR_OUTPUT]
    if IS_5:
        return next((n for n in outs if n.is_active_output), outs[0] if outs else None)
    active = tree.nodes.active
    if active is not None and active in outs:
        return active
    return outs[0] if outs else None


def add_compositor_output(tree):
    """A new output node for a compositor tree that has none (5.x: with an Image
    output socket on the group's interface when it has no output yet)."""
    if IS_5 and not any(i.in_out == 'OUTPUT' for i in tree.interface.items_tree
                        if getattr(i, "item_type", 'SOCKET') == 'SOCKET'):
        tree.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
    return tree.nodes.new(COMPOSITOR_OUTPUT)


#: Node inputs that one Blender line has and the other has not: ``{(node type, input name):
#: whether this line's node has it}``. A definition marks such an input with a trailing ``?``
#: (``"Interpolation?"``); the builder sets it where this table says the node has it and
#: raises where the node disagrees, so a socket renamed in a later Blender fails loudly
#: instead of falling back to its default. On 5.x these inputs replaced 4.5's node
#: properties (Translate's and Map UV's interpolation and wrapping, Levels' channel).
OPTIONAL_INPUTS = {
    ("CompositorNodeTranslate", "Interpolation"): IS_5,
    ("CompositorNodeTranslate", "Extension X"): IS_5,
    ("CompositorNodeTranslate", "Extension Y"): IS_5,
    ("CompositorNodeMapUV", "Interpolation"): IS_5,
    ("CompositorNodeMapUV", "Extension X"): IS_5,
    ("CompositorNodeMapUV", "Extension Y"): IS_5,
    ("CompositorNodeDisplace", "Extension X"): IS_5,
    ("CompositorNodeDisplace", "Extension Y"): IS_5,
    ("CompositorNodeLevels", "Channel"): IS_5,
}


def has_optional_input(node_type, name):
    """Whether this line's ``node_type`` has the input ``name`` of :data:`OPTIONAL_INPUTS`.
    Raises KeyError for a pair the table does not list."""
    return OPTIONAL_INPUTS[(node_type, name)]


def for_this_line(blender_min=None, blender_max=None):
    """Whether this Blender is at least ``blender_min`` and below ``blender_max``
    (``[major, minor]`` each, or None)."""
    v = VERSION[:2]
    return (blender_min is None or v >= tuple(blender_min)) and \
        (blender_max is None or v < tuple(blender_max))


def render_pass(render_layers, name_5x, name_45):
    """A Render Layers node's output for a pass (5.x names its light passes
    "Diffuse Direct", 4.5 "DiffDir"), or None when the pass is off."""
    sock = render_layers.outputs.get(name_5x if IS_5 else name_45)
    return sock if sock is not None and sock.enabled else None


def sequencer_strips(scene):
    """The strip collection of ``scene``'s sequencer, made if needed (5.x: ``strips``,
    4.5: ``sequences``)."""
    ed = scene.sequence_editor or scene.sequence_editor_create()
    return ed.strips if hasattr(ed, "strips") else ed.sequences


def set_movie_output(image_settings):
    """Make the render output a movie (5.x: media type VIDEO first, then FFMPEG)."""
    if hasattr(image_settings, "media_type"):
        image_settings.media_type = 'VIDEO'
    image_settings.file_format = 'FFMPEG'


def alpha_over_sockets(node):
    """``(factor, background, foreground)`` inputs of a CompositorNodeAlphaOver
    (4.5: Fac, Image, Image_001; 5.x: Background, Foreground, Fac)."""
    ins = {s.identifier: s for s in node.inputs}
    if "Background" in ins:
        return ins["Fac"], ins["Background"], ins["Foreground"]
    return ins["Fac"], ins["Image"], ins["Image_001"]


# --------------------------------------------------------------------------
# Node trees of materials and worlds

def ensure_node_tree(idblock):
    """The shader node tree of a material, world or light, creating it if needed.

    On 4.5 a new material or world has no tree until ``use_nodes`` is set; on
    5.x the tree always exists and ``use_nodes`` is deprecated (removal in 6.0),
    so it is only touched when there is no tree yet.
    """
    if idblock.node_tree is None:
        idblock.use_nodes = True
    return idblock.node_tree


# --------------------------------------------------------------------------
# Animation: F-curves of an ID's action

def action_fcurves(idblock):
    """The F-curves animating ``idblock`` (an object, a shape-key block, ...).

    4.5 still offers the legacy ``action.fcurves``; 5.x only has layered actions,
    whose curves sit in the channelbag of the slot the ID uses.
    Returns a list (empty when the ID has no action).
    """
    ad = idblock.animation_data
    if ad is None or ad.action is None:
        return []
    if IS_5:
        from bpy_extras import anim_utils
        bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(ad.action.fcurves)


def set_keyframe_interpolation(idblock, interpolation='LINEAR'):
    """Set every keyframe of ``idblock``'s action to ``interpolation``. Returns the count."""
    n = 0
    for fc in action_fcurves(idblock):
        for kp in fc.keyframe_points:
            kp.interpolation = interpolation
            n += 1
        fc.update()
    return n


# --------------------------------------------------------------------------
# The gpu module outside a window (background mode, the bpy module)

def gpu_is_initialised():
    """Whether the ``gpu`` module can create textures, framebuffers and shaders now."""
    import gpu
    try:
        gpu.platform.backend_type_get()
    except SystemError:
        return False
    return True


def ensure_gpu():
    """Make the ``gpu`` module usable for offscreen drawing, or raise RuntimeError saying why.

    With a window the GPU is already initialised and nothing happens. In
    background mode 5.x offers ``gpu.init()``. 4.5 has no such call: its GPU
    module is initialised on first use by a render engine that needs it, so
    this renders one 4x4 Workbench frame of a temporary scene (about 0.3 s,
    once per process; the temporary scene, camera and object are removed).
    """
    import gpu
    if gpu_is_initialised():
        return
    if hasattr(gpu, "init"):
        try:
            gpu.init()
        except SystemError as exc:
            raise RuntimeError("gpu.init() failed: %s" % exc) from exc
    else:
        _init_gpu_by_workbench_render()
    if not gpu_is_initialised():
        raise RuntimeError("the gpu module is still not initialised (background mode, "
                           "Blender %s)" % bpy.app.version_string)


def gpu_start_needs_render():
    """True where :func:`ensure_gpu` starts the ``gpu`` module by rendering (4.5: no ``gpu.init``).

    A render cannot be started from inside a render (a ``frame_change_post``
    handler during an animation render, say), so callers there must start the
    GPU beforehand; 5.x can start it anywhere on the main thread.
    """
    import gpu
    return not hasattr(gpu, "init")


def _init_gpu_by_workbench_render():
    scene = bpy.data.scenes.new("~expressive_gpu_init")
    cam = bpy.data.cameras.new("~expressive_gpu_init")
    obj = bpy.data.objects.new("~expressive_gpu_init", cam)
    try:
        scene.collection.objects.link(obj)
        scene.camera = obj
        scene.render.engine = WORKBENCH
        scene.render.resolution_x = scene.render.resolution_y = 4
        scene.render.resolution_percentage = 100
        bpy.ops.render.render(scene=scene.name)
    except RuntimeError as exc:
        raise RuntimeError("could not initialise the GPU through a Workbench render: %s"
                           % exc) from exc
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.cameras.remove(cam)
        bpy.data.scenes.remove(scene)


# --------------------------------------------------------------------------
# Application handlers

def remove_handler_at_exit(handlers, fn):
    """Take ``fn`` out of the ``bpy.app.handlers`` list ``handlers`` when Python exits.

    bpy 4.5 used as a Python module never exits (it waits forever after the
    script) while any Python function is still in a handler list such as
    ``frame_change_post``, even one never called; bpy 5.x exits. A script
    that registers the add-on and does not unregister it would hang, so an
    ``atexit`` hook removes the handler first (it runs before bpy's own exit
    code). Harmless on every version. Returns the hook, for
    ``atexit.unregister``.
    """
    import atexit

    def _remove():
        try:
            while fn in handlers:
                handlers.remove(fn)
        except Exception:  # interpreter shutting down: nothing left to protect
            pass

    atexit.register(_remove)
    return _remove


def add_handlers(handlers, exit_hooks):
    """Append each ``(list_name, fn)`` of ``handlers`` to ``bpy.app.handlers.<list_name>``,
    with its :func:`remove_handler_at_exit` hook appended to ``exit_hooks``."""
    for list_name, fn in handlers:
        lst = getattr(bpy.app.handlers, list_name)
        lst.append(fn)
        exit_hooks.append(remove_handler_at_exit(lst, fn))


def remove_handlers(handlers, exit_hooks):
    """Undo :func:`add_handlers`: remove every function of the same module and
    name as one of ``handlers`` (also copies left by an earlier load of that
    module) and unregister the ``exit_hooks``."""
    import atexit
    for list_name, fn in handlers:
        lst = getattr(bpy.app.handlers, list_name)
        key = (getattr(fn, "__module__", None), getattr(fn, "__name__", None))
        for h in [h for h in lst
                  if (getattr(h, "__module__", None), getattr(h, "__name__", None)) == key]:
            lst.remove(h)
    while exit_hooks:
        atexit.unregister(exit_hooks.pop())


# --------------------------------------------------------------------------
# Grease Pencil (v3 on both lines)

def grease_pencil_data():
    """The ``bpy.data`` collection of Grease Pencil (v3) data blocks: 4.5 keeps
    the legacy GP (annotations) in ``bpy.data.grease_pencils`` and names the v3
    data ``grease_pencils_v3``; 5.x has v3 as ``bpy.data.grease_pencils`` (and
    annotations in ``bpy.data.annotations``). The v3 Python API itself
    (layers.new, frames.new, drawing.add_strokes, drawing.attributes, object
    type 'GREASEPENCIL') is the same on 4.5.15 and 5.2.3."""
    if hasattr(bpy.data, "grease_pencils_v3"):
        return bpy.data.grease_pencils_v3
    return bpy.data.grease_pencils


#: Object type of Grease Pencil (v3) objects, on 4.5 and 5.x alike.
GREASE_PENCIL_OBJECT = 'GREASEPENCIL'
