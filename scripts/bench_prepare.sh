#!/bin/bash
# Prepare benchmarks: objects/minute of `batch --fill` on the real GLB fixtures, and the capture
# fill time of a synthetic 1M-splat sphere shell. Usage: scripts/bench_prepare.sh [JOBS]
set -euo pipefail
cd "$(dirname "$0")/.."
JOBS=${1:-2}
PY=${SPLATBAKE_PYTHON:-.venv/bin/python}
# SPLATBAKE=path uses an existing binary (e.g. the opt-level-2 test build in target/debug).
if [ -n "${SPLATBAKE:-}" ]; then BIN=$SPLATBAKE; else cargo build --release --quiet; BIN=target/release/splatbake; fi
FIX=${SPLATBAKE_FIXTURES:-../shared/fixtures/real}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
mkdir -p "$WORK/in"
cp "$FIX"/gltf/*.glb "$WORK/in/"
N=$(ls "$WORK/in" | wc -l)
START=$(date +%s.%N)
"$BIN" --progress none batch "$WORK/in" -o "$WORK/out" --jobs "$JOBS" --fill
END=$(date +%s.%N)
echo "batch --fill: $N objects in $(echo "$END - $START" | bc) s = $(echo "60 * $N / ($END - $START)" | bc -l | cut -c1-6) objects/min (jobs $JOBS)"
"$BIN" --progress none batch "$WORK/in" -o "$WORK/out_tex" --jobs "$JOBS" --fill --texture propagate
END2=$(date +%s.%N)
echo "batch --fill --texture propagate (defaults: 40 slices/axis, up to 5 iterations): $(echo "60 * $N / ($END2 - $END)" | bc -l | cut -c1-6) objects/min"
# A 1M-splat capture: flat Gaussians on a unit sphere (INRIA PLY: log scales, logit opacity).
"$PY" - "$WORK/big.ply" <<'PYEOF'
import sys, numpy as np
n = 1_000_000
i = np.arange(n) + 0.5
z = 1 - 2 * i / n
r = np.sqrt(1 - z * z)
phi = i * np.pi * (3 - np.sqrt(5))
p = np.stack([r * np.cos(phi), r * np.sin(phi), z], 1).astype(np.float32)
# Quaternion turning local z onto the normal p.
axis = np.cross(np.tile([0, 0, 1.0], (n, 1)), p)
s = np.linalg.norm(axis, axis=1, keepdims=True)
c = p[:, 2:3]
half = np.arctan2(s, c) / 2
axis = np.where(s > 1e-9, axis / np.maximum(s, 1e-12), [1, 0, 0])
q = np.concatenate([np.cos(half), axis * np.sin(half)], 1).astype(np.float32)
spacing = np.sqrt(4 * np.pi / n)
scale = np.log(np.array([0.6 * spacing, 0.6 * spacing, 0.02 * spacing], np.float32))
cols = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
data = np.zeros((n, len(cols)), np.float32)
data[:, 0:3] = p
data[:, 3:6] = 0.5
data[:, 6] = 2.0
data[:, 7:10] = scale
data[:, 10:14] = q
with open(sys.argv[1], "wb") as f:
    f.write(("ply\nformat binary_little_endian 1.0\nelement vertex %d\n" % n).encode())
    for c_ in cols:
        f.write(("property float %s\n" % c_).encode())
    f.write(b"end_header\n")
    f.write(data.tobytes())
PYEOF
START=$(date +%s.%N)
"$BIN" --progress none convert "$WORK/big.ply" -o "$WORK/big_filled.ply" --fill --dx 0.02
END=$(date +%s.%N)
echo "1M-splat capture fill (dx 0.02, 106³ grid) incl. read+write: $(echo "$END - $START" | bc) s"
