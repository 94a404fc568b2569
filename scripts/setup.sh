#!/usr/bin/env bash
# Installs what this project needs on a fresh machine; fast when everything is there.
#  - rustup targets thumbv7em-none-eabihf and riscv32imac-unknown-none-elf (the MCU builds)
#  - qemu-system-arm (the firmware check runs the Cortex-M4 image in QEMU)
#  - .venv with PyTorch 2.13.0 (libtorch for tch; CPU path only, Python never imports it)
#  - .venv/torch: a stable link to libtorch, which .cargo/config.toml hands to tch as LIBTORCH
# Sourced by scripts/main.sh and scripts/test.sh; safe to run on its own.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
say() { printf '[setup] %s\n' "$*" >&2; }

need_targets=()
installed="$(rustup target list --installed 2>/dev/null || true)"
for t in thumbv7em-none-eabihf riscv32imac-unknown-none-elf; do
  grep -qx "$t" <<<"$installed" || need_targets+=("$t")
done
if [ ${#need_targets[@]} -gt 0 ]; then
  say "adding rustup targets: ${need_targets[*]}"
  rustup target add "${need_targets[@]}"
fi
for c in rustfmt clippy; do
  rustup component list --installed 2>/dev/null | grep -q "^$c" || rustup component add "$c"
done

if ! command -v qemu-system-arm >/dev/null 2>&1; then
  say "installing qemu-system-arm"
  sudo_cmd=""
  [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq qemu-system-arm >/dev/null
fi

torch_lib() { ls -d .venv/lib/python3*/site-packages/torch 2>/dev/null | head -n 1; }
if [ -z "$(torch_lib)" ] || ! ls "$(torch_lib)"/lib/libtorch_cpu.so >/dev/null 2>&1; then
  say "creating .venv with PyTorch 2.13.0 for tch (about 1.3 GB, under a minute)"
  python3 -m venv .venv
  .venv/bin/pip install -q --disable-pip-version-check --no-deps \
    torch==2.13.0 nvidia-cuda-runtime==13.0.96 nvidia-cuda-cupti==13.0.85
fi
ln -sfn "$(cd "$(torch_lib)" && pwd)" .venv/torch
export LIBTORCH="$root/.venv/torch"
say "ready (LIBTORCH=$LIBTORCH)"
