#!/usr/bin/env bash
# The bad-input table of docs/bad-input.md: each CLI (lavl-train, lavl-export, sim-harness) run
# on malformed inputs made here from a small valid dataset, checkpoint and blob, printing the
# exit code and the error (with its causes) as markdown. Each row's error is also pinned by a
# test (the table's last column).
#   scripts/bad-input-table.sh            (builds the three binaries when $LAVL_TRAIN,
#                                          $LAVL_EXPORT, $SIM_HARNESS are not set)
# Needs numpy (the project's .venv from scripts/setup-python.sh, or $PYTHON).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
BIN=${CARGO_TARGET_DIR:-target}/release
if [[ -z ${LAVL_TRAIN:-} || -z ${LAVL_EXPORT:-} || -z ${SIM_HARNESS:-} ]]; then
    cargo build --release --quiet -p lavl-trainer -p lavl-exporter -p sim-harness
fi
TRAIN=${LAVL_TRAIN:-$BIN/lavl-train}
EXPORT=${LAVL_EXPORT:-$BIN/lavl-export}
HARNESS=${SIM_HARNESS:-$BIN/sim-harness}
PY=${PYTHON:-.venv/bin/python}
export RUST_BACKTRACE=0
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# A valid small dataset, a 2-step checkpoint and its blob.
"$HARNESS" generate --env pointmaze-medium-navigate --episodes 10 --max-steps 60 --seed 0 --quiet \
    --out "$work/ok.npz" > /dev/null
"$TRAIN" --dataset "$work/ok.npz" --agent lavl --preset pointmaze-medium-navigate --steps 2 \
    --no-progress --out "$work/run" > /dev/null 2>&1
"$EXPORT" "$work/run/checkpoint.safetensors" --out "$work/ok.bin" > /dev/null

# Malformed copies of the dataset (numpy rewrites one array each).
"$PY" - "$work" <<'EOF'
import sys, numpy as np
w = sys.argv[1]
d = dict(np.load(f"{w}/ok.npz"))
def save(name, **change):
    e = dict(d)
    for k, v in change.items():
        if v is None:
            e.pop(k)
        else:
            e[k] = v
    np.savez(f"{w}/{name}.npz", **e)
save("missing-actions", actions=None)
save("f64-observations", observations=d["observations"].astype(np.float64))
save("flat-observations", observations=d["observations"].reshape(-1))
nan = d["observations"].copy(); nan[4, 1] = np.nan
save("nan-row", observations=nan)
save("int-terminals", terminals=d["terminals"].astype(np.int8))
save("short-actions", actions=d["actions"][:-1])
EOF
head -c 1000 "$work/ok.npz" > "$work/truncated.npz"
head -c 2000 "$work/run/checkpoint.safetensors" > "$work/truncated.safetensors"
head -c 300 "$work/ok.bin" > "$work/truncated.bin"
printf 'batch_sizee = 4\n' > "$work/unknown-field.toml"
printf 'batch_size = "big"\n' > "$work/wrong-type.toml"
printf 'agent = "sac"\n' > "$work/unknown-agent.toml"
printf 'lr = = 1\n' > "$work/not-toml.toml"
printf '[1, 2]\n' > "$work/not-an-object.json"

echo "| CLI | input | exit | error | test |"
echo "| --- | --- | --- | --- | --- |"
train() { "$TRAIN" --dataset "$1" --agent lavl --preset pointmaze-medium-navigate --steps 2 --no-progress --out "$work/bad-run" "${@:2}"; }
while IFS='|' read -r cli what test cmd; do
    set +e
    eval "$cmd" > "$work/out" 2> "$work/err"
    rc=$?
    set -e
    # The error and its causes (anyhow's "Caused by:" lines) on one line; a command that
    # reports on stdout (`inspect`) is read there.
    [[ -s $work/err ]] || cp "$work/out" "$work/err"
    err=$(grep -v -e '^[[:space:]]*$' -e '^Caused by:' "$work/err" | head -3 | sed 's/^[[:space:]]*//' | paste -sd ' ' || true)
    err=${err//$work\//}
    err=${err//|/\\|}
    printf '| %s | %s | %s | %s | %s |\n' "$cli" "$what" "$rc" "$err" "$test"
done <<EOF
lavl-train|an .npz without \`actions\`|trainer/tests/npz.rs rejects_missing_observations (any required array)|train $work/missing-actions.npz
lavl-train|float64 observations|trainer/tests/npz.rs rejects_float64_observations|train $work/f64-observations.npz
lavl-train|1-D observations|trainer/tests/npz.rs rejects_one_dimensional_observations|train $work/flat-observations.npz
lavl-train|a NaN in row 4|trainer/tests/npz.rs rejects_non_finite_observations|train $work/nan-row.npz
lavl-train|int8 terminals|trainer/tests/npz.rs rejects_non_bool_terminals|train $work/int-terminals.npz
lavl-train|one action row fewer than observations|trainer/tests/npz.rs rejects_action_row_mismatch|train $work/short-actions.npz
lavl-train|a truncated .npz|trainer/tests/npz.rs rejects_a_truncated_npz|train $work/truncated.npz
lavl-train|a config with an unknown field|trainer/tests/cli.rs config_errors_name_the_field_what_was_expected_and_found|train $work/ok.npz --config $work/unknown-field.toml
lavl-train|a config field of the wrong type|trainer/tests/cli.rs config_errors_name_the_field_what_was_expected_and_found|train $work/ok.npz --config $work/wrong-type.toml
lavl-train|a config naming an unknown agent|train-config/tests/file.rs rejects_an_unknown_agent|train $work/ok.npz --config $work/unknown-agent.toml
lavl-train|a config that is not TOML|train-config/tests/file.rs rejects_malformed_toml_and_json_naming_the_file|train $work/ok.npz --config $work/not-toml.toml
lavl-train|a JSON config that is not an object|train-config/tests/file.rs rejects_a_top_level_that_is_not_a_table|train $work/ok.npz --config $work/not-an-object.json
lavl-export|a truncated checkpoint|exporter/tests/rejects.rs rejects_bytes_that_are_not_safetensors|$EXPORT $work/truncated.safetensors --out $work/x.bin
lavl-export|a dataset instead of a checkpoint|exporter/tests/cli.rs export_errors_name_the_problem_and_leave_no_file|$EXPORT $work/ok.npz --out $work/x.bin
lavl-export inspect|a truncated blob|exporter/tests/cli.rs inspect_names_the_error_of_malformed_blobs|$EXPORT inspect $work/truncated.bin
sim-harness|a blob for another env|sim-harness/tests/cli.rs generate_then_evaluate_random_policy|$HARNESS --policy $work/ok.bin --env antmaze-medium --episodes 1
sim-harness|a truncated blob|sim-harness/tests/cli.rs generate_then_evaluate_random_policy (garbage blob)|$HARNESS --policy $work/truncated.bin --episodes 1
sim-harness|an unknown fault kind|sim-harness/src/faults.rs tests|$HARNESS --policy $work/ok.bin --episodes 1 --fault wind=1
EOF
