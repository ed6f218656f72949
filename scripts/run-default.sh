#!/usr/bin/env bash
# README's main command: evaluate the shipped default policy in MuJoCo as OGBench does (five
# evaluation tasks x 50 episodes, mean action, clipped), with lavl-runtime in the loop.
# Set-up included: fetches the MuJoCo library and OGBench's agent models (PyPI wheels) and builds
# the harness. Extra arguments go to sim-harness, e.g. `scripts/run-default.sh --episodes 10`.
# Another shipped model: LAVL_MODEL=models/other.bin scripts/run-default.sh
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
MODEL="${LAVL_MODEL:-models/antmaze-medium.bin}"
scripts/setup-mujoco.sh
cargo build --release --locked -p sim-harness
mkdir -p runs
exec "${CARGO_TARGET_DIR:-target}/release/sim-harness" --policy "$MODEL" --json "${LAVL_REPORT:-runs/default-eval.json}" "$@"
