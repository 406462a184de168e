#!/usr/bin/env bash
# Set everything up and run the main job: build the demo scenes and render the
# gallery of styles into out/ (or the folder given with --out).
# Usage: tools/demo.sh [--out DIR] [--percentage N] [--samples N] [--engine CYCLES|EEVEE] [--only a,b]  (--help lists them)
# Scenes: relief, wavy, turntable, deforming, scan (the scan-like rock of issue 13: Freestyle
# beside every shipped preset, at 960x720).
# BLENDER_LINE=4.5 runs it on the 4.5 LTS line instead of 5.2.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
LINE="${BLENDER_LINE:-5.2}"
"$ROOT/tools/setup_envs.sh" "$LINE"
cd "$ROOT"
exec "$ROOT/.venvs/bpy-$LINE/bin/python" demo_blend/render_gallery.py "$@"
