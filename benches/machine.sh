#!/usr/bin/env bash
# One line naming the machine a table is measured on, for the line above the table (every
# figure in a README names its machine): the CPU as /proc/cpuinfo and lscpu give it (model name,
# family and model, the SIMD sets the kernels choose between, L2 and L3), the CPUs online, the
# commit and the time. The table scripts (avx2-table.sh, latency-table.sh, size-sweep.sh) print it
# first.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
field() { grep -m1 "^$1" /proc/cpuinfo 2>/dev/null | cut -d: -f2- | xargs || true; }
flags=" $(field flags) "
sets=()
for f in avx512f avx512_bf16 avx_vnni avx2 fma f16c; do
    [[ $flags == *" $f "* ]] && sets+=("$f")
done
cache() { lscpu 2>/dev/null | grep -m1 "^$1 cache" | cut -d: -f2- | xargs || true; }
commit=$(git rev-parse --short HEAD 2>/dev/null || echo "no git")
# Modified: the timed code (the runtime, the benches, the build flags) differs from the commit.
[[ -n $(git status --porcelain -- runtime benches .cargo Cargo.lock 2>/dev/null) ]] &&
    commit="$commit (modified)"
echo "machine: $(field 'model name'), family $(field 'cpu family') model $(field 'model')," \
    "${sets[*]:-no AVX}; L2 $(cache L2), L3 $(cache L3); $(nproc) CPUs online;" \
    "commit $commit; $(date -u '+%F %T UTC')"
