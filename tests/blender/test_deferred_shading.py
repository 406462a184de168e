"""Deferred radiance scaling on the render's own light passes (issue 11).

A lit sphere with a glossy material is rendered in Cycles (4 samples, no
denoising, a 0.01 px pixel filter so that the passes multiply back exactly)
and in EEVEE. Set Up Expressive Compositing with the Radiance Scaling
deferred style puts the group before the output.

- Strength 0 gives back Blender's Combined pass: to float rounding in
  Cycles (measured 2e-7 relative), within 2e-3 relative in EEVEE (its
  passes are stored at lower precision: measured 1e-3).
- With strength, the group's recombination equals ``core.scaling.deferred``
  on the passes and curvature mapping read back from the same render.
- Bad input: a light pass turned off after set-up is reported by name;
  Cycles denoising is reported (the passes are not denoised).
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from bpy_scenes import add_camera, add_light, add_sphere, reset  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import setup  # noqa: E402
from expressive_addon.core import scaling  # noqa: E402

pytestmark = pytest.mark.usefixtures("registered")

PASSES = {"diffuse_direct": "Diffuse Direct", "diffuse_indirect": "Diffuse Indirect",
          "diffuse_color": "Diffuse Color", "glossy_direct": "Glossy Direct",
          "glossy_indirect": "Glossy Indirect", "glossy_color": "Glossy Color",
          "emission": "Emission", "environment": "Environment"}


def _scene(engine):
    sc = reset()
    add_camera(sc, 'PERSP')
    sphere = add_sphere(sc)
    add_light(sc)
    mat = bpy.data.materials.new("Glossy")
    bsdf = compat.ensure_node_tree(mat).nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (0.7, 0.4, 0.2, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.3
    sphere.data.materials.append(mat)
    sc.render.engine = compat.normalise_engine(engine)
    sc.render.resolution_x, sc.render.resolution_y = 48, 36
    sc.render.resolution_percentage = 100
    sc.render.filter_size = 0.01
    sc.cycles.filter_width = 0.01
    sc.cycles.samples = 4
    sc.cycles.use_denoising = False
    compat.set_eevee_samples(sc, 4)
    world = bpy.data.worlds.new("World")
    sc.world = world
    compat.ensure_node_tree(world).nodes["Background"].inputs["Color"].default_value = (0.2, 0.25, 0.3, 1)
    ce.exr_output(sc)
    sc.expressive.deferred_style = 'RADIANCE_SCALING'
    sc.expressive.iterations = 3
    return sc


def _rgb(sc, tree, out, colour_socket):
    sep = tree.nodes.new('CompositorNodeSeparateColor')
    tree.links.new(colour_socket, sep.inputs[0])
    planes = ce.render_channels(sc, tree, out.inputs[0], [sep.outputs[i] for i in range(3)])
    tree.nodes.remove(sep)
    return np.dstack(planes)


def _rl_socket(rl, name):
    for flag, name5, name4 in setup.LIGHT_PASSES:
        if name5 == name:
            s = rl.outputs.get(name5 if compat.IS_5 else name4)
            return s if s is not None and s.enabled else None
    return rl.outputs.get(name)


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_strength_zero_gives_back_combined(engine):
    sc = _scene(engine)
    st = sc.expressive
    st.deferred_diffuse_strength = 0.0
    st.deferred_specular_strength = 0.0
    res = setup.setup(sc)
    tree = res["tree"]
    out = next(n for n in tree.nodes if n.bl_idname in ('NodeGroupOutput', 'CompositorNodeComposite'))
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    styled = _rgb(sc, tree, out, res["deferred"].outputs["Styled"])
    combined = _rgb(sc, tree, out, rl.outputs["Image"])
    rel = np.abs(styled - combined).max() / combined.max()
    assert combined.max() > 0.5
    assert rel < (1e-5 if engine == "CYCLES" else 2e-3), rel


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_scaled_lobes_match_numpy_on_the_same_passes(engine):
    sc = _scene(engine)
    st = sc.expressive
    st.deferred_diffuse_strength, st.deferred_diffuse_invariance = 3.0, 0.4
    st.deferred_specular_strength, st.deferred_specular_invariance = 6.0, 0.6
    st.deferred_curvature_scale = 30.0
    res = setup.setup(sc)
    tree, node = res["tree"], res["deferred"]
    out = next(n for n in tree.nodes if n.bl_idname in ('NodeGroupOutput', 'CompositorNodeComposite'))
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    # Measured on 5.2: the first render that reads a light pass just turned on can return it
    # about 300x too bright in the written EXR (later renders of the same scene are right):
    # render once before reading the passes back.
    _rgb(sc, tree, out, _rl_socket(rl, "Diffuse Direct"))
    passes = {}
    for key, name in PASSES.items():
        s = _rl_socket(rl, name)
        if s is not None:
            passes[key] = _rgb(sc, tree, out, s)
    kappa = ce.render_channels(sc, tree, out.inputs[0], [node.outputs["Kappa"]])[0]
    styled = _rgb(sc, tree, out, node.outputs["Styled"])
    ref = scaling.deferred(passes, kappa, diffuse=(0.4, 3.0), specular=(0.6, 6.0))
    plain = scaling.deferred(passes, kappa, diffuse=(0.4, 0.0), specular=(0.6, 0.0))
    assert np.abs(kappa).max() > 0.3                       # the sphere is curved
    assert np.abs(ref - plain).max() > 0.05                # and the scaling shows
    assert np.abs(styled - ref).max() < 1e-4 * max(1.0, float(ref.max()))


def test_light_pass_off_and_denoising_are_reported():
    sc = _scene("CYCLES")
    setup.setup(sc)
    sc.view_layers[0].use_pass_glossy_color = False
    sc.cycles.use_denoising = True
    msgs = setup.check(sc)
    assert any(level == 'ERROR' and "Glossy Color pass" in m for level, m in msgs)
    assert any(level == 'WARNING' and "denoises" in m for level, m in msgs)


def test_style_off_takes_the_node_out():
    sc = _scene("CYCLES")
    res = setup.setup(sc)
    assert res["deferred"] is not None
    sc.expressive.deferred_style = 'NONE'
    res = setup.sync(sc)
    assert res["deferred"] is None
    assert not [n for n in res["tree"].nodes if n.get(setup.NODE_KEY) == "deferred"]
