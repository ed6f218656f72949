#!/usr/bin/env bash
# Fetch the MuJoCo shared library and the OGBench locomaze agent XMLs that sim-harness needs.
#
# Idempotent: reruns are cheap (nothing is downloaded when the files are already in place).
# Sources are the PyPI wheels `mujoco==3.17.0` (libmujoco.so.3.17.0) and `ogbench==1.2.2`
# (ogbench/locomaze/assets/*.xml), fetched with pip's ordinary client, never copied by hand.
#
# Result (relative to the repository root):
#   third_party/mujoco/lib/libmujoco.so.3.17.0 and libmujoco.so -> libmujoco.so.3.17.0
#   third_party/ogbench/assets/{point,ant,humanoid}.xml
set -euo pipefail

MUJOCO_VERSION=3.17.0
OGBENCH_VERSION=1.2.2

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
LIB_DIR="$ROOT/third_party/mujoco/lib"
ASSET_DIR="$ROOT/third_party/ogbench/assets"
SO="libmujoco.so.$MUJOCO_VERSION"

PY="${PYTHON:-python3}"
if ! "$PY" -m pip --version >/dev/null 2>&1; then
    echo "setup-mujoco: '$PY -m pip' is not available; install python3-pip (or set PYTHON=...)" >&2
    exit 1
fi

WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

# Extract members of a wheel (a zip) matching a glob, flattening their paths into a directory.
# Python's zipfile is used so that no `unzip` binary is needed.
extract() {
    local wheel="$1" pattern="$2" dest="$3"
    "$PY" - "$wheel" "$pattern" "$dest" <<'PYEOF'
import fnmatch, os, shutil, sys, zipfile
wheel, pattern, dest = sys.argv[1:4]
os.makedirs(dest, exist_ok=True)
n = 0
with zipfile.ZipFile(wheel) as z:
    for name in z.namelist():
        if fnmatch.fnmatch(name, pattern):
            out = os.path.join(dest, os.path.basename(name))
            with z.open(name) as src, open(out + ".part", "wb") as dst:
                shutil.copyfileobj(src, dst)
            os.replace(out + ".part", out)
            n += 1
if n == 0:
    sys.exit(f"setup-mujoco: no member of {wheel} matches {pattern}")
print(f"setup-mujoco: extracted {n} file(s) matching {pattern} into {dest}")
PYEOF
}

if [ -f "$LIB_DIR/$SO" ]; then
    echo "setup-mujoco: $LIB_DIR/$SO already present"
else
    # --no-deps: only the wheel itself; pip picks the wheel for this platform and Python.
    "$PY" -m pip download --quiet --no-deps --only-binary=:all: "mujoco==$MUJOCO_VERSION" -d "$WORK/mujoco"
    extract "$(ls "$WORK"/mujoco/mujoco-*.whl)" "mujoco/$SO" "$LIB_DIR"
fi
ln -sfn "$SO" "$LIB_DIR/libmujoco.so"

if [ -f "$ASSET_DIR/ant.xml" ] && [ -f "$ASSET_DIR/point.xml" ] && [ -f "$ASSET_DIR/humanoid.xml" ]; then
    echo "setup-mujoco: $ASSET_DIR already populated"
else
    "$PY" -m pip download --quiet --no-deps "ogbench==$OGBENCH_VERSION" -d "$WORK/ogbench"
    extract "$(ls "$WORK"/ogbench/ogbench-*.whl)" "ogbench/locomaze/assets/*.xml" "$ASSET_DIR"
fi

echo "setup-mujoco: done (MUJOCO_DYNAMIC_LINK_DIR=$LIB_DIR)"
