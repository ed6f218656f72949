#!/usr/bin/env bash
# Everything CI checks, from a fresh clone: set-up, format, lints, docs, tests (release profile,
# so burn is built once), the Python package (its wheel, installed into .venv, and pytest), the
# no_std build for Cortex-M and a run of the runtime on an emulated Cortex-M4F (QEMU, installed
# with apt when missing and the script runs as root), the runtime's tests for aarch64 Linux
# under qemu-aarch64 (likewise), and a short fuzz run when nightly exists.
# Usage: scripts/test.sh            (README's test command; .ci/run calls it)
#        LAVL_FUZZ_SECONDS=0 scripts/test.sh   to skip the fuzz smoke run
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
step() { printf '\n==> %s  (%s)\n' "$*" "$(date +%T)"; }
# apt_for CMD PKG...: installs Debian's PKGs when CMD is missing and the script runs as root
# (the package lists may need a refresh on a fresh machine); true when CMD exists afterwards.
apt_for() {
    local cmd=$1
    shift
    if ! command -v "$cmd" >/dev/null 2>&1; then
        if [ "$(id -u)" = 0 ]; then
            export DEBIAN_FRONTEND=noninteractive
            apt-get install -y -q --no-install-recommends "$@" >/dev/null \
                || { apt-get update -q >/dev/null \
                    && apt-get install -y -q --no-install-recommends "$@" >/dev/null; } \
                || echo "apt could not install $*"
        else
            echo "$cmd is missing and this script is not root, so it cannot install $*"
        fi
    fi
    command -v "$cmd" >/dev/null 2>&1
}

step "set-up: MuJoCo library and OGBench agent models (PyPI wheels)"
scripts/setup-mujoco.sh

step "format"
cargo fmt --all -- --check

step "build (release profile, every target; also the C static library the C example test links)"
# Every target, so that the dev-dependencies' features (half's defaults from the runtime's and
# exporter's tests, criterion's on either and regex, ...) are unified into this build as
# `cargo test` unifies them: without them the test step built burn and its dependencies again.
cargo build --release --workspace --locked --all-targets

step "test (release profile)"
cargo test --release --workspace --locked --no-fail-fast

step "clippy"
cargo clippy --release --workspace --all-targets --locked -- -D warnings

step "docs"
RUSTDOCFLAGS="-D warnings" cargo doc --release --workspace --no-deps --locked

step "Python package: wheel (maturin) into .venv with numpy, pytest, OGBench; pytest"
scripts/setup-python.sh
reference="$(mktemp -d)"
# The Rust runtime's outputs the bit-for-bit tests compare with (already built by `cargo test`).
cargo run --quiet --release --locked -p lavl-python --example reference -- "$reference"
# From the repository root, so `import lavl` is the installed wheel, not python/lavl's sources.
# pytest exits 5 when it collects no test, which `set -e` fails like any other non-zero code.
LAVL_REFERENCE_DIR="$reference" LAVL_SIM_HARNESS="${LAVL_SIM_HARNESS:-${CARGO_TARGET_DIR:-target}/release/sim-harness}" \
    "${LAVL_VENV:-.venv}/bin/python" -m pytest -p no:cacheprovider python/tests
rm -rf "$reference"
# The results bookkeeping of scripts/results.sh on synthetic records.
python3 scripts/results_table.py selftest
# The value-profile reader of docs/results.md's task-2 diagnosis, on synthetic files.
python3 scripts/value_cells.py selftest

step "no_std build: lavl-runtime for thumbv7em-none-eabihf"
thumb=no
if rustup target list --installed 2>/dev/null | grep -qx thumbv7em-none-eabihf \
    || rustup target add thumbv7em-none-eabihf; then
    thumb=yes
    cargo build --release --locked -p lavl-runtime --target thumbv7em-none-eabihf
    # The host's clippy does not see code that only these targets compile (or leave unused).
    cargo clippy --release --locked -p lavl-runtime --target thumbv7em-none-eabihf -- -D warnings
else
    echo "SKIPPED: the thumbv7em-none-eabihf standard library is not installed and rustup could not fetch it"
fi

step "Cortex-M4F: lavl-runtime under QEMU, the host's bits (runtime/cortex-m)"
if [ "$thumb" = no ]; then
    echo "SKIPPED: no thumbv7em-none-eabihf standard library (see the no_std build above)"
else
    if apt_for qemu-system-arm qemu-system-arm; then
        (
            cd runtime/cortex-m
            cargo fmt -- --check
            cargo clippy --release --locked -- -D warnings
            # A hung guest must not hang CI (the firmware exits QEMU on a fault too).
            timeout 600 cargo run --release --locked
        )
    else
        echo "SKIPPED: no qemu-system-arm (Debian: apt-get install qemu-system-arm)"
    fi
fi

step "aarch64 Linux: lavl-runtime's tests under qemu-aarch64 (NEON kernels against the portable bits)"
if ! { rustup target list --installed 2>/dev/null | grep -qx aarch64-unknown-linux-gnu \
    || rustup target add aarch64-unknown-linux-gnu; }; then
    echo "SKIPPED: the aarch64-unknown-linux-gnu standard library is not installed and rustup could not fetch it"
elif apt_for aarch64-linux-gnu-gcc gcc-aarch64-linux-gnu libc6-dev-arm64-cross \
    && apt_for qemu-aarch64 qemu-user; then
    # Linker and runner: .cargo/config.toml. QEMU's default CPU ("max") has DotProd, so
    # Kernels::NeonDot is tested there; a Cortex-A53 has none (the NEON kernels alone).
    cargo clippy --release --locked -p lavl-runtime --target aarch64-unknown-linux-gnu --all-targets -- -D warnings
    cargo test --release --locked -p lavl-runtime --target aarch64-unknown-linux-gnu
    QEMU_CPU=cortex-a53 cargo test --release --locked -p lavl-runtime --target aarch64-unknown-linux-gnu
else
    echo "SKIPPED: no aarch64 cross toolchain or qemu-aarch64 (Debian: apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user)"
fi

step "fuzz corpus replay (stable): every corpus file through its target's checks"
cargo test --release --locked --manifest-path fuzz/Cargo.toml

step "fuzz smoke runs: the blob loader (raw and with the CRC resealed), the .npz reader, the exporter on checkpoints, the config parser"
seconds="${LAVL_FUZZ_SECONDS:-30}"
if [ "$seconds" = 0 ]; then
    echo "skipped: LAVL_FUZZ_SECONDS=0"
elif ! cargo +nightly --version >/dev/null 2>&1; then
    echo "skipped: no nightly toolchain (cargo fuzz needs one); run: cd fuzz && cargo +nightly fuzz run load"
else
    if command -v cargo-fuzz >/dev/null 2>&1 || cargo install cargo-fuzz --locked --version 0.13.2; then
        for target in load load_resealed npz checkpoint config; do
            # A copy of the corpus: libFuzzer adds what it finds to the directory it is given.
            # The blob targets share the seeds of corpus/load.
            work="$(mktemp -d)"
            case $target in load*) cp fuzz/corpus/load/* "$work/" ;; esac
            if [ -d "fuzz/corpus/$target" ]; then cp "fuzz/corpus/$target"/* "$work/" 2>/dev/null || true; fi
            (cd fuzz && cargo +nightly fuzz run "$target" "$work" -- -max_total_time="$seconds" -timeout=10)
            rm -rf "$work"
        done
    else
        echo "SKIPPED: cargo-fuzz is not installed and could not be installed"
    fi
fi

step "all checks passed"
