//! End-to-end: `value-states` -> synthetic values -> `plot-values`; `value-map` on a random LAVL
//! blob (checked against `Policy::value` directly); `trajectories`.

use std::path::Path;
use std::process::{Command, Output};

use lavl_datafiles::npy::{self, Array, Data};
use lavl_runtime::random::RandomArch;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sim-harness"))
}

fn run(cmd: &mut Command) -> Output {
    cmd.output().expect("spawn sim-harness")
}

fn run_ok(cmd: &mut Command) -> String {
    let out = run(cmd);
    assert!(
        out.status.success(),
        "sim-harness failed: {cmd:?}\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr_of_failure(cmd: &mut Command) -> String {
    let out = run(cmd);
    assert!(!out.status.success(), "expected failure: {cmd:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap();
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        p.display()
    );
    let be = |k: usize| u32::from_be_bytes(b[k..k + 4].try_into().unwrap());
    (be(16), be(20))
}

fn f32_rows(a: &Array) -> Vec<f32> {
    match &a.data {
        Data::F32(v) => v.clone(),
        other => panic!("expected f32, found {other:?}"),
    }
}

#[test]
fn value_states_then_plot_synthetic_values() {
    let dir = tempfile::tempdir().unwrap();
    let states = dir.path().join("states.npz");
    let out = run_ok(
        bin()
            .args(["value-states", "--env", "antmaze-medium", "--task", "2"])
            .args(["--resolution", "1", "--out"])
            .arg(&states),
    );
    // Medium: 26 free cells x 16 points per cell at 1 point per unit.
    assert!(out.contains("416 states on a 32 x 32 grid"), "{out}");
    let a = npy::read_npz(&states).unwrap();
    let xy = f32_rows(npy::get(&states, &a, "xy").unwrap());
    let goal = f32_rows(npy::get(&states, &a, "goal_xy").unwrap());
    assert_eq!(goal, vec![20.0, 0.0], "task 2 goal cell (1, 6)");
    // V = -distance to the goal, and a second panel with V = -(squared distance).
    let d: Vec<f32> = xy
        .chunks_exact(2)
        .map(|p| ((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2)).sqrt())
        .collect();
    let va = dir.path().join("a.npy");
    let vb = dir.path().join("b.npy");
    npy::write_npy(
        &va,
        &Array {
            shape: vec![d.len()],
            data: Data::F32(d.iter().map(|x| -x).collect()),
        },
    )
    .unwrap();
    npy::write_npy(
        &vb,
        &Array {
            shape: vec![d.len(), 1],
            data: Data::F64(d.iter().map(|x| -(*x as f64).powi(2)).collect()),
        },
    )
    .unwrap();
    let png = dir.path().join("fig.png");
    run_ok(
        bin()
            .args(["plot-values", "--env", "antmaze-medium", "--states"])
            .arg(&states)
            .arg("--values")
            .arg(&va)
            .args(["--label", "LAVL", "--values"])
            .arg(&vb)
            .args(["--label", "HIQL", "--out"])
            .arg(&png),
    );
    // Two panels of (8 + 32 * 16 + 96) x (28 + 32 * 16 + 8).
    assert_eq!(png_size(&png), (2 * 616, 548));
    // Wrong maze, wrong label count, wrong row count: refused with the reason.
    let e = stderr_of_failure(
        bin()
            .args(["plot-values", "--env", "antmaze-large", "--states"])
            .arg(&states)
            .arg("--values")
            .arg(&va)
            .arg("--out")
            .arg(&png),
    );
    assert!(e.contains("does not match the states file"), "{e}");
    let e = stderr_of_failure(
        bin()
            .arg("plot-values")
            .arg("--states")
            .arg(&states)
            .arg("--values")
            .arg(&va)
            .arg("--values")
            .arg(&vb)
            .args(["--label", "LAVL", "--out"])
            .arg(&png),
    );
    assert!(
        e.contains("--label: expected one per --values (2), found 1"),
        "{e}"
    );
    let other = dir.path().join("pm.npz");
    run_ok(
        bin()
            .args([
                "value-states",
                "--env",
                "pointmaze-medium",
                "--resolution",
                "2",
                "--out",
            ])
            .arg(&other),
    );
    let e = stderr_of_failure(
        bin()
            .arg("plot-values")
            .arg("--states")
            .arg(&other)
            .arg("--values")
            .arg(&va)
            .arg("--out")
            .arg(&png),
    );
    assert!(e.contains("expected shape [1664] or [1664, 1]"), "{e}");
}

#[test]
fn value_map_of_a_random_lavl_blob_is_policy_value() {
    let dir = tempfile::tempdir().unwrap();
    let blob_path = dir.path().join("pm.bin");
    let arch = RandomArch {
        value: true,
        ..RandomArch::pointmaze_small()
    };
    let blob = arch.blob(11).unwrap();
    std::fs::write(&blob_path, &blob).unwrap();
    let png = dir.path().join("v.png");
    let states = dir.path().join("s.npz");
    let vals = dir.path().join("v.npy");
    let out = run_ok(
        bin()
            .arg("value-map")
            .arg("--policy")
            .arg(&blob_path)
            .args(["--task", "4", "--resolution", "1", "--out"])
            .arg(&png)
            .arg("--states-out")
            .arg(&states)
            .arg("--values-out")
            .arg(&vals),
    );
    assert!(
        out.contains("pointmaze-medium-navigate-v0 task 4: V over 416 states"),
        "{out}"
    );
    assert_eq!(png_size(&png), (616, 548));
    // Recompute V with the runtime from the written states.
    let a = npy::read_npz(&states).unwrap();
    let obs = f32_rows(npy::get(&states, &a, "observations").unwrap());
    let goal = f32_rows(npy::get(&states, &a, "goal").unwrap());
    assert_eq!(goal, vec![0.0, 20.0], "task 4 goal cell (6, 1)");
    let v = npy::read_npy(&vals).unwrap();
    assert_eq!(v.shape, vec![416]);
    let v = f32_rows(&v);
    let mut storage = vec![0.0f32; lavl_runtime::Model::weights_len(&blob).unwrap()];
    let model = lavl_runtime::Model::load_into(&blob, &mut storage).unwrap();
    let mut policy = lavl_runtime::Policy::new(&model);
    for (k, row) in obs.chunks_exact(2).enumerate() {
        assert_eq!(v[k], policy.value(row, &goal).unwrap(), "row {k}");
    }
    // `value` gives the same numbers from the states file (one goal for all rows) ...
    let v2 = dir.path().join("v2.npy");
    run_ok(
        bin()
            .arg("value")
            .arg("--policy")
            .arg(&blob_path)
            .arg("--states")
            .arg(&states)
            .arg("--out")
            .arg(&v2),
    );
    assert_eq!(f32_rows(&npy::read_npy(&v2).unwrap()), v);
    // ... and uses each row's goal in a trajectories file.
    let traj = dir.path().join("t.npz");
    run_ok(
        bin()
            .args([
                "trajectories",
                "--env",
                "pointmaze-medium",
                "--episodes",
                "1",
                "--tasks",
                "1,2",
            ])
            .args(["--quiet", "--out"])
            .arg(&traj),
    );
    let vt = dir.path().join("vt.npy");
    run_ok(
        bin()
            .arg("value")
            .arg("--policy")
            .arg(&blob_path)
            .arg("--states")
            .arg(&traj)
            .arg("--out")
            .arg(&vt),
    );
    let t = npy::read_npz(&traj).unwrap();
    let t_obs = f32_rows(npy::get(&traj, &t, "observations").unwrap());
    let t_goals = f32_rows(npy::get(&traj, &t, "goals").unwrap());
    let vt = f32_rows(&npy::read_npy(&vt).unwrap());
    assert_eq!(vt.len(), t_obs.len() / 2);
    let last = vt.len() - 1;
    assert_ne!(&t_goals[..2], &t_goals[2 * last..], "two tasks, two goals");
    for k in [0, last / 2, last] {
        let want = policy
            .value(&t_obs[2 * k..2 * k + 2], &t_goals[2 * k..2 * k + 2])
            .unwrap();
        assert_eq!(vt[k], want, "trajectory row {k}");
    }
    // Random weights still give different values at different states, all negative.
    assert!(v.iter().all(|&x| x < 0.0));
    assert!(v.iter().any(|&x| x != v[0]));
    // A blob without the value networks is refused with the fix.
    let no_value = dir.path().join("nv.bin");
    let arch = RandomArch {
        value: false,
        ..RandomArch::pointmaze_small()
    };
    std::fs::write(&no_value, arch.blob(1).unwrap()).unwrap();
    let e = stderr_of_failure(
        bin()
            .arg("value-map")
            .arg("--policy")
            .arg(&no_value)
            .arg("--out")
            .arg(&png),
    );
    assert!(
        e.contains("has no value networks") && e.contains("--with-value"),
        "{e}"
    );
    // A blob for another agent is refused.
    let e = stderr_of_failure(
        bin()
            .arg("value-map")
            .arg("--policy")
            .arg(&blob_path)
            .args(["--env", "antmaze-medium", "--out"])
            .arg(&png),
    );
    assert!(
        e.contains("pointmaze-medium-navigate-v0") && e.contains("antmaze-medium"),
        "{e}"
    );
}

#[test]
fn trajectories_command_writes_the_layout() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.npz");
    let out = run_ok(
        bin()
            .args([
                "trajectories",
                "--env",
                "antmaze-medium",
                "--episodes",
                "1",
                "--tasks",
                "3",
            ])
            .args(["--seed", "2", "--quiet", "--out"])
            .arg(&p),
    );
    assert!(out.contains("1 episodes (1 reached the goal)"), "{out}");
    let a = npy::read_npz(&p).unwrap();
    let names: Vec<&str> = a.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "observations",
            "goals",
            "terminals",
            "episode",
            "episode_offsets",
            "episode_goals",
            "xy",
            "goal_xy",
            "task",
            "success",
            "env_id"
        ]
    );
    let obs = npy::get(&p, &a, "observations").unwrap();
    assert_eq!(obs.shape[1], 29);
    let Data::I64(off) = &npy::get(&p, &a, "episode_offsets").unwrap().data else {
        panic!("offsets dtype")
    };
    assert_eq!(off, &vec![0, obs.shape[0] as i64]);
    let Data::I64(id) = &npy::get(&p, &a, "env_id").unwrap().data else {
        panic!("env_id dtype")
    };
    let id: String = id.iter().map(|&b| b as u8 as char).collect();
    assert_eq!(id, "antmaze-medium-navigate-v0");
}

/// `kendall` over a hand-made trajectories file: episode 0 rises (1.0), episode 1 falls (0.0),
/// episode 2 rises but failed (left out), so the mean is 0.5 and the std 0.5.
#[test]
fn kendall_over_the_successful_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let traj = dir.path().join("traj.npz");
    let offsets = Array::vector(Data::I64(vec![0, 3, 5, 7]));
    let success = Array::vector(Data::Bool(vec![true, true, false]));
    npy::write_npz(
        &traj,
        &[("episode_offsets", &offsets), ("success", &success)],
    )
    .unwrap();
    let values = dir.path().join("v.npy");
    let v = vec![0.0f32, 1.0, 2.0, 1.0, 0.0, 0.0, 1.0];
    npy::write_npy(&values, &Array::vector(Data::F32(v))).unwrap();
    let out = dir.path().join("k.json");
    run_ok(
        bin()
            .args(["kendall", "--trajectories"])
            .arg(&traj)
            .arg("--values")
            .arg(&values)
            .arg("--out")
            .arg(&out),
    );
    let k: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(k["kendall_mean"], 0.5);
    assert_eq!(k["kendall_std"], 0.5);
    assert_eq!(k["episodes"], 2);

    let short = dir.path().join("short.npy");
    npy::write_npy(&short, &Array::vector(Data::F32(vec![0.0; 6]))).unwrap();
    let e = stderr_of_failure(
        bin()
            .args(["kendall", "--trajectories"])
            .arg(&traj)
            .arg("--values")
            .arg(&short)
            .arg("--out")
            .arg(&out),
    );
    assert!(
        e.contains("array `values`: expected shape [7] or [7, 1]"),
        "{e}"
    );
}
