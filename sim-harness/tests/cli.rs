//! End-to-end: `generate` a tiny dataset, evaluate a random-weight policy blob with `--policy`,
//! refuse a mismatched blob, and `replay` recorded actions.

use std::path::Path;
use std::process::Command;

use lavl_datafiles::npy::{self, Data};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sim-harness"))
}

/// `sim-harness generate` of `episodes` x `steps` rows on `env` with `seed`, quietly, into `out`;
/// callers add options.
fn generate(env: &str, episodes: usize, steps: usize, seed: u64, out: &Path) -> Command {
    let mut c = bin();
    c.args(["generate", "--env", env, "--quiet"])
        .args([
            "--episodes",
            &episodes.to_string(),
            "--max-steps",
            &steps.to_string(),
        ])
        .args(["--seed", &seed.to_string(), "--out"])
        .arg(out);
    c
}

/// Runs `cmd`, which must fail; returns its stderr.
fn run_err(cmd: &mut Command) -> String {
    let out = cmd.output().expect("spawn sim-harness");
    assert!(!out.status.success(), "{cmd:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("spawn sim-harness");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "sim-harness failed: {:?}\nstdout:\n{stdout}\nstderr:\n{}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn arrays(p: &Path) -> Vec<(String, npy::Array)> {
    npy::read_npz(p).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn generate_then_evaluate_random_policy() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("pm.npz");
    run_ok(generate("pointmaze-medium", 10, 40, 3, &data).args(["--kind", "navigate"]));
    let a = arrays(&data);
    let names: Vec<&str> = a.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "observations",
            "actions",
            "terminals",
            "qpos",
            "qvel",
            "expert_directions"
        ]
    );
    let obs = npy::get(&data, &a, "observations").unwrap();
    assert_eq!(obs.shape, vec![400, 2]);
    let Data::Bool(term) = &npy::get(&data, &a, "terminals").unwrap().data else {
        panic!("terminals dtype")
    };
    assert_eq!(term.iter().filter(|&&t| t).count(), 10);
    assert!(term[39] && !term[38], "terminal on each episode's last row");
    let Data::F32(act) = &npy::get(&data, &a, "actions").unwrap().data else {
        panic!("actions dtype")
    };
    assert!(
        act.iter().all(|x| (-1.0..=1.0).contains(x)),
        "actions clipped"
    );
    let val = arrays(&dir.path().join("pm-val.npz"));
    assert_eq!(
        npy::get(&data, &val, "observations").unwrap().shape,
        vec![40, 2],
        "N//10 val episodes"
    );

    // Same seed -> same data (episodes are seeded individually, whatever the thread count).
    let again = dir.path().join("again.npz");
    run_ok(generate("pointmaze-medium", 10, 40, 3, &again).args(["--threads", "1"]));
    assert_eq!(
        arrays(&again),
        a,
        "generation must be deterministic per seed"
    );

    // A random-weight pointmaze policy from the runtime's test helper.
    let blob = lavl_runtime::random::RandomArch::pointmaze_small()
        .blob(11)
        .expect("blob");
    let policy = dir.path().join("pm.bin");
    std::fs::write(&policy, &blob).unwrap();
    let report = dir.path().join("r.json");
    let plot = dir.path().join("r.png");
    let stdout = run_ok(
        bin()
            .arg("--policy")
            .arg(&policy)
            .args(["--episodes", "2", "--max-steps", "30", "--quiet", "--json"])
            .arg(&report)
            .arg("--plot")
            .arg(&plot),
    );
    assert!(stdout.contains("overall success"), "{stdout}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let rate = r["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    let tasks = r["tasks"].as_array().unwrap();
    assert_eq!(tasks.len(), 5);
    for t in tasks {
        assert!((0.0..=1.0).contains(&t["success_rate"].as_f64().unwrap()));
    }
    assert_eq!(r["env"], "pointmaze-medium-navigate-v0");
    assert!(r["policy_step"]["count"].as_u64().unwrap() > 0);
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[1..4], b"PNG");

    // Real-time pacing at 1 kHz for a few steps reports its deadline bookkeeping.
    let stdout = run_ok(bin().arg("--policy").arg(&policy).args([
        "--episodes",
        "1",
        "--tasks",
        "2",
        "--max-steps",
        "5",
        "--realtime",
        "--rate",
        "1000",
        "--quiet",
    ]));
    assert!(stdout.contains("deadline misses in 5 steps"), "{stdout}");

    // Wrong env for this blob: refused with a message naming both ids.
    let err = run_err(bin().arg("--policy").arg(&policy).args([
        "--env",
        "antmaze-medium",
        "--episodes",
        "1",
    ]));
    assert!(
        err.contains("pointmaze-medium-navigate-v0") && err.contains("antmaze-medium"),
        "{err}"
    );

    // Garbage blob: a clear load error, no panic.
    let junk = dir.path().join("junk.bin");
    std::fs::write(&junk, b"not a model").unwrap();
    let err = run_err(bin().arg("--policy").arg(&junk));
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn fewer_than_ten_episodes_write_no_empty_validation_file() {
    // episodes / 10 = 0 validation episodes: no `-val` file at all (an empty one made the
    // trainer refuse the dataset), and the summary says so.
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("small.npz");
    let out = run_ok(&mut generate("pointmaze-medium", 3, 20, 1, &data));
    assert!(data.exists());
    assert!(!dir.path().join("small-val.npz").exists());
    assert!(out.contains("no validation file"), "{out}");
}

#[test]
fn ant_generate_has_gait_phase_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("ant.npz");
    run_ok(&mut generate("antmaze-medium-stitch-v0", 2, 30, 5, &data));
    let a = arrays(&data);
    let phase = npy::get(&data, &a, "gait_phase").unwrap();
    assert_eq!(phase.shape, vec![60]);
    let obs = npy::get(&data, &a, "observations").unwrap();
    assert_eq!(obs.shape, vec![60, 29]);

    // Replay episode 0 from its recorded (f32) initial state: the first observations agree
    // closely (the f32 rounding of the stored state is the only difference at the start).
    let sub = |name: &str, cols: usize| {
        let v = npy::get(&data, &a, name).unwrap().to_f64();
        npy::Array::f32_2d(30, cols, v[..30 * cols].iter().map(|&x| x as f32).collect())
    };
    for (name, cols) in [("qpos", 15), ("qvel", 14), ("actions", 8)] {
        npy::write_npy(&dir.path().join(format!("{name}.npy")), &sub(name, cols)).unwrap();
    }
    let out = dir.path().join("obs.npy");
    let p = |n: &str| dir.path().join(format!("{n}.npy"));
    let stdout = run_ok(
        bin()
            .args(["replay", "--env", "antmaze-medium"])
            .arg("--qpos")
            .arg(p("qpos"))
            .arg("--qvel")
            .arg(p("qvel"))
            .arg("--actions")
            .arg(p("actions"))
            .arg("--out")
            .arg(&out),
    );
    assert!(stdout.contains("replayed 30 steps"), "{stdout}");
    let replayed = npy::read_npy(&out).unwrap().to_f64();
    let recorded = obs.to_f64();
    for t in 0..5 {
        for k in 0..29 {
            let (x, y) = (replayed[t * 29 + k], recorded[t * 29 + k]);
            assert!(
                (x - y).abs() < 1e-2,
                "row {t} col {k}: replayed {x} recorded {y}"
            );
        }
    }
}

#[test]
fn bad_inputs_give_errors_not_panics() {
    for args in [
        vec!["--expert"],
        vec!["--expert", "--env", "cube-single-play-v0"],
        vec![
            "--expert",
            "--env",
            "humanoidmaze-medium",
            "--episodes",
            "1",
        ],
        vec![
            "generate",
            "--env",
            "humanoidmaze-medium",
            "--episodes",
            "1",
            "--out",
            "/tmp/never.npz",
        ],
        vec![
            "replay",
            "--env",
            "antmaze-medium",
            "--qpos",
            "/nonexistent.npy",
            "--qvel",
            "x",
            "--actions",
            "y",
            "--out",
            "z",
        ],
    ] {
        let out = bin().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(
            !err.contains("panicked") && !err.is_empty(),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn paper_sized_blobs_drive_ant_and_humanoid() {
    // The 29-d and 69-d observation paths through the runtime, a few steps each, and a blob with
    // an env id for another maze (RandomArch's `env_id` field) evaluated on its own env.
    let dir = tempfile::tempdir().unwrap();
    let mut large = lavl_runtime::random::RandomArch::antmaze();
    large.env_id = "antmaze-large-navigate-v0";
    for (name, arch, steps) in [
        ("ant", lavl_runtime::random::RandomArch::antmaze(), "5"),
        ("ant-large", large, "5"),
        (
            "humanoid",
            lavl_runtime::random::RandomArch::humanoid(),
            "8",
        ),
    ] {
        let policy = dir.path().join(format!("{name}.bin"));
        std::fs::write(&policy, arch.blob(3).expect("blob")).unwrap();
        let report = dir.path().join(format!("{name}.json"));
        run_ok(
            bin()
                .arg("--policy")
                .arg(&policy)
                .args(["--episodes", "1", "--tasks", "1,5", "--max-steps", steps])
                .args(["--quiet", "--json"])
                .arg(&report),
        );
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        assert_eq!(r["env"], arch.env_id, "{name}");
        assert_eq!(r["tasks"].as_array().unwrap().len(), 2, "{name}");
        assert_eq!(r["tasks"][1]["task_id"], 5, "{name}");
        let n: usize = steps.parse().unwrap();
        assert_eq!(
            r["policy_step"]["count"].as_u64().unwrap() as usize,
            2 * n,
            "{name}"
        );
        assert!(
            r["tasks"][0]["episodes"][0]["end_up_z"].as_f64().is_some(),
            "{name}"
        );
    }
    // The large-maze blob on the medium maze: refused, unless --any-maze.
    let policy = dir.path().join("ant-large.bin");
    let args = ["--env", "antmaze-medium", "--episodes", "1", "--tasks", "3"];
    let err = run_err(
        bin()
            .arg("--policy")
            .arg(&policy)
            .args(args)
            .args(["--max-steps", "2"]),
    );
    assert!(
        err.contains("antmaze-large-navigate-v0") && err.contains("--any-maze"),
        "{err}"
    );
    let stdout = run_ok(bin().arg("--policy").arg(&policy).args(args).args([
        "--max-steps",
        "2",
        "--any-maze",
        "--quiet",
    ]));
    assert!(
        stdout.contains("env antmaze-medium-navigate-v0"),
        "{stdout}"
    );
    // A humanoid blob on the ant env is refused (env id and dimensions differ) before running.
    let policy = dir.path().join("humanoid.bin");
    let err = run_err(bin().arg("--policy").arg(&policy).args([
        "--env",
        "antmaze-medium",
        "--episodes",
        "1",
    ]));
    assert!(err.contains("refusing to run this policy"), "{err}");
}

fn shipped_pointmaze() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium.bin")
}

fn eval_json(dir: &Path, name: &str, faults: &[&str]) -> serde_json::Value {
    let json = dir.join(name);
    let mut cmd = bin();
    cmd.arg("--policy")
        .arg(shipped_pointmaze())
        .args([
            "--episodes",
            "2",
            "--tasks",
            "1,5",
            "--seed",
            "3",
            "--quiet",
        ])
        .arg("--json")
        .arg(&json);
    for f in faults {
        cmd.args(["--fault", f]);
    }
    run_ok(&mut cmd);
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

fn episodes(r: &serde_json::Value) -> Vec<(bool, u64, f64)> {
    r["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|t| t["episodes"].as_array().unwrap().clone())
        .map(|e| {
            (
                e["success"].as_bool().unwrap(),
                e["length"].as_u64().unwrap(),
                e["end"][0].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn faults_at_level_zero_leave_the_episodes_unchanged() {
    // The faults draw from their own RNG streams: at level 0 every episode must be the
    // fault-free one, bit for bit (end positions included).
    let dir = tempfile::tempdir().unwrap();
    let clean = eval_json(dir.path(), "clean.json", &[]);
    assert!(clean["faults"].is_null());
    let zero = eval_json(
        dir.path(),
        "zero.json",
        &[
            "obs-noise=0",
            "drop=0",
            "nan=0",
            "obs-delay=0",
            "action-delay=0",
        ],
    );
    assert_eq!(episodes(&clean), episodes(&zero));
    assert_eq!(zero["faults"]["dropped_steps"], 0);
    // A real fault changes them.
    let noisy = eval_json(dir.path(), "noisy.json", &["obs-noise=0.5"]);
    assert_ne!(episodes(&clean), episodes(&noisy));
}

#[test]
fn a_refused_nan_reading_holds_the_last_command_and_is_counted() {
    // nan=1: every sensed observation has a NaN, which the runtime refuses; the controller's
    // fallback holds its last command (zero at the start), so the point never moves and every
    // step is counted.
    let dir = tempfile::tempdir().unwrap();
    let r = eval_json(dir.path(), "nan.json", &["nan=1"]);
    let steps: u64 = episodes(&r).iter().map(|e| e.1).sum();
    assert_eq!(r["faults"]["fallbacks"].as_u64().unwrap(), steps);
    assert_eq!(
        r["faults"]["nonfinite_observations"].as_u64().unwrap(),
        steps
    );
    for t in r["tasks"].as_array().unwrap() {
        for e in t["episodes"].as_array().unwrap() {
            assert_eq!(e["start"], e["end"], "the point held zero force: {e}");
        }
    }
}

#[test]
fn expert_action_labels_record_the_noise_free_action_of_the_same_episodes() {
    // `--action-label expert` (DART) applies the same noisy actions as the default: the same
    // states and, in `executed_actions`, the default file's `actions`; its `actions` are the
    // expert's noise-free ones, which differ from those by the noise.
    let dir = tempfile::tempdir().unwrap();
    let gen_file = |label: &str| {
        let data = dir.path().join(format!("{label}.npz"));
        run_ok(generate("antmaze-medium-navigate", 2, 40, 3, &data).args([
            "--sigma",
            "0.8",
            "--action-label",
            label,
        ]));
        data
    };
    let (exec, dart) = (gen_file("executed"), gen_file("expert"));
    let (ea, da) = (arrays(&exec), arrays(&dart));
    let get =
        |p: &Path, a: &[(String, npy::Array)], name: &str| npy::get(p, a, name).unwrap().to_f64();
    assert_eq!(
        get(&exec, &ea, "observations"),
        get(&dart, &da, "observations")
    );
    assert_eq!(
        get(&exec, &ea, "actions"),
        get(&dart, &da, "executed_actions")
    );
    assert!(npy::get(&exec, &ea, "executed_actions").is_err());
    let (applied, clean) = (get(&exec, &ea, "actions"), get(&dart, &da, "actions"));
    assert!(clean.iter().all(|v| (-1.0..=1.0).contains(v)));
    let mean_abs_noise = applied
        .iter()
        .zip(&clean)
        .map(|(a, c)| (a - c).abs())
        .sum::<f64>()
        / clean.len() as f64;
    // Noise of std 0.8, clipped to [-1, 1]: far from zero, below the unclipped 0.64.
    assert!((0.2..0.64).contains(&mean_abs_noise), "{mean_abs_noise}");
    // The steering directions are unit vectors, the same in both files.
    let dirs = get(&dart, &da, "expert_directions");
    assert_eq!(dirs, get(&exec, &ea, "expert_directions"));
    assert_eq!(dirs.len(), 80 * 2);
    for d in dirs.chunks(2) {
        assert!((d[0].hypot(d[1]) - 1.0).abs() < 1e-3, "{d:?}");
    }
}
