#!/usr/bin/env bash
# The solver against the peers in one run, both orders: A B A B A at 97 336 particles
# (ours 100 substeps, the peers 40), then A B A at 1 000 000 (10 substeps each), then ours at
# 1 and 2 threads. With OLD, every A runs the old binary and then the new one (A-B-A old/new).
# Usage: scripts/bench_solver_peers.sh [NEW_BIN] [OLD_BIN]   (NEW defaults to the release build)
# One JSON object per line, each with "who" and "utc"; PEERS_VENV as ../shared/bench/peers/run.sh.
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
new=${1:-$here/target/release/splatbake}
old=${2:-}
peers=${PEERS_DIR:-$here/../shared/bench/peers}
stamp() { python3 -c 'import json,sys,datetime;d=json.loads(sys.stdin.read());d["who"]=sys.argv[1];d["utc"]=datetime.datetime.now(datetime.timezone.utc).strftime("%H:%M:%S");print(json.dumps(d))' "$1"; }
ours() { # N SUBSTEPS [THREADS]
  local t=${3:+--threads $3}
  if [[ -n $old ]]; then "$old" bench mpm --particles "$1" --substeps "$2" --runs 3 $t --json | stamp "old $1 ${3:-2}t"; fi
  "$new" bench mpm --particles "$1" --substeps "$2" --runs 3 $t --json | stamp "new $1 ${3:-2}t"
}
them() { # N SUBSTEPS
  "$peers/run.sh" "$1" "$2" | while read -r line; do echo "$line" | stamp "peers $1"; done
}
ours 97336 100; them 97336 40; ours 97336 100; them 97336 40; ours 97336 100
ours 1000000 10; them 1000000 10; ours 1000000 10
ours 97336 100 1; ours 1000000 10 1
