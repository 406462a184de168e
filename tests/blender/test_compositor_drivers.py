"""Animated panel settings reach a stock render worker (issue 20, item 4):
set-up puts simple-expression drivers on the node inputs of the animated
settings, which Blender evaluates frame by frame without the add-on."""

import os
import subprocess
import sys
import textwrap

import pytest

bpy = pytest.importorskip("bpy")

from bpy_scenes import add_camera, add_light, add_sphere, reset  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import groups, setup  # noqa: E402

pytestmark = pytest.mark.usefixtures("registered")


def _scene():
    sc = reset()
    add_camera(sc, 'ORTHO')
    add_sphere(sc)
    add_light(sc)
    sc.render.engine = 'CYCLES'
    sc.render.resolution_x, sc.render.resolution_y = 64, 48
    st = sc.expressive
    st.foreshortening = 0.2
    st.keyframe_insert("foreshortening", frame=1)
    st.foreshortening = 0.9
    st.keyframe_insert("foreshortening", frame=11)
    if groups.lines_supported():
        layer = st.line_layers.add()
        layer.kind = 'contour'
        layer.size = 2.0
        sc.keyframe_insert('expressive.line_layers[0].size', frame=1)
        layer.size = 6.0
        sc.keyframe_insert('expressive.line_layers[0].size', frame=11)
        layer.opacity = 0.5                       # not animated: a plain value
    compat.set_keyframe_interpolation(sc, 'LINEAR')
    sc.frame_set(1)
    return sc


def _node(sc, role):
    tree = compat.compositor_tree(sc)
    return next(n for n in tree.nodes if n.get(setup.NODE_KEY) == role)


def test_animated_settings_become_drivers_and_follow_the_frame():
    sc = _scene()
    setup.setup(sc)
    d = _node(sc, "descriptor")
    assert setup._our_driver(d.inputs["Foreshortening"]) is not None
    sc.frame_set(6)
    assert d.inputs["Foreshortening"].default_value == pytest.approx(0.55, abs=1e-4)
    if groups.lines_supported():
        ln = _node(sc, "lines")
        assert setup._our_driver(ln.inputs["Size"]) is not None
        assert setup._our_driver(ln.inputs["Opacity"]) is None
        assert ln.inputs["Size"].default_value == pytest.approx(4.0, abs=1e-4)
        assert ln.inputs["Opacity"].default_value == pytest.approx(0.5)
    # no longer animated: the driver goes, the value stays the panel's
    sc.animation_data_clear()
    sc.expressive.foreshortening = 0.3
    setup.sync(sc)
    assert setup._our_driver(d.inputs["Foreshortening"]) is None
    assert d.inputs["Foreshortening"].default_value == pytest.approx(0.3)


def test_a_stock_worker_evaluates_the_drivers(tmp_path):
    """The saved file, opened in a Python that never imports the add-on, gives
    the animated value at each frame."""
    sc = _scene()
    setup.setup(sc)
    blend = tmp_path / "animated.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    script = tmp_path / "read.py"
    script.write_text(textwrap.dedent('''
        import sys, bpy
        bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
        sc = bpy.context.scene
        tree = sc.compositing_node_group if hasattr(sc, "compositing_node_group") else sc.node_tree
        d = next(n for n in tree.nodes if n.get("expressive_compositor") == "descriptor")
        for f in (1, 6, 11):
            sc.frame_set(f)
            print("F", f, round(d.inputs["Foreshortening"].default_value, 4))
        print("ADDON", "expressive_addon" in sys.modules)
    '''))
    env = dict(os.environ, PYTHONPATH="")
    r = subprocess.run([sys.executable, str(script), str(blend)], capture_output=True, text=True,
                       timeout=300, cwd=str(tmp_path), env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ADDON False" in r.stdout
    assert "F 1 0.2" in r.stdout and "F 6 0.55" in r.stdout and "F 11 0.9" in r.stdout, r.stdout


@pytest.mark.skipif(not groups.lines_supported(), reason="Blender 5.x compositor lines")
def test_noise_is_built_for_paper_or_interruptions_and_for_their_keyframes():
    """A layer with no paper and no interruptions gets a group without the
    noise (the compositor would evaluate it per pixel: two noise textures cost
    about 1.5 CPU s a layer at 1080p); paper above 0, or paper keyframed from 0,
    builds it, and the Position pass is read."""
    def noise_nodes(ln):
        return sum(n.bl_idname == 'ShaderNodeTexNoise' for n in ln.node_tree.nodes)

    sc = _scene()
    layer = sc.expressive.line_layers[0]
    setup.setup(sc)
    ln = _node(sc, "lines")
    assert noise_nodes(ln) == 0 and not ln.inputs["Position"].is_linked
    layer.paper = 0.4
    setup.sync(sc)
    ln = _node(sc, "lines")
    assert noise_nodes(ln) == 2 and ln.inputs["Position"].is_linked
    layer.paper = 0.0
    setup.sync(sc)
    assert noise_nodes(_node(sc, "lines")) == 0
    sc.keyframe_insert('expressive.line_layers[0].paper', frame=1)
    layer.paper = 0.6
    sc.keyframe_insert('expressive.line_layers[0].paper', frame=11)
    sc.frame_set(1)
    assert layer.paper == pytest.approx(0.0)
    setup.sync(sc)
    ln = _node(sc, "lines")
    assert noise_nodes(ln) == 2 and setup._our_driver(ln.inputs["Paper"]) is not None


@pytest.mark.skipif(not groups.lines_supported(), reason="Blender 5.x compositor lines")
def test_a_200_percent_render_draws_the_python_stage_widths():
    """At 200 % the group is built for the 200 % frame (its Reference Height),
    so the sizes written are the 100 % sizes doubled, as the Python stage
    draws them (FrameInputs.pixel_scale 2), and the curvature heights are
    measured per pixel at 100 % (Reference Ratio 2). Before, a 200 % render
    drew the 100 % width in pixels: half the Python stage's."""
    sc = _scene()
    sc.animation_data_clear()
    layer = sc.expressive.line_layers[0]
    layer.size, layer.pencil_sigma = 3.0, 1.5
    sc.render.resolution_percentage = 200
    setup.setup(sc)
    ln = _node(sc, "lines")
    assert ln.inputs["Reference Height"].default_value == pytest.approx(96)
    assert ln.inputs["Reference Ratio"].default_value == pytest.approx(2.0)
    assert ln.inputs["Size"].default_value == pytest.approx(6.0)
    assert ln.inputs["Softness"].default_value == pytest.approx(3.0)
    assert ln.inputs["Minimum Length"].default_value == pytest.approx(2.0 * layer.min_length)
    sc.render.resolution_percentage = 50          # built at 100 %: the group halves them
    setup.sync(sc)
    ln = _node(sc, "lines")
    assert ln.inputs["Reference Height"].default_value == pytest.approx(48)
    assert ln.inputs["Size"].default_value == pytest.approx(3.0)
    assert ln.inputs["Reference Ratio"].default_value == pytest.approx(1.0)
