#!/usr/bin/env bash
# Interleaved A/B timing of two `latency` binaries (two builds, e.g. a commit and a throwaway
# variant of it): `benches/ab.sh A_BIN B_BIN [ROUNDS] [STEPS] [DTYPES] [-- latency args]`
# (defaults 10 rounds of 30,000 steps, "f32 f16 bf16 i8"). Each round times A and B once on the
# paper-sized random antmaze policy, pinned to CPU 1 (or PIN), in alternating order, so that the host's
# drift hits both alike; prints per dtype the median of each side's medians and in how many
# rounds B was faster. PIN (default 1) is `--pin`'s value: PIN=1,0 for the two-core step
# (`-- --threads 2`). Examples, the prefetch A/B of the runtime README's Zen 3 section and the
# two-core A/B of its Zen 5 section:
#   benches/ab.sh target/release/latency /tmp/variant/release/latency 16 30000 "f32 i8" -- --kernels avx2
#   PIN=1,0 benches/ab.sh /tmp/old/release/latency target/release/latency 10 100000 "f16 bf16 i8" -- --threads 2 --kernels avx512
set -euo pipefail
A=$1
B=$2
ROUNDS=${3:-10}
STEPS=${4:-30000}
DTYPES=${5:-f32 f16 bf16 i8}
PIN=${PIN:-1}
shift $(($# < 5 ? $# : 5))
[[ ${1:-} == -- ]] && shift
median_us() { # bin dtype -> the run's median step, us
    "$1" --random antmaze --dtype "$2" --pin "$PIN" --steps "$STEPS" --warmup 5000 --json "${@:3}" |
        python3 -c 'import json, sys; print(json.load(sys.stdin)["median_us"])'
}
for dtype in $DTYPES; do
    a=()
    b=()
    for round in $(seq "$ROUNDS"); do
        if ((round % 2)); then
            a+=("$(median_us "$A" "$dtype" "$@")")
            b+=("$(median_us "$B" "$dtype" "$@")")
        else
            b+=("$(median_us "$B" "$dtype" "$@")")
            a+=("$(median_us "$A" "$dtype" "$@")")
        fi
    done
    python3 - "$dtype" "${a[*]}" "${b[*]}" <<'PY'
import statistics, sys
dtype = sys.argv[1]
a, b = ([float(v) for v in arg.split()] for arg in sys.argv[2:4])
faster = sum(y < x for x, y in zip(a, b))
fmt = lambda v: ", ".join(f"{m:.1f}" for m in v)
print(f"{dtype}: A {statistics.median(a):.1f} us, B {statistics.median(b):.1f} us (medians of "
      f"{len(a)}); B faster in {faster} of {len(a)} rounds\n  A: {fmt(a)}\n  B: {fmt(b)}")
PY
done
