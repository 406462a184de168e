"""Set Up Expressive Compositing never breaks a user's compositor (issue 20):
no cycle, nodes after our chain kept, the right view layer's passes, undo,
a tree shared by two scenes, copied nodes, several outputs, linked data,
and what set-up turned on turned off again.

Each test builds the chain both Blender lines can build: the deferred
radiance scaling node (4.5 and 5.x) and, on 5.x, line nodes after it.
"""

import os
import subprocess
import sys
import textwrap

import pytest

bpy = pytest.importorskip("bpy")

from bpy_scenes import add_camera, add_light, add_sphere, reset  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import groups, live, setup  # noqa: E402

pytestmark = pytest.mark.usefixtures("registered")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
LINES = groups.lines_supported()


def _scene(layers=1, name=None):
    sc = reset()
    if name:
        sc.name = name
    _populate(sc, layers)
    return sc


def _populate(sc, layers=1):
    add_camera(sc, 'ORTHO')
    add_sphere(sc)
    add_light(sc)
    sc.render.engine = 'CYCLES'
    sc.render.resolution_x, sc.render.resolution_y = 64, 48
    sc.render.resolution_percentage = 100
    sc.expressive.deferred_style = 'RADIANCE_SCALING'
    for i in range(layers):
        layer = sc.expressive.line_layers.add()
        layer.name = "Layer %d" % i
        layer.kind = 'contour'
    return sc


def _user_tree(sc):
    """Render Layers -> My Glare -> output, and a File Output on the side."""
    tree, out, _ = compat.ensure_compositor_tree(sc)
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    glare = tree.nodes.new('CompositorNodeGlare')
    glare.name = "My Glare"
    fo = tree.nodes.new('CompositorNodeOutputFile')
    fo.name = "My File Output"
    tree.links.new(rl.outputs["Image"], glare.inputs[0])
    tree.links.new(glare.outputs[0], out.inputs[0])
    tree.links.new(rl.outputs["Image"], fo.inputs[0])
    return tree, out, rl


def _ours(tree, role):
    return [n for n in tree.nodes if n.get(setup.NODE_KEY) == role]


def _chain(tree):
    """Our chain, in order (deferred, then lines by layer)."""
    lines = sorted(_ours(tree, "lines"), key=lambda n: n["expressive_layer"])
    return _ours(tree, "deferred") + lines


def _upstream(node):
    seen, todo = set(), [node]
    while todo:
        n = todo.pop()
        for s in n.inputs:
            for link in s.links:
                if link.from_node.name not in seen:
                    seen.add(link.from_node.name)
                    todo.append(link.from_node)
    return seen


def _has_cycle(tree):
    state = {}

    def visit(n):
        state[n.name] = 1
        for s in n.outputs:
            for link in s.links:
                m = link.to_node
                if state.get(m.name) == 1 or (m.name not in state and visit(m)):
                    return True
        state[n.name] = 2
        return False
    return any(n.name not in state and visit(n) for n in tree.nodes)


def _links(tree):
    return {(l.from_node.name, l.from_socket.identifier, l.to_node.name, l.to_socket.identifier)
            for l in tree.links}


def _change_panel(sc):
    """A panel change that every line syncs: the deferred style's curvature scale, and on
    5.x a further line layer (so the chain's last node changes)."""
    sc.expressive.deferred_curvature_scale += 0.5
    if LINES:
        layer = sc.expressive.line_layers.add()
        layer.name = "Added"
        layer.kind = 'ridge'


# --------------------------------------------------------------------------
# 1. the cycle


def test_chain_whose_feeder_was_deleted_reads_render_layers_and_makes_no_cycle():
    sc = _scene()
    tree, out, rl = _user_tree(sc)
    setup.setup(sc)
    tree.nodes.remove(tree.nodes["My Glare"])         # the node that fed our chain
    _change_panel(sc)
    assert live.refresh(sc)
    live.refresh(sc)
    assert not _has_cycle(tree)
    assert all(l.is_valid for l in tree.links
               if l.from_node.get(setup.NODE_KEY) or l.to_node.get(setup.NODE_KEY))
    head = _chain(tree)[0]
    assert head.inputs["Image"].links[0].from_node == rl
    assert _chain(tree)[-1].name in _upstream(out)


# --------------------------------------------------------------------------
# 2. a node after our chain


@pytest.mark.parametrize("where", ["after the last node", "before the output"])
def test_node_after_our_chain_survives_a_sync(where):
    sc = _scene()
    tree, out, rl = _user_tree(sc)
    setup.setup(sc)
    after = tree.nodes.new('CompositorNodeBrightContrast')
    after.name = "My Grade"
    if where == "after the last node":
        src = _chain(tree)[-1].outputs["Image"]
        targets = [l.to_socket for l in src.links]
        for sock in targets:
            tree.links.new(after.outputs[0], sock)
    else:
        src = out.inputs[0].links[0].from_socket
        tree.links.new(after.outputs[0], out.inputs[0])
    tree.links.new(src, after.inputs[0])
    _change_panel(sc)
    assert live.refresh(sc)
    setup.setup(sc)                                   # and a second set-up
    assert "My Grade" in _upstream(out), "the user's node after our chain was bypassed"
    assert _chain(tree)[-1].name in _upstream(tree.nodes["My Grade"])
    assert "My Glare" in _upstream(_chain(tree)[0])
    # removing our nodes gives the user's node what fed the chain
    setup.remove(sc)
    assert after.inputs[0].links[0].from_node.name == "My Glare"
    assert "My Grade" in _upstream(out)


# --------------------------------------------------------------------------
# 3. a foreground/background comp


def test_passes_are_turned_on_in_the_view_layer_our_nodes_read():
    sc = _scene()
    bg = sc.view_layers[0]
    bg.name = "Background"
    fg = sc.view_layers.new("Foreground")
    for vl in (bg, fg):
        vl.use_pass_normal = vl.use_pass_z = False
    tree, out, _ = compat.ensure_compositor_tree(sc)
    rl_fg = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    rl_fg.layer = "Foreground"
    rl_bg = tree.nodes.new('CompositorNodeRLayers')
    rl_bg.layer = "Background"
    over = tree.nodes.new('CompositorNodeAlphaOver')
    _, back, front = compat.alpha_over_sockets(over)
    tree.links.new(rl_bg.outputs["Image"], back)
    tree.links.new(rl_fg.outputs["Image"], front)
    tree.links.new(over.outputs[0], out.inputs[0])
    res = setup.setup(sc)
    rl = res["descriptor"].inputs["Normal"].links[0].from_node
    read = sc.view_layers[rl.layer]
    assert read.use_pass_normal and read.use_pass_z
    assert rl.outputs["Normal"].enabled and rl.outputs["Depth"].enabled
    assert setup.read_layer(sc).name == rl.layer
    read.use_pass_z = False
    errors = [m for level, m in setup.check(sc) if level == 'ERROR']
    assert any("Z (Depth)" in m and repr(rl.layer) in m for m in errors), errors


# --------------------------------------------------------------------------
# 4. undo, then a panel change


def test_undo_then_a_panel_change_reaches_the_nodes():
    """In Blender the undo step of a panel change is pushed before the sync writes the nodes:
    it holds the new panel value beside the old node value. Undoing back to it must not
    leave the nodes behind the panel."""
    sc = _scene(layers=0)
    setup.setup(sc)
    live.refresh(sc)

    def node_value():
        tree = compat.compositor_tree(bpy.context.scene)
        return _ours(tree, "deferred")[0].inputs["Curvature Scale"].default_value

    before = sc.expressive.deferred_curvature_scale
    sc.expressive.deferred_curvature_scale = before + 1.0
    bpy.ops.ed.undo_push(message="curvature")         # panel: new value, nodes: old value
    assert live.refresh(bpy.context.scene)
    assert node_value() == pytest.approx(before + 1.0)
    bpy.context.scene.render.resolution_x += 2          # something else, its own undo step
    bpy.ops.ed.undo_push(message="resolution")
    bpy.ops.ed.undo()                                   # back to "curvature"
    sc = bpy.context.scene
    assert sc.expressive.deferred_curvature_scale == pytest.approx(before + 1.0)
    assert node_value() == pytest.approx(before)        # what that step holds
    live.refresh(sc)
    assert node_value() == pytest.approx(before + 1.0), "the nodes stayed behind the panel"
    sc.expressive.deferred_curvature_scale = before + 2.0   # then a panel change
    live.refresh(sc)
    assert node_value() == pytest.approx(before + 2.0)


def test_failed_sync_is_retried_and_reported(monkeypatch):
    sc = _scene(layers=0)
    setup.setup(sc)
    sc.expressive.deferred_curvature_scale += 1.0

    def broken(*_a, **_k):
        raise RuntimeError("boom")
    monkeypatch.setattr(setup, "_sync", broken)
    live._refresh_reported(sc)
    assert "boom" in live.last_error(sc)
    monkeypatch.undo()
    assert live.refresh(sc), "a failed sync must be tried again"
    assert live.last_error(sc) is None


def test_no_live_sync_in_background_mode():
    assert bpy.app.background
    assert live._on_depsgraph not in bpy.app.handlers.depsgraph_update_post
    assert not bpy.app.timers.is_registered(live._tick)


# --------------------------------------------------------------------------
# 5. two scenes on one tree


@pytest.mark.skipif(not compat.IS_5, reason="4.5's compositor tree belongs to one scene")
def test_two_scenes_on_one_tree_do_not_overwrite_each_other():
    a = _scene(name="Shot A")
    setup.setup(a)
    tree = compat.compositor_tree(a)
    height = _ours(tree, "descriptor")[0].inputs["Reference Height"].default_value
    b = bpy.data.scenes.new("Shot B")
    _populate(b)
    b.render.resolution_y = 480
    b.compositing_node_group = tree
    nodes, links = {n.name for n in tree.nodes}, _links(tree)
    with pytest.raises(setup.SetupError, match="also used by scene 'Shot A'"):
        setup.setup(b)
    with bpy.context.temp_override(scene=b):
        with pytest.raises(RuntimeError, match="also used by scene"):
            bpy.ops.expressive.setup_compositing()
    assert {n.name for n in tree.nodes} == nodes and _links(tree) == links
    assert not setup.is_set_up(b)
    # a copy of the scene (its settings say set up) neither syncs nor strips the tree
    b[setup.SCENE_KEY] = 1
    assert setup.sync(b) is None and not live.refresh(b)
    assert any("shared with scene 'Shot A'" in m for _, m in setup.check(b))
    setup.remove(b)
    assert {n.name for n in tree.nodes} == nodes and _links(tree) == links
    assert _ours(tree, "descriptor")[0].inputs["Reference Height"].default_value == height
    assert setup.is_set_up(a) and setup.driver(tree) == a


# --------------------------------------------------------------------------
# 6. Shift+D on our nodes


def _duplicate(tree, node):
    """What Shift+D makes: a node of the same type and group, with the same custom properties."""
    copy = tree.nodes.new(node.bl_idname)
    copy.node_tree = node.node_tree
    for key in node.keys():
        copy[key] = node[key]
    copy.location = (node.location.x + 40, node.location.y - 40)
    return copy


def test_copied_nodes_are_the_users():
    sc = _scene(layers=2)
    res = setup.setup(sc)
    tree = res["tree"]
    names = {n.name for n in _ours(tree, "lines")} | {n.name for n in _ours(tree, "deferred")}
    src = (_ours(tree, "lines") or _ours(tree, "deferred"))[0]
    copy = _duplicate(tree, src)
    dcopy = _duplicate(tree, res["descriptor"])
    fo = tree.nodes.new('CompositorNodeOutputFile')
    tree.links.new(copy.outputs["Image"], fo.inputs[0])
    tree.links.new(dcopy.outputs["k1"], copy.inputs["Image"])
    links = {l for l in _links(tree) if copy.name in (l[0], l[2]) or dcopy.name in (l[0], l[2])}
    values = [tuple(s.default_value) if hasattr(s.default_value, "__len__") else s.default_value
              for s in copy.inputs if hasattr(s, "default_value")]
    _change_panel(sc)
    sc.expressive.line_layers[0].size = 7.0
    assert live.refresh(sc)
    assert copy.name in tree.nodes and dcopy.name in tree.nodes
    assert names <= {n.name for n in tree.nodes}, "one of our nodes was deleted"
    assert links <= _links(tree), "the copy's links were changed"
    assert values == [tuple(s.default_value) if hasattr(s.default_value, "__len__") else s.default_value
                      for s in copy.inputs if hasattr(s, "default_value")]
    assert copy.name not in _upstream(compat.compositor_output(tree))
    assert any("cop" in m and "Shift+D" in m for _, m in setup.check(sc))
    setup.remove(sc)
    assert copy.name in tree.nodes and dcopy.name in tree.nodes


# --------------------------------------------------------------------------
# 7. two output nodes


def test_lines_go_into_the_active_output():
    sc = _scene()
    tree, first, rl = _user_tree(sc)
    second = compat.add_compositor_output(tree)
    tree.links.new(tree.nodes["My Glare"].outputs[0], second.inputs[0])
    if compat.IS_5:
        second.is_active_output = True
    else:
        tree.nodes.active = second
    assert compat.compositor_output(tree) == second
    before = _links(tree)
    setup.setup(sc)
    assert _chain(tree)[-1].name in _upstream(second)
    assert first.inputs[0].links[0].from_node.name == "My Glare"      # the inactive one is untouched
    assert {l for l in before if l[2] == first.name} <= _links(tree)


# --------------------------------------------------------------------------
# 8. linked data


def test_linked_scene_is_refused_with_a_clear_message_and_nothing_changed(tmp_path):
    lib = _scene(name="Library Shot")
    compat.ensure_compositor_tree(lib)
    path = str(tmp_path / "library.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)
    reset()
    with bpy.data.libraries.load(path, link=True) as (src, dst):
        dst.scenes = ["Library Shot"]
    linked = bpy.data.scenes["Library Shot"]
    assert linked.library is not None
    groups_before = sorted(g.name for g in bpy.data.node_groups)
    flags = [(vl.name, vl.use_pass_normal, vl.use_pass_z) for vl in linked.view_layers]
    with pytest.raises(setup.SetupError, match="linked from"):
        setup.setup(linked)
    with bpy.context.temp_override(scene=linked):
        with pytest.raises(RuntimeError, match="is linked from .*make it local"):
            bpy.ops.expressive.setup_compositing()
    assert not setup.is_set_up(linked)
    assert sorted(g.name for g in bpy.data.node_groups) == groups_before
    assert [(vl.name, vl.use_pass_normal, vl.use_pass_z) for vl in linked.view_layers] == flags
    assert any(level == 'ERROR' and "linked from" in m for level, m in setup.check(linked))


def test_failed_setup_leaves_the_scene_unmarked(monkeypatch):
    sc = _scene()

    def broken(*_a, **_k):
        raise setup.SetupError("broken on purpose")
    monkeypatch.setattr(setup, "_sync", broken)
    with pytest.raises(setup.SetupError):
        setup.setup(sc)
    assert not setup.is_set_up(sc)


# --------------------------------------------------------------------------
# 9. leftovers


def test_remove_turns_off_what_setup_turned_on():
    sc = _scene()
    vl = sc.view_layers[0]
    vl.use_pass_normal = vl.use_pass_z = vl.use_pass_diffuse_direct = False
    views = list(setup._views())
    for _, space in views:
        space.shading.use_compositor = 'DISABLED'
        space.shading.type = 'MATERIAL'          # EEVEE: a view that gets passes
    tree, out, rl = _user_tree(sc)
    setup.setup(sc)
    assert vl.use_pass_normal and vl.use_pass_z and vl.use_pass_diffuse_direct
    assert all(space.shading.use_compositor == 'ALWAYS' for _, space in setup._views())
    mine = tree.nodes.new('CompositorNodeSeparateColor')     # the user reads Depth themself
    tree.links.new(rl.outputs["Depth"], mine.inputs[0])
    setup.remove(sc)
    assert not vl.use_pass_normal and not vl.use_pass_diffuse_direct
    assert vl.use_pass_z, "a pass the user's own node reads must stay on"
    assert all(space.shading.use_compositor == 'DISABLED' for _, space in setup._views())


def test_unpacked_importance_image_is_reported(tmp_path):
    sc = _scene()
    img = bpy.data.images.new("Focus Map", 8, 8)
    img.filepath_raw = str(tmp_path / "focus.png")
    img.file_format = 'PNG'
    img.save()
    img.source = 'FILE'
    sc.expressive.importance_mode = 'IMAGE'
    sc.expressive.importance_image = img
    res = setup.setup(sc)
    assert any("Focus Map" in w and "not packed" in w for w in res["warnings"])
    img.pack()
    assert not any("not packed" in m for _, m in setup.check(sc))


def test_line_sequence_paths_are_relative_in_a_saved_file(tmp_path):
    from expressive_addon.blender.compositor import lines_compositor
    sc = _scene()
    sc.expressive.output_dir = str(tmp_path / "lines")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shot.blend"))
    lines_compositor.add_to_compositor(sc)
    seqs = [i for i in bpy.data.images if i.source == 'SEQUENCE']
    assert seqs and all(i.filepath.startswith("//") for i in seqs), [i.filepath for i in seqs]
    assert lines_compositor.add_to_compositor(sc)                  # found again: no new image
    assert len([i for i in bpy.data.images if i.source == 'SEQUENCE']) == len(seqs)


# --------------------------------------------------------------------------
# 10. enable, disable, enable: nothing on stderr

EXT_SCRIPT = textwrap.dedent('''
    import sys
    import bpy
    zip_path = sys.argv[-1]
    mod = "bl_ext.user_default.expressive_rendering"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True) == {"FINISHED"}
    sc = bpy.context.scene
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    sc.collection.objects.link(cam)
    sc.camera = cam
    assert bpy.ops.expressive.setup_compositing() == {"FINISHED"}
    bpy.ops.wm.save_as_mainfile(filepath=sys.argv[-2])
    bpy.ops.preferences.addon_disable(module=mod)
    bpy.ops.preferences.addon_enable(module=mod)
    assert bpy.ops.expressive.setup_compositing() == {"FINISHED"}
    print("DONE")
''')


def test_enable_disable_enable_and_exit_print_nothing_on_stderr(tmp_path):
    out = tmp_path / "dist"
    res = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build_extension.py"),
                          "--output-dir", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    script = tmp_path / "cycle.py"
    script.write_text(EXT_SCRIPT)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    res = subprocess.run([sys.executable, str(script), str(tmp_path / "s.blend"),
                          res.stdout.strip().splitlines()[-1]],
                         capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0 and "DONE" in res.stdout, res.stdout[-2000:] + res.stderr[-2000:]
    noise = [l for l in res.stderr.splitlines() if l.strip() and "EGL" not in l]
    assert not noise, "\n".join(noise[-20:])
