#!/usr/bin/env bash
# Regenerates docs/results.md's table and the value-landscape PNGs from the project's own
# commands. For every dataset, agent and seed:
#
#   1. sim-harness generate --env DS --seed 0 --out data/DS-v0.npz      (OGBench's sizes; skipped
#      when the file exists)
#   2. lavl-train --dataset data/DS-v0.npz --agent A --preset DS --seed S --steps N
#                 --out runs/DS/A/seedS [--resume when the run folder has a checkpoint]
#   3. lavl-export runs/DS/A/seedS/checkpoint.safetensors --out runs/.../policy.bin
#                 [--with-value for LAVL: HIQL/GCIVL checkpoints have no LAN value networks]
#   4. sim-harness --policy runs/.../policy.bin --episodes 50 --seed 0 --json docs/results/NAME.eval.json
#   5. value landscapes and Kendall order consistency:
#        sim-harness value-states --env DS --task 1 --out runs/DS/states.npz
#        sim-harness trajectories --env DS --episodes 10 --seed 0 --out runs/DS/traj.npz
#        LAVL: sim-harness value --policy policy.bin --states ... --out ...   (the runtime's V)
#        others: lavl-train value --checkpoint ... --states ... --out ...       (when it exists)
#        sim-harness plot-values ... --out docs/results/DS--seedS.values.png   (LAVL | HIQL | GCIVL)
#        sim-harness kendall --trajectories traj.npz --values V.npy --out ...
#   6. scripts/results_table.py record ... --out docs/results/NAME.record.json
# and finally scripts/results_table.py table --results docs/results --out docs/results.md.
#
# Every step is skipped when its output exists and is newer than its input, so the script can
# be rerun after an interruption (training resumes from its checkpoint). Trainings run one after
# the other; to use both cores, start two instances with disjoint --agents or --seeds (the
# dataset and the value-states/trajectories files are made under a lock). The value-landscape
# PNG holds the panels whose values exist when its instance reaches it: rerun once both are
# done (or run --no-train) to get all of them in one figure.
#
# Usage: scripts/results.sh [options]
#   --datasets a,b,...   default: antmaze-medium-navigate,pointmaze-giant-stitch,
#                        antmaze-giant-navigate,pointmaze-medium-navigate (the datasets of
#                        the first results table, in that order)
#   --agents a,b,...     default: lavl,hiql,gcivl (also: gcbc, gciql, qrl, crl, lavl-hv)
#   --seeds 0,1,...      training seeds (default 0)
#   --steps N            gradient steps (default 1000000, the paper's)
#   --episodes N         evaluation episodes per task (default 50, OGBench's)
#   --eval-every N       training curves: train in chunks of N steps (resuming from the
#                        checkpoint, which continues the run exactly), export and evaluate each
#                        chunk's checkpoint with --curve-episodes episodes per task into
#                        RUN/curve/stepK.eval.json; plot-curves draws them with the losses of
#                        metrics.jsonl into docs/results/DS--seedS.curves.png (default 0: off)
#   --curve-episodes N   evaluation episodes per task of each curve point (default 10)
#   --chunk-checkpoints  with --eval-every, also copy each chunk's checkpoint to
#                        RUN/chunks/stepK.safetensors (run folders are not committed), so that
#                        every chunk can be evaluated again later, e.g. by
#                        scripts/eval-checkpoints.sh on another evaluation seed
#   --oracle-subgoals D  with --eval-every, LAVL only: also evaluate each curve checkpoint's
#                        low-level actor on the BFS oracle's subgoals D ahead (sim-harness
#                        --oracle-subgoals D) into RUN/oracle-curve/stepK.eval.json, which says
#                        whether the low level can follow subgoals at all
#   --keep DIR           keep each run's latest state in DIR/NAME/ (checkpoint, config.json,
#                        metrics.jsonl, curve points and command.txt, the results.sh command
#                        that makes it: a few MB, meant to be committed), replaced after every
#                        chunk; a run whose folder has no checkpoint starts from DIR/NAME/ when
#                        that exists, so a long run continues across sessions and clones
#   --config FILE        extra lavl-train config (TOML/JSON: batch_size, value_hidden, ...)
#   --gait G             the ant expert's gait for antmaze datasets (reflex or trot, see
#                        docs/ant-expert.md): data/DS-G-v0.npz, runs/DS-G/..., results named
#                        DS-G--AGENT--seedS, the table row "DS (G expert)"; default: none, the
#                        generator's default gait and the names without a gait
#   --dart S             with --gait: the antmaze data collected with action noise S while
#                        `actions` records the expert's noise-free action (sim-harness generate
#                        --sigma S --action-label expert; docs/ant-expert.md, "Action labels"):
#                        names carry G-dartS, e.g. data/DS-reflex-dart0.8-v0.npz
#   --quick              smoke run: 20-episode datasets, 300 steps, batch 64, 2 x 64 nets,
#                        2 evaluation episodes per task; everything under runs/quick/ (data,
#                        runs, results, results.md), nothing under docs/
#   --no-train           only evaluate and tabulate runs that already have a checkpoint
#   --table-only         only regenerate the table from the records
# Binaries: $SIM_HARNESS, $LAVL_TRAIN, $LAVL_EXPORT (default: built with cargo into
# ${CARGO_TARGET_DIR:-target}/release). Folders: $DATA (data/), $RUNS (runs/), $RESULTS
# (docs/results/), $RESULTS_MD (docs/results.md).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
# The command as --keep records it, with the folder overrides it ran under.
RESULTS_CMD="scripts/results.sh$(printf ' %q' "$@")"
for v in RESULTS_MD RESULTS RUNS DATA; do
    [[ -n ${!v:-} ]] && RESULTS_CMD="$v=${!v} $RESULTS_CMD"
done

DATASETS=antmaze-medium-navigate,pointmaze-giant-stitch,antmaze-giant-navigate,pointmaze-medium-navigate
AGENTS=lavl,hiql,gcivl
SEEDS=0
STEPS=1000000
EPISODES=50
EVAL_EVERY=0
CURVE_EPISODES=10
ORACLE_SUBGOALS=
CONFIG=
KEEP=
CHUNK_CHECKPOINTS=0
GAIT=
DART=
QUICK=0
TRAIN=1
TABLE_ONLY=0
while [[ $# -gt 0 ]]; do
    case "$1" in
        --datasets) DATASETS=$2; shift 2 ;;
        --agents) AGENTS=$2; shift 2 ;;
        --seeds) SEEDS=$2; shift 2 ;;
        --steps) STEPS=$2; shift 2 ;;
        --episodes) EPISODES=$2; shift 2 ;;
        --eval-every) EVAL_EVERY=$2; shift 2 ;;
        --curve-episodes) CURVE_EPISODES=$2; shift 2 ;;
        --chunk-checkpoints) CHUNK_CHECKPOINTS=1; shift ;;
        --oracle-subgoals) ORACLE_SUBGOALS=$2; shift 2 ;;
        --config) CONFIG=$(realpath "$2"); shift 2 ;;
        --gait) GAIT=$2; shift 2 ;;
        --dart) DART=$2; shift 2 ;;
        --keep) KEEP=$2; shift 2 ;;
        --quick) QUICK=1; shift ;;
        --no-train) TRAIN=0; shift ;;
        --table-only) TABLE_ONLY=1; shift ;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        *) echo "results.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
    esac
done

GEN_ARGS=()
TRAJ_EPISODES=10
if [[ $QUICK == 1 ]]; then
    DATA=${DATA:-runs/quick/data}
    RUNS=${RUNS:-runs/quick/runs}
    RESULTS=${RESULTS:-runs/quick/results}
    RESULTS_MD=${RESULTS_MD:-runs/quick/results.md}
    [[ $STEPS == 1000000 ]] && STEPS=300
    [[ $EPISODES == 50 ]] && EPISODES=2
    GEN_ARGS=(--episodes 20)
    TRAJ_EPISODES=1
    if [[ -z $CONFIG ]]; then
        mkdir -p "$RUNS"
        CONFIG=$ROOT/$RUNS/quick-config.json
        echo '{"batch_size": 64, "value_hidden": [64, 64], "actor_hidden": [64, 64], "log_interval": 50, "checkpoint_interval": 100}' > "$CONFIG"
    fi
fi
DATA=${DATA:-data}
RUNS=${RUNS:-runs}
RESULTS=${RESULTS:-docs/results}
RESULTS_MD=${RESULTS_MD:-docs/results.md}
mkdir -p "$DATA" "$RUNS" "$RESULTS"

log() { printf '\n==> %s  (%s)\n' "$*" "$(date +%T)"; }
run() { printf '  $ %s\n' "$*"; "$@"; }
# True when $1 is missing or older than any of the remaining files.
stale() {
    local out=$1; shift
    [[ -e $out ]] || return 0
    local f
    for f in "$@"; do [[ $f -nt $out ]] && return 0; done
    return 1
}
# A command as it is recorded: binaries by name, paths relative to the repository.
show() {
    local s="$*"
    s=${s//$SIM_HARNESS/sim-harness}; s=${s//$LAVL_TRAIN/lavl-train}; s=${s//$LAVL_EXPORT/lavl-export}
    printf '%s' "${s//$ROOT\//}"
}
table() { run python3 scripts/results_table.py table --results "$RESULTS" --out "$RESULTS_MD"; }
# --keep: a run's state as a folder that replaces the kept one whole (a stop between two
# copies leaves the previous state, never a mix).
keep_save() { # RUN_DIR NAME
    [[ -n $KEEP ]] || return 0
    local src=$1 dst=$KEEP/$2 tmp f d
    mkdir -p "$KEEP"
    tmp=$(mktemp -d "$KEEP/.$2.XXXXXX")
    for f in checkpoint.safetensors config.json metrics.jsonl; do
        [[ -e $src/$f ]] && cp "$src/$f" "$tmp/"
    done
    for d in curve oracle-curve; do
        if compgen -G "$src/$d/*.eval.json" > /dev/null; then
            mkdir -p "$tmp/$d"
            cp "$src/$d/"*.eval.json "$tmp/$d/"
        fi
    done
    printf '%s\n' "$RESULTS_CMD" > "$tmp/command.txt"
    rm -rf "$dst.old"
    [[ -e $dst ]] && mv "$dst" "$dst.old"
    mv "$tmp" "$dst"
    rm -rf "$dst.old"
}
keep_restore() { # RUN_DIR NAME
    [[ -n $KEEP && ! -e $1/checkpoint.safetensors && -e $KEEP/$2/checkpoint.safetensors ]] || return 0
    mkdir -p "$1"
    cp -r "$KEEP/$2/." "$1/"
    rm -f "$1/command.txt"
    echo "  restored $1 from $KEEP/$2 at step $(python3 scripts/results_table.py ckpt-step "$1/checkpoint.safetensors")"
}

if [[ $TABLE_ONLY == 1 ]]; then table; exit 0; fi

BIN=${CARGO_TARGET_DIR:-target}/release
build_if_missing() { # VAR package binary
    local var=$1 pkg=$2 exe=$3
    if [[ -z ${!var:-} ]]; then
        if [[ ! -x $BIN/$exe ]]; then
            log "building $pkg"
            # sim-harness links MuJoCo: on a fresh clone its library is not there yet.
            [[ $pkg == sim-harness ]] && run scripts/setup-mujoco.sh
            run cargo build --release --locked -p "$pkg"
        fi
        printf -v "$var" '%s' "$(realpath "$BIN/$exe")"
    fi
}
build_if_missing SIM_HARNESS sim-harness sim-harness
build_if_missing LAVL_EXPORT lavl-exporter lavl-export
# A LAVL config of xy-direction subgoals (lavl-train `subgoals = "xy_direction"`): its blob holds
# the policy only (the runtime's `rep` would have to output the subgoal's width), so its values
# come from the checkpoint and it has no oracle-subgoal curve.
XY_SUBGOALS=0
if [[ -n $CONFIG ]] && grep -Eq 'subgoals"? *[=:] *"xy_direction"' "$CONFIG"; then XY_SUBGOALS=1; fi
[[ $TRAIN == 1 ]] && build_if_missing LAVL_TRAIN lavl-trainer lavl-train
LAVL_TRAIN=${LAVL_TRAIN:-$BIN/lavl-train}
# `lavl-train value` (V of a checkpoint on a states file) is the trainer's side of the contract
# in sim-harness/README.md; without it only LAVL (through the runtime) gets values.
HAVE_TRAIN_VALUE=0
if [[ -x $LAVL_TRAIN ]] && "$LAVL_TRAIN" value --help > /dev/null 2>&1; then HAVE_TRAIN_VALUE=1; fi

IFS=, read -ra DS_LIST <<< "$DATASETS"
IFS=, read -ra AGENT_LIST <<< "$AGENTS"
IFS=, read -ra SEED_LIST <<< "$SEEDS"

for ds in "${DS_LIST[@]}"; do
    # With --gait, an antmaze dataset's files and names carry the gait that made it.
    tag=$ds
    gen_gait=()
    gen_dart=()
    record_gait=()
    if [[ -n $GAIT && $ds == antmaze-* ]]; then
        tag=$ds-$GAIT
        gen_gait=(--gait "$GAIT")
        record_gait=(--expert "$GAIT")
        if [[ -n $DART ]]; then
            tag=$tag-dart$DART
            gen_dart=(--sigma "$DART" --action-label expert)
            record_gait=(--expert "$GAIT, DART $DART")
        fi
    fi
    data=$DATA/$tag-v0.npz
    states=$RUNS/$tag/states.npz
    traj=$RUNS/$tag/traj.npz
    mkdir -p "$RUNS/$tag"
    # Shared files under locks, so two instances (e.g. one per core with different --agents, or
    # different RUNS folders over the same dataset) do not make them at the same time: the
    # dataset's lock lives beside it in DATA, the run folder's files under the run folder's.
    mkdir -p "$DATA"
    exec 8> "$data.lock"
    flock 8
    if [[ ! -e $data ]]; then
        log "dataset $tag"
        run "$SIM_HARNESS" generate --env "$ds" --seed 0 "${gen_gait[@]}" "${gen_dart[@]}" "${GEN_ARGS[@]}" --quiet --out "$data"
    fi
    flock -u 8
    exec 9> "$RUNS/$tag/.lock"
    flock 9
    [[ -e $states ]] || run "$SIM_HARNESS" value-states --env "$ds" --task 1 --out "$states"
    [[ -e $traj ]] || run "$SIM_HARNESS" trajectories --env "$ds" "${gen_gait[@]}" --episodes "$TRAJ_EPISODES" --seed 0 --quiet --out "$traj"
    flock -u 9
    for seed in "${SEED_LIST[@]}"; do
        panels=()
        curves=()
        for agent in "${AGENT_LIST[@]}"; do
            name=$tag--$agent--seed$seed
            dir=$RUNS/$tag/$agent/seed$seed
            ck=$dir/checkpoint.safetensors
            train_base=("$LAVL_TRAIN" --dataset "$data" --agent "$agent" --preset "$ds" --seed "$seed"
                        --out "$dir" --no-progress)
            [[ -n $CONFIG ]] && train_base+=(--config "$CONFIG")
            train_cmd=("${train_base[@]}" --steps "$STEPS")
            # Recorded without --resume: the command that makes the run from nothing.
            train_shown=$(show "${train_cmd[@]}")
            [[ $TRAIN == 1 ]] && keep_restore "$dir" "$name"
            [[ -e $ck && $EVAL_EVERY == 0 ]] && train_cmd+=(--resume)
            if [[ $TRAIN == 1 ]]; then
                # Curve points: the run is trained up to each multiple of --eval-every in turn
                # (--resume continues it exactly) and each chunk's checkpoint is evaluated.
                if (( EVAL_EVERY > 0 )); then
                    for ((target = EVAL_EVERY; target < STEPS; target += EVAL_EVERY)); do
                        point=$dir/curve/step$target.eval.json
                        [[ -e $point ]] && continue
                        at=0
                        [[ -e $ck ]] && at=$(python3 scripts/results_table.py ckpt-step "$ck")
                        (( at > target )) && continue  # trained past it before curves were asked for
                        if (( at < target )); then
                            log "train $name to step $target"
                            chunk=("${train_base[@]}" --steps "$target")
                            [[ -e $ck ]] && chunk+=(--resume)
                            run "${chunk[@]}"
                        fi
                        mkdir -p "$dir/curve"
                        if (( CHUNK_CHECKPOINTS )); then
                            mkdir -p "$dir/chunks"
                            cp "$ck" "$dir/chunks/step$target.safetensors"
                        fi
                        curve_export=("$LAVL_EXPORT" "$ck" --out "$dir/curve/policy.bin")
                        oracle=$([[ -n $ORACLE_SUBGOALS && $agent == lavl && $XY_SUBGOALS == 0 ]] && echo yes || true)
                        # The oracle's subgoals go through `rep`, which --with-value exports.
                        [[ -n $oracle ]] && curve_export+=(--with-value)
                        run "${curve_export[@]}"
                        run "$SIM_HARNESS" --policy "$dir/curve/policy.bin" --episodes "$CURVE_EPISODES" --seed 0 --quiet --json "$point"
                        if [[ -n $oracle ]]; then
                            mkdir -p "$dir/oracle-curve"
                            run "$SIM_HARNESS" --policy "$dir/curve/policy.bin" --oracle-subgoals "$ORACLE_SUBGOALS" \
                                --episodes "$CURVE_EPISODES" --seed 0 --quiet --json "$dir/oracle-curve/step$target.eval.json"
                        fi
                        keep_save "$dir" "$name"
                    done
                    [[ -e $ck ]] && train_cmd+=(--resume)
                fi
                log "train $name"
                run "${train_cmd[@]}"
                keep_save "$dir" "$name"
            fi
            if [[ ! -e $ck ]]; then
                echo "  no checkpoint at $ck: skipped" >&2
                continue
            fi
            blob=$dir/policy.bin
            export_cmd=("$LAVL_EXPORT" "$ck" --out "$blob")
            [[ $agent == lavl && $XY_SUBGOALS == 0 ]] && export_cmd+=(--with-value)
            if stale "$blob" "$ck"; then run "${export_cmd[@]}"; fi
            eval_json=$RESULTS/$name.eval.json
            eval_cmd=("$SIM_HARNESS" --policy "$blob" --episodes "$EPISODES" --seed 0 --quiet --json "$eval_json")
            if stale "$eval_json" "$blob"; then log "evaluate $name"; run "${eval_cmd[@]}"; fi
            # Values on the landscape grid and on the expert trajectories.
            vgrid=$dir/values-grid.npy
            vtraj=$dir/values-traj.npy
            if [[ $agent == lavl && $XY_SUBGOALS == 0 ]]; then
                value_cmd() { run "$SIM_HARNESS" value --policy "$blob" --states "$1" --out "$2"; }
            elif [[ $agent == gcbc || $agent == crl ]]; then
                value_cmd() { return 1; } # GCBC and CRL have no V: no landscape, no Kendall
            elif [[ $HAVE_TRAIN_VALUE == 1 ]]; then
                value_cmd() { run "$LAVL_TRAIN" value --checkpoint "$ck" --states "$1" --out "$2"; }
            else
                value_cmd() { echo "  lavl-train has no 'value' command yet: no $agent values for $(basename "$1")" >&2; return 1; }
            fi
            stale "$vgrid" "$ck" "$states" && { value_cmd "$states" "$vgrid" || rm -f "$vgrid"; }
            [[ -e $vgrid ]] && panels+=(--values "$vgrid" --label "${agent^^}")
            kendall=$dir/kendall.json
            if stale "$vtraj" "$ck" "$traj"; then value_cmd "$traj" "$vtraj" || rm -f "$vtraj"; fi
            if [[ -e $vtraj ]] && stale "$kendall" "$vtraj"; then
                run "$SIM_HARNESS" kendall --trajectories "$traj" --values "$vtraj" --out "$kendall"
            fi
            record=(python3 scripts/results_table.py record --run "$dir" --eval "$eval_json"
                    --dataset "$ds" "${record_gait[@]}" --dataset-file "$data" --agent "$agent" --seed "$seed"
                    --out "$RESULTS/$name.record.json"
                    --command "$(show "$SIM_HARNESS" generate --env "$ds" --seed 0 "${gen_gait[@]}" "${gen_dart[@]}" "${GEN_ARGS[@]}" --out "$data")"
                    --command "$train_shown" --command "$(show "${export_cmd[@]}")"
                    --command "$(show "${eval_cmd[@]}")")
            [[ -e $kendall ]] && record+=(--kendall "$kendall")
            run "${record[@]}"
            # Training curves: the run's metrics.jsonl, its curve points and the final evaluation.
            curves+=(--run "${agent^^}=$dir" --final "$eval_json")
        done
        if [[ ${#panels[@]} -gt 0 ]]; then
            run "$SIM_HARNESS" plot-values --states "$states" "${panels[@]}" --out "$RESULTS/$tag--seed$seed.values.png"
        fi
        if [[ ${#curves[@]} -gt 0 ]] && "$SIM_HARNESS" plot-curves --help > /dev/null 2>&1; then
            run "$SIM_HARNESS" plot-curves --title "$tag, seed $seed" "${curves[@]}" --out "$RESULTS/$tag--seed$seed.curves.png"
        fi
    done
done
log "table"
table
