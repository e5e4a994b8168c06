#!/usr/bin/env bash
# Renders the Blender guide's picture (docs/img/blender_demo_frame.png): bakes `splatbake demo`,
# imports it with the add-on in real Blender (the bpy wheel) and renders its last frame with
# Cycles on the CPU. Env: SPLATBAKE_BIN (default target/release/splatbake), SPLATBAKE_PYTHON
# (default .venv/bin/python; .venv313/bin/python renders Blender 5.3's native splats), OUT (default
# docs/img/blender_demo_frame.png).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${SPLATBAKE_BIN:-target/release/splatbake}
PY=${SPLATBAKE_PYTHON:-.venv/bin/python}
OUT=${OUT:-docs/img/blender_demo_frame.png}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
"$BIN" demo -o "$WORK/demo" --progress none
BLENDER_USER_RESOURCES="$WORK/blender-user" "$PY" blender_addon/tests/render_frame.py "$WORK/demo" "$OUT" -1 480 300
echo "wrote $OUT ($(du -h "$OUT" | cut -f1))"
