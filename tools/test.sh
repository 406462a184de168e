#!/usr/bin/env bash
# Set everything up and run the test suite on both supported Blender lines:
# bpy 4.5 LTS (Python 3.11) and bpy 5.2 (Python 3.13).
# Usage: tools/test.sh [pytest args...]      BLENDER_LINES="4.5" restricts the lines.
set -uo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
read -r -a LINES <<< "${BLENDER_LINES:-4.5 5.2}"
"$ROOT/tools/setup_envs.sh" "${LINES[@]}" || { echo "environment set-up failed" >&2; exit 1; }

status=0
for line in "${LINES[@]}"; do
  echo "=== bpy $line ==="
  "$ROOT/.venvs/bpy-$line/bin/python" -m pytest -p no:cacheprovider "$@"
  rc=$?
  if [ $rc -eq 5 ]; then
    echo "error: pytest collected no tests on bpy $line" >&2; status=1
  elif [ $rc -ne 0 ]; then
    echo "error: tests failed on bpy $line (pytest exit $rc)" >&2; status=1
  fi
done
[ $status -eq 0 ] && echo "all tests passed on bpy ${LINES[*]}"
exit $status
