"""Set Up Expressive Compositing: put the compositor groups into a scene.

:func:`setup` enables the passes the groups read, then adds to the scene's
compositor tree (5.x ``compositing_node_group``, 4.5 ``scene.node_tree``;
made if there is none) one "Expressive Descriptor (Compositor)" node fed by
Render Layers, and one "Expressive Lines (Compositor)" node per enabled
line layer, chained just before the compositor's output: the single link
into the output now passes through the lines, so they are laid over the
user's finished image. No node of the user's is removed, moved or
rewired; our nodes carry the custom property :data:`NODE_KEY` and sit in
a frame labelled "Expressive", and a second set-up updates them in place.

A deferred shading style (``scene.expressive.deferred_style``, one of
:data:`DEFERRED_GROUPS`: a style on the render's own light passes) sits
before the lines, fed by the light passes that set-up turns on and by the
descriptor; :data:`DEFERRED_SETTINGS` says which scene settings drive it.

The line layers and the descriptor settings of the panel stay the only
copy of the settings: :func:`sync` writes them into the nodes (and
rebuilds a group when a build parameter changes: kind, samples, steps,
colour source). The add-on calls it whenever they change; the saved
.blend holds plain node values, so it renders the same on a machine where
the add-on is not installed.

:func:`check` says what stops or limits the compositor path in a scene,
as ``[(level, message)]`` with level 'ERROR' or 'WARNING'.
"""

import bpy

from ...core import descriptor as core_descriptor
from ...core import line_gather
from .. import compat
from ..descriptor import descriptor_frames
from . import groups

NODE_KEY = "expressive_compositor"
DEFERRED_GROUPS = {'RADIANCE_SCALING': "Expressive Radiance Scaling (Deferred)",
                   'MEAN_CURVATURE_CARTOON': "Expressive Mean Curvature Cartoon (Deferred)",
                   'XTOON': "Expressive X-Toon (Deferred)",
                   'MINIMAL': "Expressive Minimal (Deferred)",
                   'RELIEF_MAP': "Expressive Relief Map (Deferred)"}
#: The styles that read the light passes (the others read only Combined).
PASS_STYLES = ('RADIANCE_SCALING', 'XTOON', 'MINIMAL')
#: The styles that read images with Map UV: Blender 5.x only (4.5's Map UV has no bilinear read).
MAP_UV_STYLES = ('XTOON', 'MINIMAL', 'RELIEF_MAP')


def deferred_supported(style):
    """Whether the deferred form of ``style`` (a ``deferred_style`` key) runs on this Blender."""
    return style in DEFERRED_GROUPS and (compat.IS_5 or style not in MAP_UV_STYLES)


def deferred_label(style):
    """The style's name as the panel and the reports say it ("X-Toon")."""
    return DEFERRED_GROUPS[style][len("Expressive "):-len(" (Deferred)")]
#: Light passes of the deferred styles: (view layer flag, group input, Render Layers
#: output on 5.x, on 4.5). Engines without a pass (EEVEE: the Indirect ones) leave it at 0.
#: The styles add their change of the diffuse and glossy lobes to Combined, so the other
#: lobes (transmission, volume, emission, the world) stay as rendered without their passes.
LIGHT_PASSES = (
    ("use_pass_diffuse_direct", "Diffuse Direct", "DiffDir"),
    ("use_pass_diffuse_indirect", "Diffuse Indirect", "DiffInd"),
    ("use_pass_diffuse_color", "Diffuse Color", "DiffCol"),
    ("use_pass_glossy_direct", "Glossy Direct", "GlossDir"),
    ("use_pass_glossy_indirect", "Glossy Indirect", "GlossInd"),
    ("use_pass_glossy_color", "Glossy Color", "GlossCol"),
)
#: The passes a deferred style cannot work without (the others add up to Combined).
REQUIRED_LIGHT_PASSES = ("use_pass_diffuse_direct", "use_pass_diffuse_color",
                         "use_pass_glossy_direct", "use_pass_glossy_color")
#: The scene settings of each deferred style, in the panel's order, and the group
#: input each one sets (colours get an alpha of 1).
DEFERRED_SETTINGS = {
    'RADIANCE_SCALING': ("deferred_curvature_scale", "deferred_anisotropy",
                         "deferred_diffuse_strength", "deferred_diffuse_invariance",
                         "deferred_specular_strength", "deferred_specular_invariance"),
    'XTOON': ("deferred_curvature_scale", "deferred_reflections"),
    'MEAN_CURVATURE_CARTOON': ("deferred_curvature_scale", "deferred_contrast", "deferred_levels",
                               "deferred_sharpness"),
    'MINIMAL': ("deferred_curvature_scale", "deferred_threshold", "deferred_light_colour",
                "deferred_dark_colour"),
    'RELIEF_MAP': ("deferred_curvature_scale", "deferred_base_colour", "deferred_detail_colour"),
}
DEFERRED_INPUTS = {
    "deferred_curvature_scale": "Curvature Scale", "deferred_anisotropy": "Anisotropy",
    "deferred_diffuse_strength": "Diffuse Strength", "deferred_diffuse_invariance": "Diffuse Invariance",
    "deferred_specular_strength": "Specular Strength",
    "deferred_specular_invariance": "Specular Invariance", "deferred_contrast": "Contrast",
    "deferred_levels": "Levels", "deferred_sharpness": "Sharpness", "deferred_threshold": "Threshold",
    "deferred_light_colour": "Light Colour", "deferred_dark_colour": "Dark Colour",
    "deferred_base_colour": "Base Colour", "deferred_detail_colour": "Detail Colour",
    "deferred_reflections": "Reflections",
}
SCENE_KEY = "expressive_compositing"
FRAME_LABEL = "Expressive"


class SetupError(ValueError):
    """The scene cannot be set up; the message says why and what to do."""


# --------------------------------------------------------------------------
# what a scene needs


def render_layer(scene):
    """The view layer the compositor's Render Layers read by default."""
    return next((vl for vl in scene.view_layers if vl.use), scene.view_layers[0])


def check(scene, passes=True):
    """``[(level, message)]``: what stops ('ERROR') or limits ('WARNING') the
    compositor path in ``scene``. Passes are checked once the scene is set up
    and ``passes`` is true (set-up itself turns them on)."""
    out = []
    cam = scene.camera
    if cam is None:
        out.append(('ERROR', "The scene has no camera: the descriptor is computed in the "
                             "camera's space. Add a camera and make it the scene camera"))
    elif cam.type == 'CAMERA' and cam.data.type == 'PANO':
        out.append(('ERROR', "The scene camera %r is panoramic: the descriptor needs a "
                             "perspective or orthographic camera" % cam.name))
    if scene.render.use_border:
        out.append(('WARNING', "Render Region is on: the compositor sees only the region, so "
                               "lines are cut at its edge and the scale follows its height. "
                               "Turn Render Region off for final frames"))
    tree = compat.compositor_tree(scene)
    why = _linked(scene, tree)
    if why:
        out.append(('ERROR', why))
    if passes and is_set_up(scene):
        vl = read_layer(scene)
        missing = [name for name, on in (("Normal", vl.use_pass_normal), ("Z (Depth)", vl.use_pass_z))
                   if not on]
        if missing:
            out.append(('ERROR', "The %s pass%s of view layer %r %s off: the Expressive "
                                 "compositor nodes read %s. Run Set Up Expressive Compositing "
                                 "again, or enable %s in View Layer Properties > Passes" % (
                                     " and ".join(missing), "es" if len(missing) > 1 else "",
                                     vl.name, "are" if len(missing) > 1 else "is",
                                     "them" if len(missing) > 1 else "it",
                                     "them" if len(missing) > 1 else "it")))
    st = scene.expressive
    if st.deferred_style in MAP_UV_STYLES and not deferred_supported(st.deferred_style):
        label = deferred_label(st.deferred_style)
        out.append(('WARNING', "Blender %s: the deferred %s needs Blender 5.x (4.5's Map UV has "
                               "no bilinear read); use the %s material" % (
                                   bpy.app.version_string, label, label)))
    if passes and is_set_up(scene) and st.deferred_style in PASS_STYLES:
        vl = read_layer(scene)
        off = [name for flag, name, _ in LIGHT_PASSES if flag in REQUIRED_LIGHT_PASSES
               and not getattr(vl, flag)]
        if off:
            out.append(('ERROR', "The deferred %s reads the %s pass%s of view layer %r, which %s "
                                 "off: run Set Up Expressive Compositing again, or enable %s in "
                                 "View Layer Properties > Passes > Light" % (
                                     deferred_label(st.deferred_style), ", ".join(off),
                                     "es" if len(off) > 1 else "", vl.name,
                                     "are" if len(off) > 1 else "is", "them" if len(off) > 1 else "it")))

    if passes and is_set_up(scene) and denoises_passes(scene) and tree is not None \
            and not _ours(tree, "denoise"):
        out.append(('WARNING', "Cycles denoises the Combined image, but the deferred %s still "
                               "reads the noisy light passes: run Set Up Expressive Compositing "
                               "again so that it reads them through Denoise nodes"
                    % deferred_label(st.deferred_style)))
    if compat.normalise_engine(scene.render.engine) == 'CYCLES':
        out.append(('WARNING', "Cycles: the viewport compositor gets no render passes (Blender "
                               "shows them for EEVEE only), so the lines appear in final renders "
                               "(F12, Ctrl+F12, blender -b), not in the viewport"))
    layers = [l for l in scene.expressive.line_layers if l.enabled]
    if layers and not groups.lines_supported():
        out.append(('WARNING', "Blender %s: the compositor lines need Blender 5.x (4.5's "
                               "compositor has no bilinear displacement); the descriptor is set "
                               "up, and the lines stay on the Python stage (Render Lines)"
                    % bpy.app.version_string))
    for l in layers:
        for msg in layer_limits(l):
            out.append(('WARNING', "Layer %r: %s" % (l.name, msg)))
    st = scene.expressive
    if st.importance_mode == 'IMAGE' and st.importance_image is None:
        out.append(('WARNING', "Importance is Image but no image is chosen: every pixel is "
                               "diffused fully"))
    img = st.importance_image if st.importance_mode == 'IMAGE' else None
    if img is not None and img.packed_file is None:
        if img.source == 'GENERATED':
            out.append(('WARNING', "The importance image %r is not packed: a generated image is "
                                   "not saved with the .blend, so the saved file renders with no "
                                   "importance. Pack it (Image > Pack)" % img.name))
        else:
            out.append(('WARNING', "The importance image %r is not packed into the .blend (%s): a "
                                   "render machine without that file renders with no importance. "
                                   "Pack it (File > External Data > Pack Resources)"
                        % (img.name, img.filepath)))
    if is_set_up(scene):
        from ..pipeline import presets     # it imports this module
        for obj, label, why in presets.left_styles(scene):
            out.append(('WARNING', "Object %r keeps its %s material: %s" % (obj, label, why)))
    out.extend(tree_problems(scene, tree))
    return out


def tree_problems(scene, tree):
    """``[(level, message)]`` about the compositor tree of a set-up scene: shared with a
    scene that drives it, copies of our nodes, a chain that does not reach the output."""
    if tree is None or not is_set_up(scene):
        return []
    out = []
    other = driver(tree)
    if other is not None and other != scene:
        out.append(('WARNING', "The compositor tree %r is shared with scene %r, whose panel drives "
                               "its Expressive nodes: this scene renders with %r's settings, and "
                               "changes here do not reach the nodes. Give this scene its own tree "
                               "to set it up apart" % (tree.name, other.name, other.name)))
        return out
    n = len(copies(tree))
    if n:
        out.append(('WARNING', "%d cop%s of Expressive nodes (Shift+D) %s yours: the panel does not "
                               "drive %s, and set-up never reuses or removes %s"
                    % (n, "y" if n == 1 else "ies", "is" if n == 1 else "are",
                       "it" if n == 1 else "them", "it" if n == 1 else "them")))
    anchor = next(iter(_ours(tree, "chain_out")), None)
    res = compat.compositor_output(tree)
    if anchor is not None and res is not None and anchor not in _upstream(res):
        out.append(('WARNING', "The Expressive nodes do not reach the compositor's active output "
                               "%r: the render shows no lines. Link the Expressive reroute into "
                               "it, or run Set Up Expressive Compositing on a tree whose output "
                               "is free" % res.name))
    return out


def layer_limits(layer):
    """What the compositor group of ``layer`` draws differently from the
    Python stage (the Python stage stays the reference)."""
    out = []
    if layer.mode == 'airbrush':
        out.append("Airbrush weights are gathered from each pixel's own profile (no round line "
                   "ends)")
    if layer.footprint != 'disk':
        out.append("the %s footprint is drawn as a round brush" % layer.footprint.lower())
    if layer.min_length > line_gather.chain_reach(line_gather.MAX_LEVELS):
        out.append("Minimum Length counts at most %d px along a line in the compositor: longer "
                   "minimums act as %d px" % ((line_gather.chain_reach(line_gather.MAX_LEVELS),) * 2))
    if layer.min_length > 0 or layer.strong > layer.threshold:
        out.append("lines are followed pixel to pixel for Minimum Length and Strong (a line broken "
                   "by a gap over a pixel, or at a junction, is judged in pieces)")
    noisy = [n for n, v in (("colour jitter", layer.color_jitter), ("wobble", layer.wobble),
                            ("wobble rotation", layer.wobble_rotation)) if v > 0]
    if noisy:
        out.append("%s stay%s on the Python stage" % (", ".join(noisy), "s" if len(noisy) == 1 else ""))
    if layer.paper > 0 or layer.interruptions > 0:
        out.append("paper and interruptions use Blender's noise on the world-space Position pass: "
                   "the same kind of grain and breaks as the Python stage's, not the same ones, and "
                   "they slide on objects that move")
    return out


def is_set_up(scene):
    return bool(scene.get(SCENE_KEY))


# --------------------------------------------------------------------------
# settings -> node values


def _height_100(scene):
    return int(scene.render.resolution_y)


def _build_size(scene):
    """(width, height) the groups are built for: the render's size at its
    percentage, never below 100 % (a preview at 50 % asks the same levels
    for a quarter of the time; a 200 % render gets the levels it needs, so
    no frame size is silently under-diffused)."""
    f = max(1.0, scene.render.resolution_percentage / 100.0)
    return (max(1, int(round(scene.render.resolution_x * f))),
            max(1, int(round(scene.render.resolution_y * f))))


def _build_ratio(scene):
    """The build height (the groups' Reference Height) over the height at 100 %:
    what turns a size at 100 % into one at the Reference Height."""
    return _build_size(scene)[1] / float(_height_100(scene))


def descriptor_values(scene):
    """(build iterations, build shape (H, W), {input: value}) of the descriptor node."""
    settings = descriptor_frames.DescriptorSettings.from_scene(scene)
    W, H = _build_size(scene)
    settings.pixel_scale = _build_ratio(scene)
    steps = settings.iterations_for(H)
    return steps, (H, W), {"Foreshortening": settings.foreshortening, "Iterations": float(steps),
                           "Reference Height": float(H),
                           "Silhouette Threshold": core_descriptor.DEFAULT_SILHOUETTE_THRESHOLD,
                           "Crease Angle": core_descriptor.DEFAULT_CREASE_ANGLE}


def _linear(c):
    """Display sRGB (the panel's colours) to the compositor's scene-linear."""
    return [((v / 12.92) if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4) for v in c]


def _line_width(layer):
    """How wide (px at 100 %) a layer's lines reach across: the brush, or a
    pencil's ``2 line_gather.pencil_reach``."""
    if layer.mode == 'pencil':
        return 2.0 * line_gather.pencil_reach(layer.size, layer.pencil_sigma)
    return float(layer.size)


def uses_noise(scene, layer):
    """Whether a line layer draws paper or interruptions: either is above 0,
    or keyframed (a driver carries it to the node)."""
    if layer.paper > 0 or layer.interruptions > 0:
        return True
    paths = _animated_paths(scene)
    return any(layer.path_from_id(p) in paths for p in ("paper", "interruptions"))


def layer_values(scene, layer):
    """(build params, {input: value}) of one line layer's node."""
    spec = layer.to_spec()
    W, h = _build_size(scene)
    ratio = _build_ratio(scene)
    steps = spec.effective_iterations(h, ratio)
    colour = {'RENDER': "render", 'RAMP': "ramp"}.get(layer.color_source, "fixed")
    params = groups.lines_params(layer.kind, layer.samples, steps, colour, layer.mode, (h, W),
                                 min_length=float(layer.min_length) * ratio,
                                 size=_line_width(layer) * max(1.0, ratio),
                                 noise=uses_noise(scene, layer))
    ref = spec.reference_height
    values = {"Iterations": float(params["steps"]), "Reference Height": float(h),
              "Reference Ratio": ratio,
              "Threshold": float(spec.threshold) * ref,
              "Strong": max(float(spec.strong), float(spec.threshold)) * ref,
              "Minimum Length": float(layer.min_length) * ratio,
              "Size": float(layer.size) * ratio, "Colour": _linear(layer.color) + [1.0],
              "Ramp Low Colour": _linear(layer.ramp_low) + [1.0],
              "Ramp High Colour": _linear(layer.ramp_high) + [1.0],
              "Ramp Low": float(spec.threshold) * ref, "Ramp High": ref,
              "Opacity": float(layer.opacity), "Height Scale": ref,
              "Softness": float(layer.pencil_sigma) * ratio, "Interruptions": float(layer.interruptions),
              "Paper": float(layer.paper), "Noise Scale": float(layer.noise_scale),
              "Seed": float(layer.seed)}
    return params, values


def layer_drivers(scene, layer, index):
    """{input: (scene data path, factor)} of the line layer's plain numeric
    settings, for drivers where they are animated (see :func:`_set_inputs`).
    Settings that change the group's build (kind, samples, scale, colour
    source) and the colours (converted to scene-linear) are not driven: they
    take the value of the frame set-up last synced."""
    ref = layer.to_spec().reference_height
    ratio = _build_ratio(scene)
    base = "expressive.line_layers[%d]." % index
    return {"Size": (base + "size", ratio), "Opacity": (base + "opacity", 1.0),
            "Threshold": (base + "threshold", ref), "Ramp Low": (base + "threshold", ref),
            "Softness": (base + "pencil_sigma", ratio), "Interruptions": (base + "interruptions", 1.0),
            "Paper": (base + "paper", 1.0), "Noise Scale": (base + "noise_scale", 1.0),
            "Seed": (base + "seed", 1.0)}


# --------------------------------------------------------------------------
# the tree


#: Tree property: the names of the nodes this add-on made in the tree. A node is ours when it
#: carries :data:`NODE_KEY` *and* its name is listed: a copy of one of ours (Shift+D copies the
#: custom properties, not the name) is the user's node, never reused, rewired or removed.
NODES_KEY = "expressive_compositing_nodes"
#: Tree property: the scene whose panel drives the tree's Expressive nodes (a 5.x compositor
#: tree is an ID that several scenes can use; one of them drives it, see :func:`driver`).
OWNER_KEY = "expressive_compositing_scene"
#: Tree property: the settings signature (:func:`signature`) last written into the nodes. It
#: lives with the nodes, so undo, which restores both, never leaves them out of step.
SIGNATURE_KEY = "expressive_compositing_signature"
#: Scene property: what set-up turned on, so that :func:`remove` turns it off again.
CHANGED_KEY = "expressive_compositing_changed"


def _names(tree):
    names = tree.get(NODES_KEY)
    if names is None:               # a tree set up before nodes were listed: adopt them once
        return {n.name for n in tree.nodes if n.get(NODE_KEY)}
    return set(names)


def _ours(tree, role=None):
    names = _names(tree)
    return [n for n in tree.nodes if n.get(NODE_KEY) and n.name in names
            and (role is None or n.get(NODE_KEY) == role)]


def copies(tree):
    """Nodes that carry our key but are not ours: the user's copies (Shift+D) of our nodes."""
    names = _names(tree)
    return [n for n in tree.nodes if n.get(NODE_KEY) and n.name not in names]


def _new(tree, idname, role):
    """A new node of ours in ``tree``, listed under its (unique) name."""
    node = tree.nodes.new(idname)
    node[NODE_KEY] = role
    tree[NODES_KEY] = sorted(_names(tree) | {node.name})
    return node


def _remove_node(tree, node):
    name = node.name
    tree.nodes.remove(node)
    tree[NODES_KEY] = sorted(_names(tree) - {name})


def _frame(tree):
    fr = next((n for n in _ours(tree, "frame")), None)
    if fr is None:
        fr = _new(tree, 'NodeFrame', "frame")
        fr.label = FRAME_LABEL + " (made by Set Up Expressive Compositing; edit the layers in the Expressive panel)"
        fr.label_size = 14
    return fr


#: Marks the drivers set-up puts on node inputs (their variable's name).
DRIVER_VAR = "expressive_setting"


def _animated_paths(scene):
    """``{data path: F-curve}`` of ``scene``'s animated properties."""
    return {fc.data_path: fc for fc in compat.action_fcurves(scene)}


def _drive_input(sock, scene, source, factor):
    """A driver on ``sock`` that carries the F-curve ``source`` (a panel
    setting's animation) times ``factor``: its variable reads the scene's
    frame and its own F-curve holds the setting's keyframes, so the node
    input follows the animation on a stock render worker, where the add-on
    (and so the setting itself) does not exist. A simple expression: no
    Python runs at render time."""
    fc = sock.driver_add("default_value")
    drv = fc.driver
    drv.type = 'SCRIPTED'
    var = drv.variables[0] if len(drv.variables) else drv.variables.new()
    var.name = DRIVER_VAR
    var.type = 'SINGLE_PROP'
    var.targets[0].id_type = 'SCENE'
    var.targets[0].id = scene
    var.targets[0].data_path = "frame_current_final"
    drv.expression = DRIVER_VAR
    if not drv.is_simple_expression:        # cannot happen with this expression; say so loudly
        raise SetupError("the driver of %s is not a simple expression" % sock.name)
    for m in list(fc.modifiers):
        fc.modifiers.remove(m)
    pts = fc.keyframe_points
    while len(pts):
        pts.remove(pts[0])
    for k in source.keyframe_points:
        p = pts.insert(k.co[0], k.co[1] * factor, options={'FAST'})
        p.interpolation = k.interpolation
        p.easing = k.easing
        p.handle_left_type, p.handle_right_type = k.handle_left_type, k.handle_right_type
        p.handle_left = (k.handle_left[0], k.handle_left[1] * factor)
        p.handle_right = (k.handle_right[0], k.handle_right[1] * factor)
    fc.extrapolation = source.extrapolation
    fc.update()


def _our_driver(sock):
    tree = sock.id_data
    ad = tree.animation_data
    if ad is None:
        return None
    path = sock.path_from_id("default_value")
    for fc in ad.drivers:
        if fc.data_path == path and any(v.name == DRIVER_VAR for v in fc.driver.variables):
            return fc
    return None


def _set_inputs(node, values, drivers=None, scene=None):
    """Set ``node``'s inputs to ``values``; an input listed in ``drivers``
    ({input: (scene data path, factor)}) whose setting is animated gets a
    driver that carries the animation instead (and loses it when the setting
    is no longer animated)."""
    animated = _animated_paths(scene) if drivers and scene is not None else {}
    for name, v in values.items():
        sock = node.inputs.get(name)
        if sock is None:
            continue
        if drivers and name in drivers and not isinstance(v, list):
            path, factor = drivers[name]
            if path in animated:
                _drive_input(sock, scene, animated[path], factor)
                continue
            if _our_driver(sock) is not None:
                sock.driver_remove("default_value")
        if isinstance(v, list):
            if list(sock.default_value)[:len(v)] != v:
                sock.default_value = v
        elif sock.default_value != v:
            sock.default_value = v


def _walk(start, forward):
    """Every node reached from ``start`` along links, downstream (``forward``)
    or upstream, ``start`` not included unless a link leads back to it."""
    seen, todo = set(), list(start)
    while todo:
        n = todo.pop()
        for s in (n.outputs if forward else n.inputs):
            for link in s.links:
                m = link.to_node if forward else link.from_node
                if m not in seen:
                    seen.add(m)
                    todo.append(m)
    return seen


def _upstream(node):
    """Every node that feeds ``node``, directly or not."""
    return _walk([node] if node is not None else [], forward=False)


def _downstream(nodes):
    """Every node fed, directly or not, by one of ``nodes`` (``nodes`` included)."""
    return _walk(nodes, forward=True) | set(nodes)


def _find_render_layers(tree, out):
    """The Render Layers node our nodes read: the one linked into our descriptor, else the
    one that feeds the output (the user's), else any; None if the tree has none."""
    dnode = next(iter(_ours(tree, "descriptor")), None)
    if dnode is not None and dnode.inputs["Normal"].links:
        n = dnode.inputs["Normal"].links[0].from_node
        if n.bl_idname == 'CompositorNodeRLayers':
            return n
    upstream = _upstream(out)
    rls = [n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers']
    return next((n for n in rls if n in upstream), rls[0] if rls else None)


def _render_layers(tree, scene, out):
    """The Render Layers node our nodes read (see :func:`_find_render_layers`), or a new one of ours."""
    rl = _find_render_layers(tree, out)
    if rl is None:
        rl = _new(tree, 'CompositorNodeRLayers', "render_layers")
        rl.location = (-600, 300)
    return rl


def read_layer(scene, rl=None):
    """The view layer whose passes our nodes read: that of their Render Layers node (which
    may be any view layer, of any scene: a foreground/background comp), else
    :func:`render_layer`."""
    if rl is None:
        tree = compat.compositor_tree(scene)
        out = compat.compositor_output(tree) if tree is not None else None
        rl = _find_render_layers(tree, out) if tree is not None else None
    if rl is not None:
        src = rl.scene or scene
        vl = src.view_layers.get(rl.layer)
        if vl is not None:
            return vl
        return render_layer(src)
    return render_layer(scene)


def _flag_owner(vl, flag):
    """``(owner, attribute)`` of a pass flag: ``"cycles.x"`` is ``vl.cycles.x``."""
    if flag.startswith("cycles."):
        return getattr(vl, "cycles", None), flag[len("cycles."):]
    return vl, flag


def _enable_pass(scene, vl, flag):
    """Turn the pass ``flag`` of view layer ``vl`` on, noting it on ``scene`` for :func:`remove`."""
    owner, attr = _flag_owner(vl, flag)
    if owner is None or not hasattr(owner, attr) or getattr(owner, attr):
        return
    setattr(owner, attr, True)
    _note(scene, "passes", [vl.id_data.name, vl.name, flag])


def _note(scene, kind, item):
    changed = scene.get(CHANGED_KEY)
    changed = changed.to_dict() if changed is not None else {}
    items = [list(i) for i in changed.get(kind, [])]
    if list(item) not in items:
        items.append(list(item))
    changed[kind] = items
    scene[CHANGED_KEY] = changed


def _output(tree):
    out = compat.compositor_output(tree)
    if out is None:
        out = compat.add_compositor_output(tree)
        out[NODE_KEY] = "output"
        tree[NODES_KEY] = sorted(_names(tree) | {out.name})
    return out


def driver(tree):
    """The scene that drives ``tree``'s Expressive nodes: the one that set it up, while it
    still uses the tree and is set up; None when no scene does."""
    owner = tree.get(OWNER_KEY)
    if isinstance(owner, bpy.types.Scene) and is_set_up(owner) and compat.compositor_tree(owner) == tree:
        return owner
    return None


def sharing(scene):
    """The other scenes that use ``scene``'s compositor tree (5.x: a tree is an ID)."""
    tree = compat.compositor_tree(scene)
    if tree is None:
        return []
    return [s for s in bpy.data.scenes if s != scene and compat.compositor_tree(s) == tree]


def _linked(scene, tree):
    """Why ``scene`` (or its tree) cannot be edited here, or None."""
    for what, idb in (("scene", scene), ("compositor tree", tree)):
        if idb is not None and idb.library is not None:
            return ("The %s %r is linked from %s: it can only be changed in that file. Set it up "
                    "there, or make it local first (Outliner > Blender File > right-click > Make Local)"
                    % (what, idb.name, idb.library.filepath))
    return None


def setup(scene):
    """Set the scene up (see the module docstring). Returns a dict: ``tree``,
    ``descriptor`` (node), ``lines`` (nodes), ``created`` (whether the tree is
    new), ``views`` (3D views whose viewport compositor was turned on),
    ``moved`` (``[(object name, style)]``: screen-space material styles moved
    to the scene's deferred style, ``presets.adopt_styles``) and
    ``warnings``. Raises :class:`SetupError` on a scene that cannot work, before
    anything is changed."""
    errors = [m for level, m in check(scene, passes=False) if level == 'ERROR']
    tree = compat.compositor_tree(scene)
    why = _linked(scene, tree)
    if why:
        errors.insert(0, why)
    if tree is not None:
        other = driver(tree)
        if other is not None and other != scene:
            errors.insert(0, "This scene's compositor tree %r is also used by scene %r, whose panel "
                             "drives its Expressive nodes (one scene drives a tree, so neither "
                             "overwrites the other's settings). Set up from scene %r, or give this "
                             "scene a compositor tree of its own (Compositor > New)"
                             % (tree.name, other.name, other.name))
    if errors:
        raise SetupError(errors[0])
    tree, out, created = compat.ensure_compositor_tree(scene)
    if out is None:
        out = _output(tree)
    rl = _render_layers(tree, scene, out)
    vl = read_layer(scene, rl)
    why = _linked(vl.id_data, None)
    if why:
        raise SetupError("Render Layers %r reads view layer %r of another scene: %s"
                         % (rl.name, vl.name, why))
    _enable_pass(scene, vl, "use_pass_normal")
    _enable_pass(scene, vl, "use_pass_z")
    from ..pipeline import presets     # it imports this module
    moved = presets.adopt_styles(scene)
    result = _sync(scene, tree, out, rl)
    result["moved"] = moved
    tree[OWNER_KEY] = scene
    scene[SCENE_KEY] = 1            # set up only once the nodes are all in
    tree[SIGNATURE_KEY] = signature(scene)
    result["created"] = created
    result["views"], result["views_off"] = enable_viewport_compositor(scene)
    result["warnings"] = [m for level, m in check(scene) if level == 'WARNING']
    return result


def sync(scene, tree=None, out=None, rl=None):
    """Write the panel's settings into our nodes (adding, rebuilding or
    removing our own nodes as the layers require). Cheap when nothing
    changed. Returns ``{"tree", "descriptor", "lines"}``, or None when the
    scene is not set up, its tree is linked, or another scene drives it."""
    if not is_set_up(scene):
        return None
    tree = tree or compat.compositor_tree(scene)
    if tree is None or tree.library is not None or scene.library is not None:
        return None
    if driver(tree) != scene:
        return None
    out = out or _output(tree)
    rl = rl or _render_layers(tree, scene, out)
    result = _sync(scene, tree, out, rl)
    tree[SIGNATURE_KEY] = signature(scene)
    return result


def signature(scene):
    """What the nodes hold of ``scene``'s settings (descriptor, importance, deferred style,
    line layers, render height), as a string: equal signatures, equal node values."""
    st = scene.expressive
    parts = [st.foreshortening, st.iterations, st.descriptor_scale, scene.render.resolution_y,
             scene.render.resolution_x, max(100, scene.render.resolution_percentage),
             st.importance_mode, st.focus_distance, st.focus_falloff,
             st.importance_image.name if st.importance_image else None,
             st.deferred_style, sorted(deferred_values(st).items()), denoises_passes(scene),
             sorted((p, tuple(tuple(k.co) for k in fc.keyframe_points))
                    for p, fc in _animated_paths(scene).items() if p.startswith("expressive."))]
    for l in st.line_layers:
        parts.append(tuple(tuple(v) if hasattr(v, "__len__") and not isinstance(v, str) else v
                           for v in (getattr(l, f) for f in LAYER_FIELDS)))
    return repr(parts)


#: The line layer settings the nodes hold (the signature reads them).
LAYER_FIELDS = ("enabled", "kind", "iterations", "relative_scale", "samples", "size", "threshold",
                "height_scale", "color_source", "color", "ramp_low", "ramp_high", "opacity", "mode",
                "pencil_sigma", "paper", "interruptions", "noise_scale", "seed", "strong",
                "min_length")


def _chain(tree):
    """Our chain before the output, in order: the deferred node, then the lines nodes."""
    styled = next(iter(_ours(tree, "deferred")), None)
    lines = sorted(_ours(tree, "lines"), key=lambda n: n.get("expressive_layer", 0))
    return ([styled] if styled is not None else []) + lines


def _chain_ends(tree, rl):
    """``(source, exit)``: the socket our chain reads (what feeds its first node; Render Layers'
    Image when nothing does, or when that would come from the chain itself or after it: a
    cycle), and the chain's exit node (the last node of the chain, else its exit reroute)."""
    chain = _chain(tree)
    anchor = next(iter(_ours(tree, "chain_out")), None)
    head = chain[0] if chain else anchor
    src = None
    if head is not None:
        first_in = head.inputs["Image"] if head is not anchor else head.inputs[0]
        if first_in.links:
            src = first_in.links[0].from_socket
    after = _downstream(chain + ([anchor] if anchor is not None else []))
    if src is None or src.node in after:
        src = rl.outputs["Image"] if rl is not None else None
    return src, (chain[-1] if chain else anchor)


def _exit_socket(node):
    return node.outputs["Image"] if node.bl_idname != 'NodeReroute' else node.outputs[0]


def _consumers(tree, tail, chain):
    """The input sockets our chain's exit feeds outside the chain: the exit reroute, and the
    user's nodes put after our chain. A sync moves them to the new exit, never bypasses them."""
    if tail is None:
        return []
    return [l.to_socket for l in _exit_socket(tail).links if l.to_node not in chain]


def _anchor(tree, out, frame, source):
    """Our exit reroute, made at the first set-up (or in a tree set up before there was one):
    it takes the place of the link into ``out``, or of the links out of an older chain."""
    anchor = next(iter(_ours(tree, "chain_out")), None)
    if anchor is not None:
        if not anchor.outputs[0].links and not out.inputs[0].links:
            tree.links.new(anchor.outputs[0], out.inputs[0])     # an empty output: nothing lost
        return anchor
    old = _chain(tree)
    targets = [l.to_socket for l in _exit_socket(old[-1]).links] if old else [out.inputs[0]]
    anchor = _new(tree, 'NodeReroute', "chain_out")
    anchor.label = "Expressive"
    anchor.location = (out.location.x - 120, out.location.y - 60)
    feed = _exit_socket(old[-1]) if old else (out.inputs[0].links[0].from_socket
                                              if out.inputs[0].links else source)
    if feed is not None:
        tree.links.new(feed, anchor.inputs[0])
    for sock in targets:
        tree.links.new(anchor.outputs[0], sock)
    if not anchor.outputs[0].links and not out.inputs[0].links:
        tree.links.new(anchor.outputs[0], out.inputs[0])
    return anchor


def _sync(scene, tree, out, rl):
    frame = _frame(tree)
    anchor = _anchor(tree, out, frame, rl.outputs["Image"])

    steps, shape, dvalues = descriptor_values(scene)
    dnode = next(iter(_ours(tree, "descriptor")), None)
    if dnode is None:
        dnode = _new(tree, 'CompositorNodeGroup', "descriptor")
        dnode.parent = frame
        dnode.location = (rl.location.x + 300, rl.location.y - 400)
    want = groups.descriptor_params(steps, shape)
    if dnode.node_tree is None or _params_of(dnode.node_tree) != want:
        _use_group(tree, dnode, groups.ensure_descriptor_group(steps, shape))
    dnode.label = "Expressive Descriptor"
    _link(tree, rl.outputs["Normal"], dnode.inputs["Normal"])
    _link(tree, rl.outputs["Depth"], dnode.inputs["Depth"])
    _set_inputs(dnode, dvalues, {"Foreshortening": ("expressive.foreshortening", 1.0)}, scene)
    _importance(scene, tree, frame, rl, dnode)

    # the deferred style and the chain of line nodes, between what fed the output and our exit
    # reroute; what the chain's exit fed (the reroute, or your nodes put after the chain) is
    # moved to the new exit, never bypassed
    chain = _chain(tree)
    source, tail = _chain_ends(tree, rl)
    consumers = _consumers(tree, tail, chain) if chain else [anchor.inputs[0]]
    old = [n for n in chain if n.get(NODE_KEY) == "lines"]
    styled = chain[0] if chain and chain[0].get(NODE_KEY) == "deferred" else None
    source = _deferred(scene, tree, frame, rl, dnode, styled, source, out)
    layers = ([l for l in scene.expressive.line_layers if l.enabled]
              if groups.lines_supported() else [])
    nodes = []
    for i, layer in enumerate(layers):
        node = old[i] if i < len(old) else None
        if node is None:
            node = _new(tree, 'CompositorNodeGroup', "lines")
            node.parent = frame
        node["expressive_layer"] = i
        params, values = layer_values(scene, layer)
        if node.node_tree is None or _params_of(node.node_tree) != params:
            _use_group(tree, node, groups.lines_group(params))
        node.label = "Expressive Lines: %s" % layer.name
        node.location = (out.location.x - 260 * (len(layers) - i) - 40, out.location.y - 500)
        _set_inputs(node, values, layer_drivers(scene, layer, i), scene)
        d = dnode.outputs
        for name in ("k1", "k2", "Direction 1", "Mean", "Conductance", "Silhouette", "Valid"):
            _link(tree, d[name], node.inputs[name])
        _link(tree, rl.outputs["Depth"], node.inputs["Depth"])
        _link(tree, rl.outputs["Normal"], node.inputs["Normal"])
        if params["noise"]:
            _enable_pass(scene, read_layer(scene, rl), "use_pass_position")
            pos = rl.outputs.get("Position")
            if pos is not None:
                _link(tree, pos, node.inputs["Position"])
        nodes.append(node)
    for node in old[len(layers):]:          # ours only: layers removed or disabled
        _remove_node(tree, node)
    prev = source
    for node in nodes:
        _link(tree, prev, node.inputs["Image"])
        prev = node.outputs["Image"]
    for sock in consumers:
        _link(tree, prev, sock)
    return {"tree": tree, "descriptor": dnode, "lines": nodes,
            "deferred": next(iter(_ours(tree, "deferred")), None)}


#: The light passes a denoised frame's deferred style reads through Denoise nodes (the
#: colour passes are albedos: nearly free of noise).
DENOISED_PASSES = ("Diffuse Direct", "Diffuse Indirect", "Glossy Direct", "Glossy Indirect")


def denoises_passes(scene):
    """Whether the deferred style reads its light passes through Denoise nodes: a
    Cycles render that denoises its frame, with a style that reads light passes."""
    return (compat.normalise_engine(scene.render.engine) == 'CYCLES'
            and bool(getattr(scene.cycles, "use_denoising", False))
            and scene.expressive.deferred_style in PASS_STYLES)


def _deferred(scene, tree, frame, rl, dnode, node, source, out):
    """The scene's deferred style node between ``source`` and the lines (made,
    updated or removed, ours only). Returns what the lines read."""
    from ..nodes import node_builder
    st = scene.expressive
    name = DEFERRED_GROUPS.get(st.deferred_style)
    if name is None or not deferred_supported(st.deferred_style):
        for n in ([node] if node is not None else []) + _ours(tree, "denoise"):
            _remove_node(tree, n)
        return source              # 4.5's Map UV has no bilinear read: reported by check()
    if st.deferred_style in PASS_STYLES:       # the light passes it reads (also when the
        vl = read_layer(scene, rl)              # panel switches to it after set-up)
        for flag, _, _ in LIGHT_PASSES:
            _enable_pass(scene, vl, flag)
    if st.deferred_style in MAP_UV_STYLES:
        from ..shading import relief_maps
        relief_maps.relief_map_image()
        relief_maps.xtoon_image()
    if node is None or node.node_tree is None or node.node_tree.get(node_builder.NAME_KEY) != name:
        if node is None:
            node = _new(tree, 'CompositorNodeGroup', "deferred")
            node.parent = frame
        _use_group(tree, node, node_builder.ensure_group(name))
    if st.deferred_style in MAP_UV_STYLES:
        relief_maps.sync_deferred_images()     # the map the material styles read
    node.label = name
    node.location = (out.location.x - 260 * (len(_ours(tree, "lines")) + 1) - 40, out.location.y - 250)
    _link(tree, source, node.inputs["Image"])
    _link(tree, rl.outputs["Image"], node.inputs["Combined"])
    denoise = denoises_passes(scene)
    if denoise:
        _enable_pass(scene, read_layer(scene, rl), "cycles.denoising_store_passes")
    albedo, normal = rl.outputs.get("Denoising Albedo"), rl.outputs.get("Denoising Normal")
    denoisers = {n.get("expressive_pass"): n for n in _ours(tree, "denoise")}
    for i, (_, name5, name4) in enumerate(LIGHT_PASSES):
        if node.inputs.get(name5) is None:
            continue
        sock = compat.render_pass(rl, name5, name4)
        dn = denoisers.pop(name5, None)
        if sock is not None and denoise and name5 in DENOISED_PASSES and albedo is not None \
                and albedo.enabled and normal is not None and normal.enabled:
            if dn is None:
                dn = _new(tree, 'CompositorNodeDenoise', "denoise")
                dn["expressive_pass"] = name5
                dn.parent = frame
            dn.label = "Expressive Denoise: %s" % name5
            dn.location = (node.location.x - 220, node.location.y - 160 * i)
            _link(tree, sock, dn.inputs["Image"])
            _link(tree, albedo, dn.inputs["Albedo"])
            _link(tree, normal, dn.inputs["Normal"])
            _link(tree, dn.outputs[0], node.inputs[name5])
        elif sock is not None:
            if dn is not None:
                _remove_node(tree, dn)
            _link(tree, sock, node.inputs[name5])
        else:
            if dn is not None:
                _remove_node(tree, dn)
            for link in list(node.inputs[name5].links):
                tree.links.remove(link)
    for dn in denoisers.values():          # passes no longer read
        _remove_node(tree, dn)
    for name in ("Mean", "k1", "k2", "Direction 1", "Valid"):
        if node.inputs.get(name) is not None:
            _link(tree, dnode.outputs[name], node.inputs[name])
    _set_inputs(node, deferred_values(st), {DEFERRED_INPUTS[p]: ("expressive." + p, 1.0)
                                            for p in DEFERRED_SETTINGS.get(st.deferred_style, ())},
                scene)
    return node.outputs["Image"]


def deferred_values(st):
    """``{group input: value}`` of the scene settings ``st`` (``scene.expressive``)
    for its deferred style (:data:`DEFERRED_SETTINGS`)."""
    out = {}
    for prop in DEFERRED_SETTINGS.get(st.deferred_style, ()):
        v = getattr(st, prop)
        out[DEFERRED_INPUTS[prop]] = list(v) + [1.0] if hasattr(v, "__len__") else float(v)
    return out


IMPORTANCE_GROUP = "Expressive Importance From Depth (Compositor)"


def _importance(scene, tree, frame, rl, dnode):
    """The descriptor's Importance input from the panel's mode: a focus-depth
    group (Focus Distance), the red channel of an image (Image), or nothing."""
    from ..nodes import node_builder
    st = scene.expressive
    mode = st.importance_mode if not (st.importance_mode == 'IMAGE' and st.importance_image is None) \
        else 'NONE'
    for n in _ours(tree):
        if n.get(NODE_KEY, "").startswith("importance") and \
                not n.get(NODE_KEY).startswith("importance_" + mode):
            _remove_node(tree, n)
    sock = dnode.inputs["Importance"]
    if mode == 'NONE':
        for link in list(sock.links):
            tree.links.remove(link)
        sock.default_value = 1.0
        return
    role = "importance_" + mode
    node = next(iter(_ours(tree, role)), None)
    if node is None:
        if mode == 'DEPTH':
            node = _new(tree, 'CompositorNodeGroup', role)
            node.node_tree = node_builder.ensure_group(IMPORTANCE_GROUP)
        else:
            node = _new(tree, 'CompositorNodeImage', role)
        node.parent = frame
        node.location = (dnode.location.x - 250, dnode.location.y - 250)
    if mode == 'DEPTH':
        node.label = "Expressive Importance"
        _link(tree, rl.outputs["Depth"], node.inputs["Depth"])
        _set_inputs(node, {"Focus Distance": float(st.focus_distance), "Falloff": float(st.focus_falloff)},
                    {"Focus Distance": ("expressive.focus_distance", 1.0),
                     "Falloff": ("expressive.focus_falloff", 1.0)}, scene)
        _link(tree, node.outputs["Importance"], sock)
    else:
        if node.image != st.importance_image:
            node.image = st.importance_image
        sep = next(iter(_ours(tree, "importance_IMAGE_red")), None)
        if sep is None:
            sep = _new(tree, 'CompositorNodeSeparateColor', "importance_IMAGE_red")
            sep.parent = frame
            sep.location = (node.location.x + 150, node.location.y)
        _link(tree, node.outputs["Image"], sep.inputs[0])
        _link(tree, sep.outputs["Red"], sock)


def _params_of(tree):
    import json
    from ..nodes import node_builder
    try:
        return json.loads(tree.get(node_builder.PARAMS_KEY, "{}"))
    except ValueError:
        return None


def _use_group(tree, node, group):
    """Give our group node ``node`` the tree ``group``, first taking out the links into
    it: Blender keeps a group node's input links by position when its tree changes, so
    a link would land on whatever input now has that position (another style's
    Contrast fed by the last one's k2). The caller links what the new tree reads."""
    for sock in node.inputs:
        for link in list(sock.links):
            tree.links.remove(link)
    node.node_tree = group


def _link(tree, src, dst):
    if dst.links and dst.links[0].from_socket == src:
        return
    tree.links.new(src, dst)


def _views():
    wm = bpy.context.window_manager
    for win in (wm.windows if wm else []):
        for a, area in enumerate(win.screen.areas):
            if area.type != 'VIEW_3D':
                continue
            for space in area.spaces:
                if space.type == 'VIEW_3D':
                    yield "%s/%d" % (win.screen.name, a), space


def view_gets_passes(scene, space):
    """Whether a 3D view's viewport compositor receives render passes: only
    EEVEE gives them (Blender's manual: for other engines the passes are
    empty), so Material Preview, or Rendered with EEVEE as the engine."""
    kind = space.shading.type
    return kind == 'MATERIAL' or (kind == 'RENDERED' and scene is not None
                                  and scene.render.engine == compat.EEVEE)


#: Why a view was left without the viewport compositor (the operator's report, the panel).
NO_PASSES_WHY = ("the viewport compositor gets render passes only from EEVEE: switch the view to "
                 "Material Preview (or Rendered with EEVEE) and run Set Up again to see the lines "
                 "live; every final render (F12, farms) has them")


def enable_viewport_compositor(scene=None):
    """Turn the viewport compositor on in the open 3D views that give it
    passes (:func:`view_gets_passes`), noting on ``scene`` what each was for
    :func:`remove`. A view that gets no passes (Solid, Cycles) is left as it
    is: our nodes would run there on empty passes, at every redraw, for
    nothing. Returns (views turned on, views left off)."""
    n = off = 0
    for key, space in _views():
        if not view_gets_passes(scene, space):
            off += space.shading.use_compositor != 'ALWAYS'
            continue
        if space.shading.use_compositor != 'ALWAYS':
            if scene is not None:
                _note(scene, "views", [key, space.shading.use_compositor])
            space.shading.use_compositor = 'ALWAYS'
            n += 1
    return n, off


def cycles_views(scene):
    """Open 3D views that show Cycles (Rendered) with the viewport compositor on:
    it gets no passes there, so it draws no lines (the panel says so)."""
    return [key for key, space in _views()
            if space.shading.type == 'RENDERED' and scene.render.engine != compat.EEVEE
            and space.shading.use_compositor != 'DISABLED']


def _pass_in_use(tree, flag):
    """Whether a node of the user's reads the pass of ``flag`` from a Render Layers node."""
    names = {"use_pass_normal": ("Normal",), "use_pass_z": ("Depth",),
             "use_pass_position": ("Position",),
             "cycles.denoising_store_passes": ("Denoising Normal", "Denoising Albedo")}
    names.update({f: (n5, n4) for f, n5, n4 in LIGHT_PASSES})
    ours = set(_ours(tree)) if tree is not None else set()
    for rl in (n for n in (tree.nodes if tree is not None else []) if n.bl_idname == 'CompositorNodeRLayers'):
        for name in names.get(flag, ()):
            sock = rl.outputs.get(name)
            if sock is not None and any(l.to_node not in ours for l in sock.links):
                return True
    return False


def remove(scene):
    """Take our nodes out again (the user's nodes and links stay), give what our chain fed
    (the output, your nodes after it) back what fed the chain, and turn off the passes and
    viewport compositors that set-up turned on (a pass your own nodes read stays on).
    Raises :class:`SetupError` for a linked scene or tree. A scene that shares a tree
    another scene drives is only marked as not set up: the other scene's nodes stay."""
    tree = compat.compositor_tree(scene)
    why = _linked(scene, tree)
    if why:
        raise SetupError(why)
    if tree is not None and driver(tree) in (scene, None):
        rl = _find_render_layers(tree, compat.compositor_output(tree))
        src, _ = _chain_ends(tree, rl)
        chain = _chain(tree)
        anchor = next(iter(_ours(tree, "chain_out")), None)
        tail = chain[-1] if chain else None
        feeds = []                          # (what the socket gets, socket)
        if anchor is not None:              # your nodes between our chain and the reroute stay
            got = anchor.inputs[0].links[0].from_socket if anchor.inputs[0].links else None
            got = got if got is not None and got.node not in chain else src
            feeds += [(got, l.to_socket) for l in anchor.outputs[0].links]
        if tail is not None:
            feeds += [(src, s) for s in _consumers(tree, tail, chain) if s.node != anchor]
        for got, sock in feeds:
            if got is not None:
                tree.links.new(got, sock)
        for flag_scene, vl_name, flag in [tuple(i) for i in
                                          (scene.get(CHANGED_KEY) or {}).get("passes", [])]:
            sc = bpy.data.scenes.get(flag_scene)
            vl = sc.view_layers.get(vl_name) if sc is not None else None
            owner, attr = _flag_owner(vl, flag) if vl is not None else (None, flag)
            if owner is not None and getattr(owner, attr, False) and not _pass_in_use(tree, flag):
                setattr(owner, attr, False)
        for n in _ours(tree):
            if n.get(NODE_KEY) not in ("output", "render_layers"):
                _remove_node(tree, n)
        for key in (NODES_KEY, OWNER_KEY, SIGNATURE_KEY):
            if key in tree and key != NODES_KEY:
                del tree[key]
    views = dict((tuple(i) for i in (scene.get(CHANGED_KEY) or {}).get("views", [])))
    for key, space in _views():
        if key in views and space.shading.use_compositor == 'ALWAYS':
            space.shading.use_compositor = views[key]
    for key in (SCENE_KEY, CHANGED_KEY):
        if key in scene:
            del scene[key]
