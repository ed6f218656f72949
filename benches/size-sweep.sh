#!/usr/bin/env bash
# Latency of the one-core antmaze step against the size of its weights: every hidden layer W
# wide for each W, f16 / bf16 / i8 weights, printed as a markdown table (runtime/README.md,
# "Where the weights stop fitting in L2"). `benches/size-sweep.sh [STEPS] [WIDTHS...]`
# (defaults 200,000 steps; widths 384 416 448 480 496 512 544). Each cell runs RUNS times (default
# 3, interleaved across dtypes) and shows the median of their medians and their range. Pinned
# to CPU 1, the kernels the CPU picks; run it on an otherwise idle machine.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
STEPS=${1:-200000}
shift || true
WIDTHS=("$@")
[[ ${#WIDTHS[@]} -gt 0 ]] || WIDTHS=(384 416 448 480 496 512 544)
RUNS=${RUNS:-3}
[[ $RUNS =~ ^[1-9][0-9]*$ ]] || { echo "RUNS: expected a count of 1 or more, found '$RUNS'" >&2; exit 2; }
cargo build --release -p lavl-benches --bin latency --quiet
benches/machine.sh
BIN=${CARGO_TARGET_DIR:-target}/release/latency

SUMMARY='
import json, statistics, sys
w = sys.argv[1]
by = {}
for line in sys.stdin:
    dtype, js = line.split(" ", 1)
    by.setdefault(dtype, []).append(json.loads(js))
def mb(d):
    return "%.2f MB" % (by[d][0]["step_bytes"] / 1e6)
def us(d):
    m = sorted(s["median_us"] for s in by[d])
    spread = " (%.1f-%.1f)" % (m[0], m[-1]) if len(m) > 1 else ""
    return "%.1f us%s" % (statistics.median(m), spread)
print("| %s | %s | %s | %s | %s | %s |" % (w, mb("f16"), us("f16"), us("bf16"), mb("i8"), us("i8")))
'

echo "| hidden | f16 / bf16 weights | f16 median | bf16 median | i8 weights | i8 median |"
echo "| --- | --- | --- | --- | --- | --- |"
for w in "${WIDTHS[@]}"; do
    runs=()
    for _ in $(seq "$RUNS"); do
        for dtype in f16 bf16 i8; do
            runs+=("$dtype $("$BIN" --random antmaze --hidden "$w" --dtype "$dtype" --pin 1 \
                --steps "$STEPS" --json)")
        done
    done
    printf '%s\n' "${runs[@]}" | python3 -c "$SUMMARY" "$w"
done
