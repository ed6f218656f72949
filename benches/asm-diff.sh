#!/usr/bin/env bash
# Which of lavl-runtime's functions compile to different x86_64 machine code at two commits:
# `benches/asm-diff.sh OLD NEW [NAME...]`. It builds the runtime library at each commit (release
# profile, the repository's x86-64-v3 flags) with `--emit asm`, and for every function whose
# mangled name contains a NAME (default: every function both builds have) prints its
# instruction counts at OLD and NEW and how many instructions differ once local labels, symbol
# hashes and constant-pool names are renumbered. A kernel that times differently between the
# commits but whose code did not change points at what surrounds it, or at code placement.
# Needs no AVX-512 CPU: it reads code, it runs none of it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
[[ $# -ge 2 ]] || { echo "usage: $0 OLD NEW [NAME...]" >&2; exit 2; }
OLD=$1 NEW=$2
shift 2
WORK=$(mktemp -d)
trap 'git worktree remove --force "$WORK/old" 2>/dev/null || true;
      git worktree remove --force "$WORK/new" 2>/dev/null || true; rm -rf "$WORK"' EXIT
for side in old new; do
    rev=$OLD
    [[ $side == new ]] && rev=$NEW
    git worktree add --quiet --detach "$WORK/$side" "$rev"
    (cd "$WORK/$side" && CARGO_TARGET_DIR="$WORK/target-$side" \
        cargo rustc --quiet --release --locked -p lavl-runtime --lib -- --emit asm)
    cat "$WORK/target-$side"/release/deps/lavl_runtime-*.s > "$WORK/$side.s"
done
python3 - "$WORK/old.s" "$WORK/new.s" "$@" <<'EOF'
import difflib
import re
import sys

def functions(path):
    """Mangled name (hash removed) -> normalised instruction lines."""
    out, name, body = {}, None, []
    for line in open(path):
        line = line.rstrip("\n")
        m = re.match(r"^(_ZN\S*?)17h[0-9a-f]{16}E(\.llvm\.\d+)?:$", line)
        if m:
            name, body = m.group(1), []
            continue
        if name is None:
            continue
        if line.startswith(".Lfunc_end"):
            out[name] = normalise(body)
            name = None
            continue
        s = line.split("#")[0].strip()
        if s and not s.startswith("."):
            body.append(s)
        elif s.startswith(".L") and s.endswith(":"):
            body.append(s)
    return out

def normalise(body):
    labels = {}
    def label(m):
        return labels.setdefault(m.group(0), f"L{len(labels)}")
    res = []
    for s in body:
        s = re.sub(r"\.Lanon\.[0-9a-f]+\.\d+", "ANON", s)
        s = re.sub(r"\.L[A-Za-z]*\d+(_\d+)?", label, s)
        s = re.sub(r"17h[0-9a-f]{16}E(\.llvm\.\d+)?", "", s)
        res.append(s)
    return res

old, new = functions(sys.argv[1]), functions(sys.argv[2])
wanted = sys.argv[3:]
names = sorted(n for n in old.keys() & new.keys() if not wanted or any(w in n for w in wanted))
print("| function | instructions (old / new) | differing |")
print("| --- | --- | --- |")
for n in names:
    a = [s for s in old[n] if not s.endswith(":")]
    b = [s for s in new[n] if not s.endswith(":")]
    same = old[n] == new[n]
    ops = difflib.SequenceMatcher(None, a, b, autojunk=False).get_opcodes()
    diff = sum(max(i2 - i1, j2 - j1) for op, i1, i2, j1, j2 in ops if op != "equal")
    print(f"| `{n}` | {len(a)} / {len(b)} | {'identical' if same else diff} |")
for label, only in (("only at OLD", old.keys() - new.keys()), ("only at NEW", new.keys() - old.keys())):
    hits = sorted(n for n in only if not wanted or any(w in n for w in wanted))
    if hits:
        print(f"\n{label}: " + ", ".join(f"`{n}`" for n in hits))
EOF
