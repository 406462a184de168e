"""Validate the manifest and build the extension zip with Blender's own extension tool.

Usage: python tools/build_extension.py [--output-dir DIR]   (run with a bpy environment's python)
Prints the path of the zip. Uses ``blender_ext.py``, which the bpy package ships.
"""

import argparse
import glob
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def blender_ext_script():
    import bpy  # noqa: F401  (only to locate the bundled scripts)
    scripts = bpy.utils.system_resource('SCRIPTS')
    path = os.path.join(scripts, "addons_core", "bl_pkg", "cli", "blender_ext.py")
    if not os.path.exists(path):
        raise SystemExit("blender_ext.py not found in %s" % scripts)
    return path


def build(output_dir):
    tool = blender_ext_script()
    os.makedirs(output_dir, exist_ok=True)
    subprocess.run([sys.executable, tool, "validate", ROOT], check=True)
    subprocess.run([sys.executable, tool, "build", "--source-dir", ROOT, "--output-dir", output_dir],
                   check=True)
    zips = sorted(glob.glob(os.path.join(output_dir, "expressive_rendering-*.zip")), key=os.path.getmtime)
    if not zips:
        raise SystemExit("the build wrote no zip into %s" % output_dir)
    return zips[-1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output-dir", default=os.path.join(ROOT, "dist"))
    args = ap.parse_args(argv)
    print(build(args.output_dir))


if __name__ == "__main__":
    main()
