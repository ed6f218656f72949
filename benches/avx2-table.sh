#!/usr/bin/env bash
# The runtime README's table for an AVX2-only CPU: `benches/avx2-table.sh [STEPS] [RUNS]`
# (defaults 1,000,000 steps, 3 runs). For each weight dtype of the paper-sized antmaze policy,
# RUNS rounds, each the floor then three single-core timings pinned to CPU 1, interleaved so
# that the host's drift hits them alike: the generic kernels, the AVX2 kernels on the row-major
# matrices (`--layout row-major`, what `Model::from_bytes` reads) and the AVX2 kernels on their
# grouped storage (what `Model::load_into` gives them). The floor is the step's weight bytes
# over the bandwidth `read_bandwidth --pin 1` measures for a buffer of that size; the table
# gives the median of the rounds' floors and their range (it drifts by a third within minutes
# on a shared host). `ONLY=grouped` times the grouped storage alone; `DTYPES="f16 i8"` picks
# dtypes (default all four). Needs AVX2, FMA and F16C; run it on an otherwise idle machine.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
STEPS=${1:-1000000}
RUNS=${2:-3}
cargo build --release -p lavl-benches --bin latency --bin read_bandwidth --quiet
benches/machine.sh
BIN=${CARGO_TARGET_DIR:-target}/release
time_one() { # dtype kernels layout -> median us
    "$BIN/latency" --random antmaze --dtype "$1" --kernels "$2" --layout "$3" --pin 1 \
        --steps "$STEPS" --warmup 10000 --json
}
ONLY=${ONLY:-all}
DTYPES=${DTYPES:-f32 f16 bf16 i8}
if [[ $ONLY == grouped ]]; then
    echo "| weights | step bytes | floor (median, range of $RUNS) | avx2, grouped ($RUNS runs) | grouped / floor |"
    echo "| --- | --- | --- | --- | --- |"
else
    echo "| weights | step bytes | floor (median, range of $RUNS) | generic ($RUNS runs) | avx2, row-major ($RUNS runs) | avx2, grouped ($RUNS runs) | grouped / row-major | grouped / floor |"
    echo "| --- | --- | --- | --- | --- | --- | --- | --- |"
fi
floor_us() { # KiB -> us for one read of that buffer
    "$BIN/read_bandwidth" --pin 1 --sizes-kib "$1" | python3 -c '
import re, sys
for line in sys.stdin:
    m = re.match(r"\| \d+ KiB .*\| ([0-9.]+) us \|", line)
    if m:
        print(m.group(1))'
}
for dtype in $DTYPES; do
    bytes=$("$BIN/latency" --random antmaze --dtype "$dtype" --steps 1 --warmup 0 --json |
        python3 -c 'import json, sys; print(json.load(sys.stdin)["step_bytes"])')
    kib=$(( (bytes + 1023) / 1024 ))
    floors=()
    runs=()
    for _ in $(seq "$RUNS"); do
        floors+=("$(floor_us "$kib")")
        if [[ $ONLY == grouped ]]; then
            runs+=("$(time_one "$dtype" avx2 own)")
        else
            runs+=("$(time_one "$dtype" generic own)" "$(time_one "$dtype" avx2 row-major)" \
                "$(time_one "$dtype" avx2 own)")
        fi
    done
    python3 - "$dtype" "$bytes" "$ONLY" "${#floors[@]}" "${floors[@]}" "${runs[@]}" <<'EOF2'
import json, statistics, sys
dtype, size, only, nf = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
floors = [float(f) for f in sys.argv[5:5 + nf]]
medians = [json.loads(j)["median_us"] for j in sys.argv[5 + nf:]]
mid = statistics.median
floor = mid(floors)
cell = lambda v: ", ".join(f"{m:.1f}" for m in v) + " us"
fcell = f"{floor:.1f} us ({min(floors):.1f}-{max(floors):.1f})"
if only == "grouped":
    print(f"| {dtype} | {size / 1e6:.2f} MB | {fcell} | {cell(medians)} | {mid(medians) / floor:.2f}x |")
else:
    generic, rows, grouped = medians[0::3], medians[1::3], medians[2::3]
    print(f"| {dtype} | {size / 1e6:.2f} MB | {fcell} | {cell(generic)} | {cell(rows)} | "
          f"{cell(grouped)} | {mid(grouped) / mid(rows):.2f}x | {mid(grouped) / floor:.2f}x |")
EOF2
done
