"""Set Up turns the viewport compositor on only in the 3D views that give it
render passes (EEVEE: Material Preview, or Rendered with EEVEE), and says why
it leaves the others (Solid, Cycles) alone (issue 18, item 6)."""

import pytest

bpy = pytest.importorskip("bpy")

from bpy_scenes import add_camera, add_light, add_sphere, reset  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import setup  # noqa: E402

pytestmark = pytest.mark.usefixtures("registered")


def _views_as(kinds):
    views = [space for _, space in setup._views()]
    if not views:
        pytest.skip("no 3D view in this session")
    out = []
    for space, kind in zip(views, kinds):
        space.shading.type = kind
        space.shading.use_compositor = 'DISABLED'
        out.append(space)
    return out


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_viewport_compositor_only_where_passes_arrive(engine):
    sc = reset()
    add_camera(sc)
    add_sphere(sc)
    add_light(sc)
    sc.render.engine = compat.EEVEE if engine == "EEVEE" else 'CYCLES'
    (space,) = _views_as(['SOLID'])[:1]
    # Solid: no passes, left off
    res = setup.setup(sc)
    assert res["views"] == 0 and res["views_off"] == 1
    assert space.shading.use_compositor == 'DISABLED'
    # Rendered: passes only with EEVEE
    space.shading.type = 'RENDERED'
    res = setup.setup(sc)
    if engine == "EEVEE":
        assert res["views"] == 1 and space.shading.use_compositor == 'ALWAYS'
        assert setup.cycles_views(sc) == []
    else:
        assert res["views"] == 0 and res["views_off"] == 1
        assert space.shading.use_compositor == 'DISABLED'
        space.shading.use_compositor = 'ALWAYS'        # the user turns it on anyway: the panel says why
        assert setup.cycles_views(sc)
    # Material Preview always runs EEVEE
    space.shading.type = 'MATERIAL'
    space.shading.use_compositor = 'DISABLED'
    res = setup.setup(sc)
    assert res["views"] == 1 and space.shading.use_compositor == 'ALWAYS'
    assert "EEVEE" in setup.NO_PASSES_WHY


def test_the_operator_reports_the_views_it_left_off():
    sc = reset()
    add_camera(sc)
    add_sphere(sc)
    sc.render.engine = 'CYCLES'
    _views_as(['SOLID'])
    reports = []
    from expressive_addon.ui import compositor_ui
    op = compositor_ui.EXPRESSIVE_OT_setup_compositing

    class Fake:
        def report(self, kind, msg):
            reports.append((kind, msg))
    ctx = type("Ctx", (), {"scene": sc})()
    assert op.execute(Fake(), ctx) == {'FINISHED'}
    assert any("left without the viewport compositor" in m and "EEVEE" in m for _, m in reports), reports
