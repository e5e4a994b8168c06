#!/usr/bin/env bash
# Instructions of each stage of a lit frame against the unlit frame, under callgrind on one
# thread (counts repeat exactly on a loaded or shared machine; wall time does not), on the shared
# guitar capture tiled to N Gaussians (default 300000; callgrind runs ~50x slower than native).
# Usage: scripts/bench_lit_instructions.sh [N] [BINARY]   (BINARY: a built bench_lit_stages)
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-300000}
BIN=${2:-target/release/examples/bench_lit_stages}
CAPTURE=${CAPTURE:-../shared/fixtures/real/splats/guitar.compressed.ply}
[ -n "${2:-}" ] || cargo build --release --example bench_lit_stages
for stage in load unlit normals maps eq12 lit; do
  ir=$(RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file=/dev/null "$BIN" "$CAPTURE" "$stage" "$N" 2>&1 \
    | sed -n 's/.*Collected : \([0-9]*\).*/\1/p')
  echo "$stage $ir"
done
