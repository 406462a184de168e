"""Build, validate, install, enable and disable the extension zip as a user would."""

import os
import subprocess
import sys
import textwrap
import zipfile

import pytest

pytest.importorskip("bpy")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Runs in a fresh Blender process whose user folders live in a temporary
# directory, so the user's own Blender set-up is never touched.
INSTALL_SCRIPT = textwrap.dedent('''
    import sys
    import bpy
    zip_path = sys.argv[-1]
    mod = "bl_ext.user_default.expressive_rendering"

    def handlers():
        h = bpy.app.handlers
        return {k: len(getattr(h, k)) for k in dir(h)
                if not k.startswith("_") and isinstance(getattr(h, k), list)}

    def ours():
        return sorted(n for n in dir(bpy.types) if n.upper().startswith("EXPRESSIVE"))

    h0, t0 = handlers(), ours()
    assert t0 == [], t0
    assert bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True) == {"FINISHED"}
    assert mod in bpy.context.preferences.addons, "not enabled after install"
    assert hasattr(bpy.types.Scene, "expressive")
    assert "EXPRESSIVE_OT_export_passes" in ours()
    assert bpy.ops.expressive.export_passes.poll() is (bpy.context.scene.camera is not None)
    print("ENABLED", ours())
    bpy.ops.preferences.addon_disable(module=mod)
    assert mod not in bpy.context.preferences.addons
    assert not hasattr(bpy.types.Scene, "expressive"), "property left after disable"
    assert ours() == [], ours()
    assert handlers() == h0, "handlers left after disable"
    # Enable again: registration must be repeatable.
    bpy.ops.preferences.addon_enable(module=mod)
    assert hasattr(bpy.types.Scene, "expressive")
    bpy.ops.preferences.addon_disable(module=mod)
    assert ours() == [] and handlers() == h0
    print("CLEAN")
''')


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    res = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build_extension.py"),
                          "--output-dir", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout.strip().splitlines()[-1]


def test_zip_holds_only_what_users_need(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "expressive_addon/core/descriptor.py" in names
    assert "expressive_addon/blender/passes_io/passes.py" in names
    for bad in ("tests/", "demo_blend/", "benchmarks/", "tools/", ".venvs/", ".git", ".ci/"):
        assert not any(n.startswith(bad) for n in names), bad
    assert not any(n.endswith((".pyc", ".blend", ".exr")) for n in names)


def test_install_enable_disable_cleanly(built_zip, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "blender_user"))
    script = tmp_path / "install.py"
    script.write_text(INSTALL_SCRIPT)
    res = subprocess.run([sys.executable, str(script), built_zip], capture_output=True, text=True,
                         env=env, timeout=300)
    assert res.returncode == 0 and "CLEAN" in res.stdout, res.stdout[-3000:] + res.stderr[-3000:]


def test_script_that_leaves_the_addon_registered_still_exits(tmp_path):
    # bpy 4.5 as a module hangs at exit while Python classes or handlers are
    # registered; the add-on unregisters itself at exit.
    script = tmp_path / "leave_registered.py"
    script.write_text("import sys; sys.path.insert(0, %r)\nimport bpy, expressive_addon\n"
                      "expressive_addon.register()\nprint('REGISTERED')\n" % ROOT)
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "REGISTERED" in res.stdout, res.stderr[-2000:]
