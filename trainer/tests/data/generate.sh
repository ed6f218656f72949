#!/usr/bin/env bash
# Regenerates the MuJoCo-made pointmaze-medium files that tests/training.rs trains on, with
# sim-harness's noisy-oracle expert: pointmaze-medium-tiny.npz (30 episodes of 201 rows, seed 0)
# with its -val file (3 episodes), and pointmaze-medium-held-out.npz (10 episodes, seed 1). The
# trainer itself never links MuJoCo; these files are the contract between the two.
# Needs scripts/setup-mujoco.sh once.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../../.." && pwd)"
cd "$root"
export LD_LIBRARY_PATH="$root/third_party/mujoco/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
cargo run --release -p sim-harness -- generate --env pointmaze-medium-navigate \
    --episodes 30 --max-steps 201 --seed 0 --threads 1 --quiet \
    --out trainer/tests/data/pointmaze-medium-tiny.npz
# Held-out trajectories for the value-ordering check (another seed; its -val file is not used).
cargo run --release -p sim-harness -- generate --env pointmaze-medium-navigate \
    --episodes 10 --max-steps 201 --seed 1 --threads 1 --quiet \
    --out trainer/tests/data/pointmaze-medium-held-out.npz
rm trainer/tests/data/pointmaze-medium-held-out-val.npz
