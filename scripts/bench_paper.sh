#!/usr/bin/env bash
# Bakes every fixtures/paper scene as given (CPU) and prints one markdown row per scene: our
# particles, dx, substeps and simulate seconds per frame beside Table A1's s/frame (the paper's
# GPU at its own dx and N), then the fracture and damage read from report.json.
# Usage: scripts/bench_paper.sh [path/to/splatbake] [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/splatbake}
OUT=${2:-target/bench_paper}
mkdir -p "$OUT"
# Table A1's s/frame per scene (GPU, paper resolution); scenes without a row have none.
declare -A PAPER=([fig5_watermelon_mixed]=3.56 [fig5_watermelon_uniform]=3.56 [fig1_jelly_bullet]=0.39
  [pumpkin]=5.12 [kiwi]=1.58 [pineapple]=1.16 [dragonfruit]=2.27 [tosta]=3.18 [sandcastle]=2.09)
echo "| scene | particles | dx | frames | substeps | simulate s/frame | Table A1 s/frame | wall s | fragments (last, most) | softened share |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for f in fixtures/paper/*.toml; do
  name=$(basename "$f" .toml)
  start=$(date +%s.%N)
  "$BIN" --progress none bake "$f" -o "$OUT/$name" >/dev/null
  wall=$(echo "$(date +%s.%N) - $start" | bc)
  python3 - "$OUT/$name/report.json" "$name" "${PAPER[$name]:-—}" "$wall" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))
frames = len(r["diagnostics"]) - 1
sim = r["stage_wall_s"].get("simulate", 0.0)
frag = r["fragments"]
by = r.get("fragments_by_object", {})
pieces = f"{frag[-1]}, {max(frag)}" + "".join(f"; {k} {v[-1]}, {max(v)}" for k, v in by.items())
soft = ", ".join(f"{d['material']} {100 * d['softened_fraction']:.1f} %" for d in r.get("damage", [])) or "—"
print(f"| {sys.argv[2]} | {r['particles']} | {r['dx']:g} | {frames} | {r['total_substeps']} | "
      f"{sim / max(frames, 1):.3f} | {sys.argv[3]} | {float(sys.argv[4]):.1f} | {pieces} | {soft} |")
EOF
done
