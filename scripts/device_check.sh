#!/usr/bin/env bash
# The one prepared GPU check (issue 30), sized for about 8 minutes on one H100:
#   1. the GPU parity tests (every model against the CPU, both accumulator modes);
#   2. `scripts/bench_gpu.sh --device`: the peers' jelly cube at 1M particles and Figure 5's mixed
#      watermelon at the paper's dx (3e-3, about 27M particles), both accumulator modes;
# and prints every figure the BENCHMARKS table needs: particle-substeps/s, bytes per particle and
# seconds per frame beside Table A1's 3.56 s/frame.
#
# Usage:
#   scripts/device_check.sh --prepare          # here: builds .device/ (binaries to carry, < 64 MiB)
#   scripts/device_check.sh                    # there: runs the full check from .device/
#   scripts/device_check.sh --small --bin PATH # CI on lavapipe: the same steps at small sizes
# Options: --bin PATH (splatbake), --parity PATH (the gpu_parity test binary; full mode requires
# one, from --prepare or cargo), --out DIR (scratch, default a temp folder).
set -euo pipefail
cd "$(dirname "$0")/.."

small=0 prepare=0 bin="" parity="" out=""
while [ $# -gt 0 ]; do
  case "$1" in
    --small) small=1 ;;
    --prepare) prepare=1 ;;
    --bin) bin=$2; shift ;;
    --parity) parity=$2; shift ;;
    --out) out=$2; shift ;;
    *) echo "device_check: unknown option $1" >&2; exit 2 ;;
  esac
  shift
done

if [ "$prepare" = 1 ]; then
  # Stripped release binaries travel to the device (it has no Rust toolchain and no network).
  cargo build --release --bin splatbake
  test_bin=$(cargo test --release --test gpu_parity --no-run --message-format=json 2>/dev/null |
    sed -n 's/.*"executable":"\([^"]*gpu_parity[^"]*\)".*/\1/p' | tail -1)
  [ -n "$test_bin" ] || { echo "device_check: could not find the gpu_parity test binary" >&2; exit 1; }
  mkdir -p .device
  strip -o .device/splatbake target/release/splatbake
  strip -o .device/gpu_parity "$test_bin"
  # The test binary finds fixtures and the CLI through paths compiled in (CARGO_MANIFEST_DIR,
  # CARGO_BIN_EXE_splatbake): the run recreates them on the device.
  echo "$PWD" > .device/manifest_dir
  grep -qx '/.device/' .git/info/exclude 2>/dev/null || echo /.device/ >> .git/info/exclude
  du -h .device/*
  echo "carry .device and run: bash scripts/device_check.sh"
  exit 0
fi

bin=${bin:-.device/splatbake}
[ -z "$parity" ] && [ -x .device/gpu_parity ] && parity=.device/gpu_parity
[ -x "$bin" ] || { echo "device_check: no splatbake binary at $bin (run --prepare first)" >&2; exit 1; }
if [ -z "$out" ]; then out=$(mktemp -d); trap 'rm -rf "$out"' EXIT; fi
mkdir -p "$out"

echo "== device"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true

echo "== 1. GPU parity tests"
if [ -n "$parity" ]; then
  manifest=$(cat .device/manifest_dir 2>/dev/null || echo "$PWD")
  if [ "$manifest" != "$PWD" ] && [ ! -e "$manifest" ]; then
    mkdir -p "$(dirname "$manifest")" && ln -s "$PWD" "$manifest"
  fi
  mkdir -p "$manifest/target/release"
  [ -x "$manifest/target/release/splatbake" ] || cp "$bin" "$manifest/target/release/splatbake"
  "$parity" --test-threads 1
elif [ "$small" = 1 ]; then
  # CI runs `cargo test --test gpu_parity` on lavapipe in the same job; the small run checks the rest.
  echo "parity: run by cargo test in this CI job (no --parity binary given)"
else
  echo "device_check: the full check needs the gpu_parity binary (--parity or --prepare)" >&2
  exit 1
fi

echo "== 2. GPU bench and the paper watermelon"
size=$([ "$small" = 1 ] && echo --small || echo --device)
bash scripts/bench_gpu.sh "$size" "$bin" "$out"
echo "device_check: done"
