#!/usr/bin/env bash
# Whole-bake profile of a 1M-splat capture (issue 16): the shared guitar capture (90 854 splats)
# tiled to 1M, filled, simulated, relit with one shadowed light, rendered at 1920x1080 and cached
# as PLY, MCAP and VDB; prints `bake --profile`'s table.
# Usage: scripts/bench_bake_capture.sh [FRAMES]   (default 2: the rest frame and one simulated)
# SPLATBAKE=path picks the binary (default target/release/splatbake); WORK=dir keeps the inputs.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${SPLATBAKE:-target/release/splatbake}
BENCH=${BENCH_RENDER:-target/release/examples/bench_render}
FRAMES=${1:-2}
WORK=${WORK:-$(mktemp -d)}
CAPTURE=$(cd .. && pwd)/shared/fixtures/real/splats/guitar.compressed.ply
if [ ! -f "$WORK/bounds.json" ]; then
  "$BENCH" --splats 1000000 --capture "$CAPTURE" --write-ply "$WORK/capture_1m.ply" > "$WORK/bounds.json"
fi
python3 - "$WORK" "$FRAMES" <<'PY'
import json, sys
work, frames = sys.argv[1], int(sys.argv[2])
b = json.load(open(f"{work}/bounds.json"))
lo, hi = b["lo"], b["hi"]
c = [(l + h) / 2 for l, h in zip(lo, hi)]
r = max(h - l for l, h in zip(lo, hi))
scene = f"""[simulation]
dx = {r / 160:.6f}
frames = {frames - 1}
[[materials]]
name = "capture"
model = "fixed_corotated"
E = 5000.0
nu = 0.3
rho = 800.0
[[objects]]
name = "capture"
source = "{work}/capture_1m.ply"
material = "capture"
fill = true
velocity = [0.0, 0.0, -1.0]
[[colliders]]
kind = "ground"
height = {lo[2] - 0.05 * r:.6f}
mode = "slip"
[[lights]]
kind = "directional"
direction = [0.4, 0.3, -1.0]
intensity = 1.0
[camera]
position = [{c[0]:.6f}, {c[1] - 1.1 * r:.6f}, {lo[2] + 0.9 * r:.6f}]
look_at = [{c[0]:.6f}, {c[1]:.6f}, {lo[2]:.6f}]
up = [0.0, 0.0, 1.0]
fov_deg = 40.0
width = 1920
height = 1080
[output]
formats = ["ply", "mcap", "vdb", "png"]
"""
open(f"{work}/capture.toml", "w").write(scene)
PY
"$BIN" --progress none bake --profile "$WORK/capture.toml" -o "$WORK/out"
