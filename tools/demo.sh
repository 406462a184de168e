#!/usr/bin/env bash
# Set everything up and run the main job.
#
#   tools/demo.sh [--out DIR] [--samples N] [--scale F]
#       The default demo (demo_blend/showcase.py): the project's strongest pictures in
#       about 3 minutes on 2 cores -- the relief's curvature descriptor, shading styles
#       beside the plain render, and the scan-like rock with shipped presets through the
#       compositor beside Freestyle -- on one page, out/index.html (its path is printed).
#   tools/demo.sh --full [--out DIR] [--percentage N] [--samples N] [--engine CYCLES|EEVEE]
#                        [--only a,b] [--style-engines ...] [--no-animation]
#       The whole gallery (demo_blend/render_gallery.py, about 17 minutes): every scene,
#       every style in both engines, every preset, the turntable animation; the README's
#       images come from it. --full --help lists its options.
#
# BLENDER_LINE=4.5 runs it on the 4.5 LTS line instead of 5.2.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
LINE="${BLENDER_LINE:-5.2}"
SCRIPT=demo_blend/showcase.py
if [ "${1:-}" = "--full" ]; then
  SCRIPT=demo_blend/render_gallery.py
  shift
fi
"$ROOT/tools/setup_envs.sh" "$LINE"
cd "$ROOT"
start=$(date +%s)
status=0
"$ROOT/.venvs/bpy-$LINE/bin/python" "$SCRIPT" "$@" || status=$?
end=$(date +%s)
echo "tools/demo.sh: $((end - start)) s in all ($(( (end - start) / 60 )) min $(( (end - start) % 60 )) s), exit $status"
exit $status
