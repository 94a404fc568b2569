#!/usr/bin/env bash
# The main job: a short CMA-SA&CC training run on Env1 (trainer and sim as two processes over iceoryx2),
# then the paper's evaluation and a report under runs/<name>/. Extra arguments go to `host-trainer train`
# (e.g. --budget-minutes 10, --config configs/env2.toml).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
source scripts/setup.sh
export IOX2_LOG_LEVEL="${IOX2_LOG_LEVEL:-Error}"
cargo build --release -q -p host-trainer -p sim-host
# Defaults only for what the caller did not give (the CLI refuses a flag given twice).
args=("$@")
case " $* " in *" --budget-minutes"*) ;; *) args=(--budget-minutes 5 "${args[@]}") ;; esac
case " $* " in *" --config"*) ;; *) args=(--config configs/env1.toml "${args[@]}") ;; esac
exec "${CARGO_TARGET_DIR:-target}/release/host-trainer" train "${args[@]}"
