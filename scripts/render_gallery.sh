#!/usr/bin/env bash
# Re-renders the paper gallery of docs/sim.md: every fixtures/paper scene baked at a finer dx than
# the fixture's (dx / FACTOR, per scene below), 1280×720 from the scene's camera and key light,
# PLY + PNG only (the gallery needs nothing else), simulated up to the frame shown (frames after
# it are not drawn), then that frame as a JPEG in docs/img/. Prints one row per scene: particles,
# dx, frames, wall seconds, the deepest penetration into a collider over those frames.
# ONLY=name runs one scene.
# Usage: scripts/render_gallery.sh [path/to/splatbake] [WORK_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/splatbake}
WORK=${2:-target/gallery}
PY=${SPLATBAKE_PYTHON:-.venv/bin/python}
mkdir -p "$WORK"
# scene  refinement (dx / FACTOR)  gallery frame
SCENES="fig5_watermelon_mixed 1.5 4
fig5_watermelon_uniform 1.5 3
fig7_lollipop 1.5 2
kiwi 1.25 6
dragonfruit 1.25 8
tosta 1.25 5
sandcastle 1.25 4
milk 1.25 13
pumpkin 1.25 5
pineapple 1.25 7
fig1_jelly_bullet 1.25 2"
echo "| scene | particles | dx | frames | wall s | deepest penetration (dx) | frame shown |"
echo "|---|---|---|---|---|---|---|"
while read -r name factor frame; do
  [ -n "${ONLY:-}" ] && [ "$ONLY" != "$name" ] && continue
  src=fixtures/paper/$name.toml
  scene=$WORK/$name.toml
  sed -e 's/^width = .*/width = 1280/' -e 's/^height = .*/height = 720/' \
      -e 's/^formats = .*/formats = ["ply", "png"]/' "$src" > "$scene"
  dx=$(awk -v f="$factor" '/^dx = /{printf "%.5g", $3 / f; exit}' "$src")
  start=$(date +%s.%N)
  "$BIN" --progress none bake "$scene" -o "$WORK/$name" --dx "$dx" --frames "0..$((frame + 1))" --force >/dev/null
  wall=$(echo "$(date +%s.%N) - $start" | bc)
  "$PY" scripts/gallery_frame.py "$WORK/$name" "$scene" "$frame" "docs/img/paper_$name.jpg" "$name" "$wall"
done <<< "$SCENES"
