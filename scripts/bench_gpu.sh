#!/usr/bin/env bash
# GPU backend figures for BENCHMARKS.md: the peers' jelly cube (n_grid 100 over [0, 2]³, so at most
# ~8M particles fit at 8 per cell) at 100k, 1M and 3.4M particles, float and fixed-point
# (deterministic) accumulators. Usage: scripts/bench_gpu.sh [path/to/splatbake]
set -euo pipefail
BIN=${1:-target/release/splatbake}
for n in 100000 1000000 3375000; do
  for mode in "" "--deterministic"; do
    "$BIN" bench mpm --backend gpu --particles "$n" --substeps 200 --runs 3 --json $mode
  done
done
