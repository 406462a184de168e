"""Write the add-on's node groups, marked as assets, into a .blend asset library file.

Usage (run with a bpy environment's python, e.g. .venvs/bpy-5.2/bin/python)::

    python tools/build_asset_library.py [--output dist/expressive_node_groups.blend] [--overwrite]

For users who want the library file without running the add-on's Create
Asset Library operator (Render properties > Expressive > Shading): put the
file in a folder and add that folder in Preferences > File Paths > Asset
Libraries (Import Method: Append), then drag the groups (Expressive Pencil,
Expressive Relief Map, ...) from the Asset Browser into a material. The groups
read the frame's descriptor images, which Compute Descriptor makes in the
file that uses them (or the mesh attributes of Compute Object Curvature, with
Object Space on).

The file is built from an empty scene (nothing of a user's file goes in),
with the preset images packed. Build it with the Blender line it is meant
for (4.5 or 5.x): the OSL sources inside are prepared per line. An existing
file is kept unless --overwrite. Prints the path written. The .blend is a
build output: it is not committed (``dist/`` is ignored by git).
"""

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def build(output, overwrite=False):
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    import bpy
    from expressive_addon.blender.shading import asset_library
    bpy.ops.wm.read_factory_settings(use_empty=True)
    names = asset_library.write_library(output, overwrite=overwrite)
    return os.path.abspath(output), names


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output", default=os.path.join(ROOT, "dist", "expressive_node_groups.blend"))
    ap.add_argument("--overwrite", action="store_true", help="replace an existing file")
    args = ap.parse_args(argv)
    try:
        path, names = build(args.output, args.overwrite)
    except FileExistsError as exc:
        raise SystemExit("error: %s (here: pass --overwrite)" % exc)
    except ValueError as exc:
        raise SystemExit("error: %s" % exc)
    print("%d node groups: %s" % (len(names), ", ".join(names)), file=sys.stderr)
    print(path)


if __name__ == "__main__":
    main()
