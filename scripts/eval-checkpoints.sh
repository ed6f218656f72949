#!/usr/bin/env bash
# Evaluates every checkpoint of a folder the same way, to choose one to ship on one evaluation
# seed and report it on another (the choice is then not fitted to the reported episodes):
#
#   scripts/eval-checkpoints.sh [--episodes N] [--seed S] [--out DIR] CHECKPOINT...
#
# For each CHECKPOINT (a lavl-train safetensors file): lavl-export CHECKPOINT --out
# DIR/NAME.bin, then sim-harness --policy DIR/NAME.bin --episodes N --seed S --json
# DIR/NAME.seedS.eval.json (skipped when that report exists). Prints one row per checkpoint:
# its train_steps, overall success and per-task success. Defaults: 50 episodes per task (OGBench's),
# seed 1, DIR runs/eval-checkpoints. Binaries: $SIM_HARNESS, $LAVL_EXPORT (default: built with
# cargo into ${CARGO_TARGET_DIR:-target}/release).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
EPISODES=50
SEED=1
OUT=runs/eval-checkpoints
while [[ $# -gt 0 ]]; do
    case $1 in
        --episodes) EPISODES=$2; shift 2 ;;
        --seed) SEED=$2; shift 2 ;;
        --out) OUT=$2; shift 2 ;;
        -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
        --*) echo "eval-checkpoints.sh: unknown option $1" >&2; exit 2 ;;
        *) break ;;
    esac
done
[[ $# -gt 0 ]] || { echo "eval-checkpoints.sh: no checkpoint given (see --help)" >&2; exit 2; }
BIN="${CARGO_TARGET_DIR:-target}/release"
SIM_HARNESS=${SIM_HARNESS:-$BIN/sim-harness}
LAVL_EXPORT=${LAVL_EXPORT:-$BIN/lavl-export}
if [[ ! -x $SIM_HARNESS || ! -x $LAVL_EXPORT ]]; then
    scripts/setup-mujoco.sh >/dev/null
    cargo build --release --locked -p sim-harness -p lavl-exporter
fi
mkdir -p "$OUT"
printf '| checkpoint | steps | success (seed %s, %s episodes per task) | per task |\n| --- | --- | --- | --- |\n' "$SEED" "$EPISODES"
for ck in "$@"; do
    name=$(basename "$ck" .safetensors)
    steps=$(python3 scripts/results_table.py ckpt-step "$ck")
    blob=$OUT/$name.bin
    report=$OUT/$name.seed$SEED.eval.json
    if [[ ! -e $report || $report -ot $ck ]]; then
        if ! log=$("$LAVL_EXPORT" "$ck" --out "$blob" 2>&1); then echo "$log" >&2; exit 1; fi
        "$SIM_HARNESS" --policy "$blob" --episodes "$EPISODES" --seed "$SEED" --quiet --json "$report" >/dev/null
    fi
    python3 - "$report" "$ck" "$steps" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
tasks = ", ".join(f"{100 * t['success_rate']:.0f}" for t in r["tasks"])
print(f"| {sys.argv[2]} | {int(sys.argv[3]):,} | {100 * r['success_rate']:.1f}% | {tasks} |")
PY
done
