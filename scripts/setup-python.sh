#!/usr/bin/env bash
# Install the Python package `lavl` (python/: lavl-runtime through PyO3, one abi3 wheel built by
# maturin) into a virtual environment, with what its tests and `python -m lavl.ogbench_eval`
# need: numpy, pytest, mypy (the stubs' check) and OGBench's own environments (ogbench==1.2.2,
# mujoco==3.17.0), all from PyPI.
#
# Usage: scripts/setup-python.sh            (the venv is .venv at the repository root)
#        LAVL_VENV=/path/to/venv scripts/setup-python.sh
# Then:  .venv/bin/python -m lavl.ogbench_eval --policy models/pointmaze-medium.bin --episodes 5
#
# Idempotent: the venv and its packages are reused; the wheel is rebuilt (cargo rebuilds only
# what changed) and reinstalled every run.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

VENV="${LAVL_VENV:-.venv}"
PY="${PYTHON:-python3}"
MATURIN_VERSION=1.16.0

if [ ! -x "$VENV/bin/python" ]; then
    if ! "$PY" -m venv "$VENV" 2>/dev/null; then
        # Debian's python3 keeps venv (ensurepip) in a package of its own.
        if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
            export DEBIAN_FRONTEND=noninteractive
            apt-get install -y -q --no-install-recommends python3-venv >/dev/null \
                || { apt-get update -q >/dev/null \
                    && apt-get install -y -q --no-install-recommends python3-venv >/dev/null; }
            rm -rf "$VENV"
            "$PY" -m venv "$VENV"
        else
            echo "setup-python: '$PY -m venv' failed; install python3-venv (or set PYTHON=...)" >&2
            exit 1
        fi
    fi
fi
VPY="$VENV/bin/python"
"$VPY" -m pip install --quiet --disable-pip-version-check \
    "maturin==$MATURIN_VERSION" numpy pytest mypy "ogbench==1.2.2" "mujoco==3.17.0"

# The wheel: maturin runs cargo in this workspace (so .cargo/config.toml's target CPU applies,
# the same code generation as the Rust runtime's) with the crate's extension-module feature.
rm -rf target/wheels/lavl-*.whl
"$VENV/bin/maturin" build --quiet --release --locked -m python/Cargo.toml --interpreter "$VPY"
wheel="$(ls target/wheels/lavl-*.whl)"
"$VPY" -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheel"
echo "setup-python: installed $(basename "$wheel") into $VENV"
