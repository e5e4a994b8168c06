#!/usr/bin/env bash
# Lit against unlit at 1M, 1080p, for two builds in one interleaved run (A B A B ...), so that a
# noisy machine's drift falls on both: one JSON line per run, prefixed by the binary's name, then
# each binary's median and range of the lit/unlit ratio.
# Usage: scripts/bench_lit_ab.sh BENCH_RENDER_A BENCH_RENDER_B [ROUNDS=6] [REPEATS=3] > runs.jsonl
#   (BENCH_RENDER_*: built `bench_render` examples, e.g. copies of target/release/examples/bench_render)
set -euo pipefail
cd "$(dirname "$0")/.."
a=$1; b=$2; rounds=${3:-6}; repeats=${4:-3}
CAPTURE=${CAPTURE:-../shared/fixtures/real/splats/guitar.compressed.ply}
args=(--splats 1000000 --width 1920 --height 1080 --repeats "$repeats" --capture "$CAPTURE" --lit-ratio --json)
out=$(mktemp)
for _ in $(seq "$rounds"); do
  for bin in "$a" "$b"; do echo "$(basename "$bin") $("$bin" "${args[@]}" | tail -1)" | tee -a "$out"; done
done
python3 - "$out" <<'PY' >&2
import json, statistics, sys
runs = {}
for line in open(sys.argv[1]):
    name, js = line.split(" ", 1)
    runs.setdefault(name, []).append(json.loads(js))
for name, ds in runs.items():
    wall = [d["lit_over_unlit_wall"] for d in ds]
    cpu = [d["lit_over_unlit_cpu"] for d in ds]
    print(f"{name}: lit/unlit wall median {statistics.median(wall):.2f} ({min(wall):.2f}-{max(wall):.2f}), "
          f"CPU {statistics.median(cpu):.2f} ({min(cpu):.2f}-{max(cpu):.2f})")
PY
rm -f "$out"
