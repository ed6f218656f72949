#!/usr/bin/env bash
# Prints the trainer README's speed table as markdown: `lavl-train bench` for every agent, size
# and thread count (RAYON_NUM_THREADS=1|2), one row at a time. Run it on an otherwise idle machine.
# Usage: trainer/bench-table.sh [extra cargo args, e.g. --no-default-features]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build --release -p lavl-trainer --bin lavl-train --quiet "$@"
BIN=${CARGO_TARGET_DIR:-target}/release/lavl-train
echo "| agent | size | threads | steps/s (wall) | steps per CPU-second |"
echo "| --- | --- | --- | --- | --- |"
for size in small paper; do
    for agent in lavl hiql gcivl; do
        for threads in 1 2; do
            json=$(RAYON_NUM_THREADS=$threads "$BIN" bench --agent "$agent" --size "$size" --json)
            python3 - "$agent" "$size" "$threads" "$json" <<'PY'
import json, sys
agent, size, threads, js = sys.argv[1:]
r = json.loads(js)
cpu = r["steps_per_cpu_s"]
print(f"| {agent} | {size} | {threads} | {r['steps_per_s']:.2f} | {cpu:.2f} |" if cpu else
      f"| {agent} | {size} | {threads} | {r['steps_per_s']:.2f} | n/a |")
PY
        done
    done
done
