//! `lavl-train value` end to end: both input layouts (`sim-harness value-states`: one `goal`;
//! `sim-harness trajectories`: row-aligned `goals`), lavl values equal to `ForwardModel::forward`
//! row by row, hiql/gcivl values equal to the mean of their two heads re-computed in f64 from the
//! stored tensors, and the errors for malformed inputs.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{Arr, assert_close, normalize, ref_mlp, ref_net_named, write_npz};
use lavl_trainer::checkpoint::Checkpoint;
use lavl_trainer::config::{AgentKind, Config, ValueArch};
use lavl_trainer::rng::Rng;
use lavl_trainer::synthetic::point_line;
use lavl_trainer::{ForwardModel, write_random_checkpoint, write_random_checkpoint_with_config};

const D: usize = 3;

fn tmp(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("lavl-valuecmd-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

fn value_cmd(ck: &Path, states: &Path, out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_lavl-train"))
        .args(["value", "--checkpoint"])
        .arg(ck)
        .arg("--states")
        .arg(states)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn run_ok(ck: &Path, states: &Path, out: &Path) -> Vec<f32> {
    let o = value_cmd(ck, states, out);
    assert!(
        o.status.success(),
        "lavl-train value failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let bytes = std::fs::read(out).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    assert_eq!(npy.shape(), &[rows_of(states)]);
    assert_eq!(npy.dtype().descr(), "'<f4'");
    npy.into_vec::<f32>().unwrap()
}

fn rows_of(states: &Path) -> u64 {
    let mut a = npyz::npz::NpzArchive::open(states).unwrap();
    a.by_name("observations").unwrap().unwrap().shape()[0]
}

fn random_rows(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..n * D).map(|_| rng.symmetric(3.0)).collect()
}

/// A value-states file: `n` observations, one goal, plus the extra arrays the harness writes.
fn write_states(path: &Path, obs: &[f32], goal: &[f32]) {
    let n = (obs.len() / D) as u64;
    write_npz(
        path,
        vec![
            Arr::F32("observations", vec![n, D as u64], obs.to_vec()),
            Arr::F32("goal", vec![D as u64], goal.to_vec()),
            Arr::F32("xy", vec![n, 2], vec![0.0; 2 * n as usize]),
            Arr::F32("goal_xy", vec![2], vec![1.0, 2.0]),
        ],
    );
}

/// A trajectories file: row-aligned `goals` (two episodes with different goals).
fn write_traj(path: &Path, obs: &[f32], goals: &[f32]) {
    let n = (obs.len() / D) as u64;
    let terminals = (0..n).map(|i| i == n / 2 - 1 || i == n - 1).collect();
    write_npz(
        path,
        vec![
            Arr::F32("observations", vec![n, D as u64], obs.to_vec()),
            Arr::F32("goals", vec![n, D as u64], goals.to_vec()),
            Arr::Bool("terminals", vec![n], terminals),
        ],
    );
}

fn row(v: &[f32], k: usize) -> &[f32] {
    &v[k * D..(k + 1) * D]
}

#[test]
fn lavl_values_equal_forward_row_by_row_in_both_layouts() {
    let dir = tmp("lavl");
    let obs = random_rows(9, 1);
    let goal = random_rows(1, 2);
    let goals: Vec<f32> = (0..9)
        .flat_map(|k| {
            if k < 4 {
                random_rows(1, 3)
            } else {
                random_rows(1, 4)
            }
        })
        .collect();
    let (states, traj) = (dir.join("states.npz"), dir.join("traj.npz"));
    write_states(&states, &obs, &goal);
    write_traj(&traj, &obs, &goals);
    for arch in [ValueArch::Lan, ValueArch::Iqe, ValueArch::Mlp] {
        let ck = dir.join(format!("{}.safetensors", arch.as_str()));
        let mut c = Config::defaults(AgentKind::Lavl);
        c.value_arch = arch;
        c.value_hidden = vec![8, 6];
        c.actor_hidden = vec![8];
        c.latent_dim = 16;
        write_random_checkpoint_with_config(&ck, &c, D, 2).unwrap();
        let model = ForwardModel::load(&ck).unwrap();
        let v = run_ok(&ck, &states, &dir.join("v-states.npy"));
        let vt = run_ok(&ck, &traj, &dir.join("v-traj.npy"));
        for k in 0..9 {
            let want = model.forward(row(&obs, k), &goal).unwrap().value.unwrap();
            assert_close(
                &format!("{arch:?} states row {k}"),
                v[k] as f64,
                want as f64,
                1e-6,
            );
            let want = model
                .forward(row(&obs, k), row(&goals, k))
                .unwrap()
                .value
                .unwrap();
            assert_close(
                &format!("{arch:?} traj row {k}"),
                vt[k] as f64,
                want as f64,
                1e-6,
            );
        }
        // The two goals of the trajectories file give different values than the one goal.
        assert!(v.iter().zip(&vt).any(|(a, b)| a != b));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Mean of the two heads, from the stored tensors in f64.
fn reference_two_heads(ck: &Checkpoint, agent: AgentKind, s: &[f32], g: &[f32]) -> f64 {
    let s: Vec<f64> = s.iter().map(|&x| x as f64).collect();
    let g: Vec<f64> = g.iter().map(|&x| x as f64).collect();
    let second: Vec<f64> = match agent {
        AgentKind::Hiql => {
            let sg: Vec<f64> = s.iter().chain(&g).copied().collect();
            normalize(&ref_mlp(&ref_net_named(ck, "train.goal_rep"), &sg))
        }
        _ => g,
    };
    let x: Vec<f64> = s.iter().chain(&second).copied().collect();
    let v0 = ref_mlp(&ref_net_named(ck, "train.value.0"), &x)[0];
    let v1 = ref_mlp(&ref_net_named(ck, "train.value.1"), &x)[0];
    (v0 + v1) / 2.0
}

#[test]
fn hiql_and_gcivl_values_are_the_mean_of_their_two_heads() {
    let dir = tmp("baselines");
    let obs = random_rows(5, 7);
    let goal = random_rows(1, 8);
    let states = dir.join("states.npz");
    write_states(&states, &obs, &goal);
    for agent in [AgentKind::Hiql, AgentKind::Gcivl] {
        let ck = dir.join(format!("{}.safetensors", agent.as_str()));
        write_random_checkpoint(&ck, agent, D, 2, &[8, 6], 9).unwrap();
        let c = Checkpoint::read(&ck).unwrap();
        let v = run_ok(&ck, &states, &dir.join(format!("{}.npy", agent.as_str())));
        assert_eq!(v.len(), 5);
        for (k, got) in v.iter().enumerate() {
            let want = reference_two_heads(&c, agent, row(&obs, k), &goal);
            assert_close(&format!("{agent:?} row {k}"), *got as f64, want, 1e-5);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn malformed_inputs_are_refused_naming_the_array() {
    let dir = tmp("bad");
    let ck = dir.join("lavl.safetensors");
    write_random_checkpoint(&ck, AgentKind::Lavl, D, 2, &[8], 1).unwrap();
    let out = dir.join("v.npy");
    let cases: Vec<(&str, Vec<Arr<'_>>, &[&str])> = vec![
        (
            "no goal",
            vec![Arr::F32("observations", vec![2, 3], vec![0.0; 6])],
            &["goals/goal", "neither", "observations"],
        ),
        (
            "no observations",
            vec![Arr::F32("goal", vec![3], vec![0.0; 3])],
            &["`observations`", "missing"],
        ),
        (
            "goal of the wrong size",
            vec![
                Arr::F32("observations", vec![2, 3], vec![0.0; 6]),
                Arr::F32("goal", vec![2], vec![0.0; 2]),
            ],
            &["`goal`", "shape [3]", "[2]"],
        ),
        (
            "goals with too few rows",
            vec![
                Arr::F32("observations", vec![2, 3], vec![0.0; 6]),
                Arr::F32("goals", vec![1, 3], vec![0.0; 3]),
            ],
            &["`goals`", "shape [2, 3]", "[1, 3]"],
        ),
        (
            "observations of another dimension",
            vec![
                Arr::F32("observations", vec![2, 4], vec![0.0; 8]),
                Arr::F32("goal", vec![4], vec![0.0; 4]),
            ],
            &["`observations`", "[n, 3]", "[2, 4]"],
        ),
        (
            "bool goal",
            vec![
                Arr::F32("observations", vec![2, 3], vec![0.0; 6]),
                Arr::Bool("goal", vec![3], vec![false; 3]),
            ],
            &["`goal`", "float32 or float64", "|b1"],
        ),
    ];
    for (what, arrays, needles) in cases {
        let states = dir.join("bad.npz");
        write_npz(&states, arrays);
        let o = value_cmd(&ck, &states, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{what}: accepted");
        for n in needles {
            assert!(err.contains(n), "{what}: error lacks {n:?}:\n{err}");
        }
        assert!(!out.exists(), "{what}: wrote an output");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn value_arch_flag_trains_a_variant_that_the_value_command_reads() {
    let dir = tmp("flag");
    // A tiny point dataset (2-d observations) as `sim-harness generate` lays it out.
    let rows_per_episode = 21;
    let d = point_line(4, rows_per_episode, 5.0, 3);
    let rows = d.rows() as u64;
    let terminals = (0..d.rows())
        .map(|i| (i + 1) % rows_per_episode == 0)
        .collect();
    let data = dir.join("data.npz");
    write_npz(
        &data,
        vec![
            Arr::F32("observations", vec![rows, 2], d.observations.clone()),
            Arr::F32("actions", vec![rows, 2], d.actions.clone()),
            Arr::Bool("terminals", vec![rows], terminals),
        ],
    );
    let config = dir.join("config.json");
    std::fs::write(
        &config,
        r#"{"batch_size": 16, "value_hidden": [8], "actor_hidden": [8], "latent_dim": 8, "val_batch_size": 0}"#,
    )
    .unwrap();
    let run = dir.join("run");
    let o = Command::new(env!("CARGO_BIN_EXE_lavl-train"))
        .args([
            "--agent",
            "lavl",
            "--value-arch",
            "hilbert",
            "--steps",
            "3",
            "--no-progress",
        ])
        .arg("--dataset")
        .arg(&data)
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ck = run.join("checkpoint.safetensors");
    let c = Checkpoint::read(&ck).unwrap();
    assert_eq!(c.config(&ck).unwrap().value_arch, ValueArch::Hilbert);
    assert!(c.f32s.contains_key("train.value.psi.layers.0.weight"));
    assert!(!c.f32s.contains_key("value_state.layers.0.weight"));

    let obs: Vec<f32> = (0..5).flat_map(|i| [i as f32, 0.5]).collect();
    let goal = [4.0f32, 0.0];
    let states = dir.join("states.npz");
    write_npz(
        &states,
        vec![
            Arr::F32("observations", vec![5, 2], obs.clone()),
            Arr::F32("goal", vec![2], goal.to_vec()),
        ],
    );
    let v = run_ok(&ck, &states, &dir.join("v.npy"));
    let model = ForwardModel::load(&ck).unwrap();
    for (k, got) in v.iter().enumerate() {
        let want = model
            .forward(&obs[2 * k..2 * k + 2], &goal)
            .unwrap()
            .value
            .unwrap();
        assert_close(&format!("row {k}"), *got as f64, want as f64, 1e-6);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
