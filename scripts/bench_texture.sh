#!/bin/bash
# Textured batch throughput, old against new binary in one run (A B A B): objects/minute of
# `batch --fill --texture propagate --jobs 2` on the real GLB fixtures at the defaults, and each
# object's final slice loss (the masked MSE of the interior texture against its inpainted
# targets, printed by `convert` per refinement iteration) from both binaries.
# Usage: scripts/bench_texture.sh OLD_BINARY NEW_BINARY [JOBS]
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
echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), $(date -u +%FT%TZ)"
run_batch() {
    local bin=$1 tag=$2 out="$WORK/out_$2_$RANDOM"
    local start end
    start=$(date +%s.%N)
    "$bin" --progress none batch "$WORK/in" -o "$out" --jobs "$JOBS" --fill --texture propagate
    end=$(date +%s.%N)
    echo "$tag batch --fill --texture propagate: $N objects in $(echo "$end - $start" | bc) s = $(echo "60 * $N / ($end - $start)" | bc -l | cut -c1-6) objects/min (load $(cut -d' ' -f1 /proc/loadavg))"
}
run_batch "$A" A
run_batch "$B" B
run_batch "$A" A
run_batch "$B" B
# Final slice loss per object (convert prints "texture: iteration K slice loss L").
for f in "$WORK"/in/*.glb; do
    for tag in A B; do
        bin=$A; [ "$tag" = B ] && bin=$B
        loss=$("$bin" --progress auto convert "$f" -o "$WORK/$tag.ply" --fill --texture propagate 2>&1 \
            | grep -o 'slice loss [0-9.e-]*' | tail -1 | cut -d' ' -f3)
        echo "$(basename "$f") $tag final slice loss ${loss:-none}"
    done
done
