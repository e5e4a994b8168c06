#!/usr/bin/env bash
# Render and relight benchmark (release build). Usage: scripts/bench_render.sh [--splats N] [--width W] [--height H] [--json]
set -euo pipefail
cd "$(dirname "$0")/.."
exec cargo run --release --quiet --example bench_render -- "$@"
