#!/bin/bash
# Textured batch throughput, new against old binary in one run (B A B): objects/minute of
# `batch --fill --texture propagate --jobs 2` on the real GLB fixtures at the defaults, with the
# CPU seconds of each run (user + system, /usr/bin/time), the fairer figure on a shared machine,
# and the new binary's final slice loss per object from its manifest (`texture_loss`).
# Usage: scripts/bench_texture.sh OLD_BINARY NEW_BINARY [JOBS]
# Per-object slice losses of either binary: `splatbake convert X.glb -o X.ply --fill --texture
# propagate` prints "texture: iteration K slice loss L" per refinement iteration.
set -euo pipefail
cd "$(dirname "$0")/.."
A=$1
B=$2
JOBS=${3:-2}
FIX=${SPLATBAKE_FIXTURES:-../shared/fixtures/real}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
mkdir -p "$WORK/in"
cp "$FIX"/gltf/*.glb "$WORK/in/"
N=$(ls "$WORK/in" | wc -l)
echo "machine: $(nproc) cores, $(date -u +%FT%TZ)"
run_batch() {
    local bin=$1 tag=$2 out="$WORK/out_$2_$RANDOM"
    local load
    load=$(cut -d' ' -f1 /proc/loadavg)
    /usr/bin/time -f "%e %U %S" -o "$WORK/time" "$bin" --progress none batch "$WORK/in" -o "$out" \
        --jobs "$JOBS" --fill --texture propagate
    read -r wall user sys < "$WORK/time"
    echo "$tag: $N objects in $wall s wall = $(echo "60 * $N / $wall" | bc -l | cut -c1-6) objects/min;" \
        "CPU $(echo "$user + $sys" | bc) s = $(echo "60 * $N * $JOBS / ($user + $sys)" | bc -l | cut -c1-6) objects/min on $JOBS uncontended cores (load $load at start)"
    if grep -q texture_loss "$out/manifest.jsonl"; then
        grep -o '"input":"[^"]*"\|"texture_loss":[0-9.e-]*' "$out/manifest.jsonl" | paste - - | sed 's/"input":"[^"]*\///; s/"texture_loss"://; s/"//g' | sed "s/^/  $tag /"
    fi
}
run_batch "$B" B
run_batch "$A" A
run_batch "$B" B
