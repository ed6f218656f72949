#!/usr/bin/env bash
# Prints the trainer README's speed table as markdown: `lavl-train bench` for every agent, size
# and thread count (RAYON_NUM_THREADS=1|2), each row run RUNS times (default 3) back to back,
# printed as the median and the range of those runs. Run it on an otherwise idle machine.
# Usage: [RUNS=N] [AGENTS="lavl hiql"] trainer/bench-table.sh [extra cargo args, e.g. --no-default-features]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build --release -p lavl-trainer --bin lavl-train --quiet "$@"
BIN=${CARGO_TARGET_DIR:-target}/release/lavl-train
RUNS=${RUNS:-3}
echo "| agent | size | threads | steps/s (wall), median of $RUNS runs | range | steps per CPU-second (median) |"
echo "| --- | --- | --- | --- | --- | --- |"
for size in small paper; do
    for agent in ${AGENTS:-lavl hiql gcivl gcbc gciql qrl crl lavl-hv}; do
        for threads in 1 2; do
            runs=()
            for _ in $(seq "$RUNS"); do
                runs+=("$(RAYON_NUM_THREADS=$threads "$BIN" bench --agent "$agent" --size "$size" --json)")
            done
            python3 - "$agent" "$size" "$threads" "${runs[@]}" <<'PY'
import json, statistics, sys
agent, size, threads, *runs = sys.argv[1:]
runs = [json.loads(r) for r in runs]
wall = [r["steps_per_s"] for r in runs]
cpu = [r["steps_per_cpu_s"] for r in runs if r["steps_per_cpu_s"]]
cpu = f"{statistics.median(cpu):.2f}" if cpu else "n/a"
print(f"| {agent} | {size} | {threads} | {statistics.median(wall):.2f} "
      f"| {min(wall):.2f}-{max(wall):.2f} | {cpu} |")
PY
        done
    done
done
