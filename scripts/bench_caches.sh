#!/usr/bin/env bash
# Sizes, encode/decode times and worst errors of every cache (BENCHMARKS.md, "Caches"): bakes the
# demo and a generated 1M-splat scene with every cache format, then runs
# `splatbake bench caches` on each. Usage: scripts/bench_caches.sh [OUT_DIR] (BIN=... picks the
# binary; default: a release build). USD needs the client venv's usd-core (.venv/bin/python).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-target/bench_caches}
if [ -z "${BIN:-}" ]; then
  cargo build --release --bin splatbake
  BIN=target/release/splatbake
fi
PY=${SPLATBAKE_PYTHON:-.venv/bin/python}
FORMATS='["ply", "spz", "sog", "mcap", "splat4d", "vdb", "usd", "viewer"]'
mkdir -p "$OUT"
rm -rf "${OUT:?}"/demo "${OUT:?}"/cube1m
# The demo scene with every cache (no images: the table is about caches).
sed "s/^formats = .*/formats = $FORMATS/" fixtures/demo.toml > "$OUT/demo.toml"
# 1M splats: a 0.5 m jelly cube at dx 0.01 (8 particles per cell: 50^3 cells), dropped on the
# ground with a spin, 3 frames after the rest frame.
cat > "$OUT/cube1m.toml" <<TOML
[simulation]
dx = 0.01
fps = 24.0
frames = 3
particles_per_cell = 8
[[materials]]
name = "jelly"
model = "fixed_corotated"
E = 2000.0
nu = 0.3
rho = 1000.0
[[objects]]
name = "cube"
shape = { kind = "box", size = [0.5, 0.5, 0.5] }
material = "jelly"
velocity = [0.5, 0.0, -2.0]
angular_velocity = [0.0, 3.0, 0.0]
transform = { translate = [0.0, 0.0, 0.3] }
[[colliders]]
kind = "ground"
height = 0.0
[output]
formats = $FORMATS
TOML
for scene in demo cube1m; do
  start=$(date +%s.%N)
  nice "$BIN" --progress none bake "$OUT/$scene.toml" -o "$OUT/$scene" --python "$PY" >/dev/null
  printf '%s baked in %.1f s\n' "$scene" "$(echo "$(date +%s.%N) - $start" | bc)"
  nice "$BIN" --progress none bench caches "$OUT/$scene"
done
