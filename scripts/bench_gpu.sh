#!/usr/bin/env bash
# GPU backend figures for BENCHMARKS.md, float and fixed-point (deterministic) accumulators:
#   - the peers' jelly cube (n_grid 100 over [0, 2]³, so at most ~8M particles at 8 per cell);
#   - Figure 5's mixed watermelon (fixtures/paper/fig5_watermelon_mixed.toml) at a given dx, two
#     simulated frames of 200 substeps, without caches or lights: seconds per frame against
#     Table A1's 3.56 s/frame at the paper's dx 3e-3 (about 27M particles).
# Usage: scripts/bench_gpu.sh [--small | --device | --full] [path/to/splatbake] [scratch folder]
#   --full (default): cube at 100k, 1M and 3.4M, 200 substeps, median of 3; the melon at dx 3e-3
#   --device: what scripts/device_check.sh runs in its budget: cube at 1M; the melon at dx 3e-3
#   --small: CI on lavapipe: cube at 20k, 20 substeps, 1 run; the melon at the fixture's dx 0.03
set -euo pipefail
cd "$(dirname "$0")/.."
size=--full
case "${1:-}" in --small | --device | --full) size=$1; shift ;; esac
BIN=${1:-target/release/splatbake}
OUT=${2:-$(mktemp -d)}
mkdir -p "$OUT"
case "$size" in
  --small) cubes="20000" substeps=20 runs=1 melon_dx=0.03 ;;
  --device) cubes="1000000" substeps=200 runs=3 melon_dx=0.003 ;;
  --full) cubes="100000 1000000 3375000" substeps=200 runs=3 melon_dx=0.003 ;;
esac

: > "$OUT/bench.jsonl"
for n in $cubes; do
  for mode in "" "--deterministic"; do
    "$BIN" bench mpm --backend gpu --particles "$n" --substeps "$substeps" --runs "$runs" --json $mode \
      | tee -a "$OUT/bench.jsonl"
  done
done
python3 - "$OUT/bench.jsonl" <<'PY'
import json, sys
for line in open(sys.argv[1]):
    r = json.loads(line)
    print(f"cube: {r['backend']}: {r['particles']} particles: {r['particle_substeps_per_s']:.4g} "
          f"particle-substeps/s, {r['bytes_per_particle']:.1f} B/particle")
PY

# Only the solver's time is wanted: no caches, no lights (a relit PLY at 27M is 1.7 GB a frame).
for det in false true; do
  scene="$OUT/melon_$det.toml"
  awk -v det="$det" '
    /^\[/ { skip = ($0 == "[[lights]]" || $0 == "[camera]") }
    /^formats = / { print "formats = []"; next }
    /^\[simulation\]$/ { print; print "deterministic = " det; next }
    !skip { print }' fixtures/paper/fig5_watermelon_mixed.toml > "$scene"
  "$BIN" bake "$scene" -o "$OUT/melon_$det" --dx "$melon_dx" --frames 0..3 --backend gpu --progress none --force
  python3 - "$OUT/melon_$det/report.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
sim = r["stage_wall_s"]["simulate"]
frames = r["frames_written"][1] - r["frames_written"][0] - 1
mem = r["memory"]
print(f"watermelon: {r['backend']}: {r['particles']} particles at dx {r['dx']}: "
      f"{sim / max(frames, 1):.3f} s/frame simulate ({r['total_substeps']} substeps, "
      f"{r['particles'] * r['total_substeps'] / sim:.4g} particle-substeps/s), Table A1 3.56 s/frame; "
      f"memory estimate {mem['total_bytes'] / 2**30:.2f} GiB, "
      f"peak RSS {mem.get('measured_peak_rss_bytes', 0) / 2**30:.2f} GiB")
PY
done
