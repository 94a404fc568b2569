#!/usr/bin/env bash
# The whole test suite (what CI runs): formatting, clippy, every test, the MCU builds, and the no_std check.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
source scripts/setup.sh
export IOX2_LOG_LEVEL="${IOX2_LOG_LEVEL:-Error}"
# No incremental caches: CI builds once from scratch, and they would double the target directory's size.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
step() { printf '\n== %s ==\n' "$*"; }

step "cargo fmt --check"
cargo fmt --all -- --check
step "cargo clippy (all targets, -D warnings)"
cargo clippy --workspace --all-targets -- -D warnings
step "no_std crates for the MCU targets"
scripts/check-no-std.sh
step "cargo test --workspace"
cargo test --workspace
