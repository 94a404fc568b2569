#!/usr/bin/env bash
# Firmware figures for the small (29-64-64-5) and the paper (29-512-512-5) profiles:
# builds the Cortex-M4 images, records a 600-step trace (three robots crossing, or --trace crowd:
# seventeen on a circle), replays it on the host and in QEMU
# mps2-an386 under -icount shift=0, and prints identical_steps, instr_per_step, instr_per_mac,
# flash_bytes, ram_bytes, stack_bytes (and more) per profile. Needs qemu-system-arm.
#   scripts/firmware-bench.sh [--json | --profile] [--steps N] [--only small|paper] [--trace crossing|crowd]
# (--profile: PC-sampling profile of the step, needs llvm-symbolizer; --only: one profile, no RISC-V)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export FIRMWARE_BENCH_DIR="${FIRMWARE_BENCH_DIR:-$root/target/firmware-bench}"
cargo build -q --release --manifest-path firmware/trace/Cargo.toml --features std --bin firmware-bench \
  --target-dir "$FIRMWARE_BENCH_DIR/host"
exec "$FIRMWARE_BENCH_DIR/host/release/firmware-bench" "$@"
