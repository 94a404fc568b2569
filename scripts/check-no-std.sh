#!/usr/bin/env bash
# Builds `shared` and `agent-core` for both MCU targets and fails if `std` enters their dependency graph:
# those targets have no std, so a std dependency cannot build; and no crate in the graph may have its
# "std" feature switched on (a dependency that silently pulls std in would show up here first).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
status=0
for target in thumbv7em-none-eabihf riscv32imac-unknown-none-elf; do
  for pkg in shared agent-core; do
    cargo build -q --release -p "$pkg" --target "$target"
    std_features="$(cargo tree -q -p "$pkg" --target "$target" -e normal,features --prefix none \
      | grep -E '^[A-Za-z0-9_-]+ feature "std"' || true)"
    if [ -n "$std_features" ]; then
      echo "error: std feature enabled in the $pkg graph for $target:" >&2
      echo "$std_features" >&2
      status=1
    else
      echo "ok: $pkg builds for $target with no std in its dependency graph"
    fi
  done
done
exit $status
