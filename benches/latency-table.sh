#!/usr/bin/env bash
# Runs every row of the latency table in benches/README.md and runtime/README.md and prints
# it as markdown: `benches/latency-table.sh [STEPS] [EVICT_STEPS]` (defaults 1,000,000 hot and
# 100,000 with 16 MiB evicted between steps). Rows name their kernel set (`--kernels`; the
# avx512 rows need an AVX-512 CPU, the avxvnni row an AVX-VNNI one, the avx2 rows AVX2, FMA and
# F16C). One row at a time; run it
# on an otherwise idle machine (single-core rows pin to CPU 1, two-core rows to CPUs 1 and 0).
# ROWS_MATCHING=REGEX runs only the rows whose "policy dtype kernels threads" matches it, e.g.
# ROWS_MATCHING='antmaze i8 .* 1$' benches/latency-table.sh.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
STEPS=${1:-1000000}
EVICT_STEPS=${2:-100000}
cargo build --release -p lavl-benches --bin latency --quiet
benches/machine.sh
BIN=${CARGO_TARGET_DIR:-target}/release/latency

# policy dtype kernels threads evict_bytes steps
ROWS=(
    "antmaze f32 generic 1 0 $STEPS"
    "antmaze f32 avx512 1 0 $STEPS"
    "antmaze f16 generic 1 0 $STEPS"
    "antmaze f16 avx512 1 0 $STEPS"
    "antmaze bf16 generic 1 0 $STEPS"
    "antmaze bf16 avx512 1 0 $STEPS"
    "antmaze i8 generic 1 0 $STEPS"
    "antmaze i8 avx512 1 0 $STEPS"
    "antmaze i8 avxvnni 1 0 $STEPS"
    "antmaze f32 avx2 1 0 $STEPS"
    "antmaze f16 avx2 1 0 $STEPS"
    "antmaze bf16 avx2 1 0 $STEPS"
    "antmaze i8 avx2 1 0 $STEPS"
    "humanoid f32 avx512 1 0 $STEPS"
    "antmaze f32 avx512 2 0 $STEPS"
    "antmaze f16 avx512 2 0 $STEPS"
    "antmaze bf16 avx512 2 0 $STEPS"
    "antmaze i8 avx512 2 0 $STEPS"
    "antmaze f32 avx512 1 16777216 $EVICT_STEPS"
    "antmaze i8 avx512 1 16777216 $EVICT_STEPS"
    "antmaze f16 avx512 2 16777216 $EVICT_STEPS"
)
echo "| policy | weights | kernels | threads | cache | steps | median | p99 | p99.9 | max | p99.9 / median |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for row in "${ROWS[@]}"; do
    read -r policy dtype kernels threads evict steps <<< "$row"
    [[ "$policy $dtype $kernels $threads" =~ ${ROWS_MATCHING:-.} ]] || continue
    pin=1
    [[ $threads == 2 ]] && pin=1,0
    json=$("$BIN" --random "$policy" --dtype "$dtype" --threads "$threads" --pin "$pin" \
        --evict-bytes "$evict" --steps "$steps" --kernels "$kernels" --json)
    python3 - "$policy" "$dtype" "$threads" "$evict" "$json" <<'EOF'
import json, sys
policy, dtype, threads, evict, js = sys.argv[1:]
s = json.loads(js)
cache = "hot" if evict == "0" else f"{int(evict) >> 20} MiB evicted"
us = lambda v: f"{v:.1f} us" if v < 1000 else f"{v / 1000:.1f} ms"
print(f"| {policy} | {dtype} | {s['kernels']} | {threads} | {cache} | {s['steps']:,} | {us(s['median_us'])} | "
      f"{us(s['p99_us'])} | {us(s['p999_us'])} | {us(s['max_us'])} | {s['p999_us'] / s['median_us']:.2f}x |")
EOF
done
