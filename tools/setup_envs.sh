#!/usr/bin/env bash
# Build the isolated test environments, one per supported Blender line.
# Usage: tools/setup_envs.sh [4.5|5.2 ...]   (default: both)
# Idempotent: an environment whose pinned bpy already imports is kept.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ENVS="$ROOT/.venvs"
mkdir -p "$ENVS"

# line -> python minor version, pinned bpy
declare -A PY=( [4.5]=3.11 [5.2]=3.13 )
declare -A BPY=( [4.5]=4.5.15 [5.2]=5.2.3 )

find_python() {
  local minor="$1" cand
  for cand in "python$minor" "$HOME/.pyenv/versions/$minor"*/bin/python3 /usr/bin/python"$minor"; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c "import sys; assert sys.version_info[:2] == tuple(map(int, '$minor'.split('.')))" 2>/dev/null; then
      command -v "$cand"; return 0
    fi
  done
  if command -v pyenv >/dev/null 2>&1; then
    local v; v=$(pyenv versions --bare | grep -E "^$minor(\.|$)" | sort -V | tail -1 || true)
    if [ -n "$v" ]; then echo "$(pyenv root)/versions/$v/bin/python3"; return 0; fi
  fi
  echo "error: Python $minor not found (needed for bpy $2); install it, e.g. 'pyenv install $minor'" >&2
  return 1
}

ensure_mesa() {
  # EEVEE and the gpu module render headless through Mesa's EGL (software GL).
  if ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' && ldconfig -p | grep -q 'libEGL_mesa'; then return 0; fi
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "installing Mesa EGL packages" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
        libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libxkbcommon0 libsm6 libxi6 libxxf86vm1 libxfixes3 libxrender1 >/dev/null) \
      || echo "warning: could not install Mesa EGL; EEVEE tests will be skipped" >&2
  else
    echo "warning: Mesa EGL not found and cannot install it; EEVEE tests will be skipped" >&2
  fi
}

ensure_chromium() {
  # tests/blender/test_contact_sheet.py opens the gallery's index.html in headless Chromium.
  local name
  for name in chromium chromium-browser google-chrome google-chrome-stable; do
    if command -v "$name" >/dev/null 2>&1; then return 0; fi
  done
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "installing headless Chromium" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
      || echo "warning: could not install Chromium; the contact-sheet test will fail" >&2
  else
    echo "warning: Chromium not found and cannot install it; the contact-sheet test will fail" >&2
  fi
}

ensure_node() {
  # tests/core/test_farm_files.py syntax-checks the Flamenco job type
  # (farm/flamenco/expressive_render.js) and runs its compileJob with node.
  if command -v node >/dev/null 2>&1; then return 0; fi
  local as_root=""
  if [ "$(id -u)" != 0 ]; then
    if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then as_root="sudo -n"
    else
      echo "warning: node not found and cannot install it (not root, no passwordless sudo); the Flamenco job type's JavaScript checks will be skipped" >&2
      return 0
    fi
  fi
  if ! command -v apt-get >/dev/null 2>&1; then
    echo "warning: node not found and apt-get is unavailable; the Flamenco job type's JavaScript checks will be skipped" >&2
    return 0
  fi
  echo "installing Node.js (Debian package nodejs)" >&2
  if ($as_root apt-get update -qq && $as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs >/dev/null); then
    command -v node >/dev/null 2>&1 \
      || echo "warning: nodejs installed but node is not on PATH; the Flamenco job type's JavaScript checks will be skipped" >&2
  else
    echo "warning: could not install nodejs (apt offline or no package registry?); the Flamenco job type's JavaScript checks will be skipped" >&2
  fi
}

lines=("$@"); [ ${#lines[@]} -gt 0 ] || lines=(4.5 5.2)
ensure_mesa
ensure_chromium
ensure_node
for line in "${lines[@]}"; do
  py_minor="${PY[$line]:?unknown Blender line $line}"; bpy_ver="${BPY[$line]}"
  venv="$ENVS/bpy-$line"
  if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c "import bpy, numpy, pytest, sys; sys.exit(0 if bpy.app.version_string.startswith('$bpy_ver'[:3]) and '.'.join(map(str, bpy.app.version)) == '$bpy_ver' else 1)" >/dev/null 2>&1; then
    echo "env bpy-$line ready ($venv)"; continue
  fi
  py=$(find_python "$py_minor" "$bpy_ver")
  rm -rf "$venv"
  "$py" -m venv "$venv"
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$ROOT/tools/requirements-$line.txt"
  echo "env bpy-$line built ($venv)"
done
