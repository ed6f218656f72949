#!/usr/bin/env bash
# Success of each shipped policy under each fault of `sim-harness --fault` at three levels:
# writes docs/faults.md (the whole file). Every cell is one evaluation:
#   sim-harness --policy MODEL --episodes N --seed 0 --quiet --json R.json --fault KIND=LEVEL
# Usage: scripts/fault-table.sh [--episodes-point N] [--episodes-ant N] [--out FILE]
#        (defaults 50 and 10 episodes per task: an antmaze evaluation is ~50x a pointmaze one)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
EP_POINT=50
EP_ANT=10
OUT=docs/faults.md
while [[ $# -gt 0 ]]; do
    case "$1" in
        --episodes-point) EP_POINT=$2; shift 2 ;;
        --episodes-ant) EP_ANT=$2; shift 2 ;;
        --out) OUT=$2; shift 2 ;;
        *) echo "fault-table.sh: unknown option '$1'" >&2; exit 2 ;;
    esac
done
BIN=${SIM_HARNESS:-${CARGO_TARGET_DIR:-target}/release/sim-harness}
[[ -x $BIN ]] || cargo build --release -p sim-harness
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
FAULTS=("obs-noise 0.05 0.2 0.5" "obs-delay 1 3 10" "action-delay 1 3 10" "drop 0.1 0.3 0.6"
        "nan 0.01 0.1 0.5" "stuck 1 2 4" "saturation 0.75 0.5 0.25")
success() { # MODEL EPISODES [FAULT]
    local json=$work/r.json
    "$BIN" --policy "$1" --episodes "$2" --seed 0 --quiet --json "$json" ${3:+--fault "$3"} > /dev/null
    python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); f=r["faults"] or {}; print("%.1f%%%s" % (100*r["success_rate"], " (%d fallbacks)" % f["fallbacks"] if f.get("fallbacks") else ""))' "$json"
}
{
    echo "# Shipped policies under faults"
    echo
    echo "Written by \`scripts/fault-table.sh\` ($(date -u +%F), commit $(git rev-parse --short HEAD), on"
    echo "$(nproc) vCPUs of an $(lscpu | sed -n 's/^Model name: *//p')). Each cell: \`sim-harness --policy MODEL --episodes N"
    echo "--seed 0 --fault KIND=LEVEL\`, the overall success over the five tasks, N = $EP_POINT episodes"
    echo "per task for pointmaze and $EP_ANT for antmaze. What each fault does: \`sim-harness --help\`"
    echo "and \`sim-harness/src/faults.rs\`; a NaN or an infinity in a sensed observation is refused by"
    echo "the runtime, and the controller then holds its last command (the fallbacks counted)."
    echo
    echo "| model | fault | level 1 | level 2 | level 3 |"
    echo "| --- | --- | --- | --- | --- |"
    for model in models/pointmaze-medium.bin models/antmaze-medium.bin; do
        ep=$EP_POINT
        [[ $model == *antmaze* ]] && ep=$EP_ANT
        echo "| \`$(basename "$model")\` | none | $(success "$model" "$ep") | | |"
        for f in "${FAULTS[@]}"; do
            read -r kind l1 l2 l3 <<< "$f"
            row="| \`$(basename "$model")\` | $kind"
            for l in $l1 $l2 $l3; do row+=" | $l: $(success "$model" "$ep" "$kind=$l")"; done
            echo "$row |"
        done
    done
} > "$work/table.md"
mv "$work/table.md" "$OUT"
echo "wrote $OUT"
