#!/usr/bin/env bash
# Times `splatbake demo` and the fixture bakes (release build) and prints each run report's
# per-stage wall times. Usage: scripts/bench_bake.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-target/bench_bake}
cargo build --release --bin splatbake
BIN=target/release/splatbake
mkdir -p "$OUT"
run() {
  local name=$1; shift
  local start end
  start=$(date +%s.%N)
  "$BIN" --progress none "$@" >/dev/null
  end=$(date +%s.%N)
  printf '%-14s %6.1f s  ' "$name" "$(echo "$end - $start" | bc)"
  python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print(r["particles"], "particles,", r["frames_written"][1], "frames,", ", ".join("%s %.2f" % kv for kv in r["stage_wall_s"].items()))' "$OUT/$name/report.json"
}
rm -rf "${OUT:?}"/*
run demo demo -o "$OUT/demo"
for f in jelly watermelon sand_castle kiwi_blade; do
  run "$f" bake "fixtures/$f.toml" -o "$OUT/$f"
done
