//! Reset distributions and task resets against the numbers in `docs/ogbench.md` 1.3-1.5
//! (the golden files fix the dynamics from a given state; these check how states are drawn).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim_harness::env::{Env, EnvSpec, default_assets_dir};
use sim_harness::maze::Maze;

fn env(id: &str) -> Env {
    Env::new(EnvSpec::parse(id).unwrap(), &default_assets_dir())
        .expect("env (run scripts/setup-mujoco.sh)")
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, var.sqrt())
}

#[test]
fn point_and_ant_reset_noise() {
    // qpos0 + U(-0.1, 0.1) on every coordinate (the ant quaternion is not renormalised),
    // qvel = 0.1 N(0, 1).
    for id in ["pointmaze-medium", "antmaze-medium"] {
        let mut e = env(id);
        let qpos0 = e.model().qpos0().to_vec();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (mut dq, mut v) = (Vec::new(), Vec::new());
        let mut max_quat_err: f64 = 0.0;
        for _ in 0..300 {
            e.base_reset(&mut rng).unwrap();
            for (q, q0) in e.qpos().iter().zip(&qpos0) {
                let d = q - q0;
                assert!(d.abs() <= 0.1, "{id}: qpos noise {d} outside U(-0.1, 0.1)");
                dq.push(d);
            }
            v.extend_from_slice(e.qvel());
            if e.nq() == 15 {
                let n = e.qpos()[3..7].iter().map(|x| x * x).sum::<f64>().sqrt();
                max_quat_err = max_quat_err.max((n - 1.0).abs());
            }
        }
        let (m, s) = mean_std(&dq);
        // U(-0.1, 0.1): mean 0, std 0.1 / sqrt(3) = 0.0577.
        assert!(
            m.abs() < 0.005 && (s - 0.0577).abs() < 0.004,
            "{id}: qpos noise mean {m} std {s}"
        );
        let (m, s) = mean_std(&v);
        assert!(
            m.abs() < 0.01 && (s - 0.1).abs() < 0.01,
            "{id}: qvel noise mean {m} std {s}"
        );
        if e.nq() == 15 {
            assert!(
                max_quat_err > 0.01,
                "ant quaternion must keep its noise, unnormalised"
            );
        }
    }
}

#[test]
fn humanoid_reset_pose() {
    // Root position stays at qpos0 (0, 0, 1.5); quaternion = normalised U[0,1)^4; every hinge
    // uniform within its range; qvel = 0.1 N(0, 1).
    let mut e = env("humanoidmaze-medium");
    let ranges = e.model().jnt_range().to_vec();
    assert_eq!(ranges.len(), 22, "free root + 21 hinges");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut v = Vec::new();
    for _ in 0..30 {
        e.base_reset(&mut rng).unwrap();
        let q = e.qpos();
        assert_eq!(&q[0..3], &[0.0, 0.0, 1.5]);
        let n = q[3..7].iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() < 1e-12, "quaternion norm {n}");
        assert!(
            q[3..7].iter().all(|&c| c >= 0.0),
            "quaternion from U[0,1)^4: {:?}",
            &q[3..7]
        );
        for (j, r) in ranges.iter().enumerate().skip(1) {
            let x = q[6 + j];
            assert!(x >= r[0] && x <= r[1], "hinge {j} = {x} outside {r:?}");
        }
        v.extend_from_slice(e.qvel());
    }
    let (m, s) = mean_std(&v);
    assert!(
        m.abs() < 0.02 && (s - 0.1).abs() < 0.015,
        "qvel mean {m} std {s}"
    );
}

#[test]
fn task_reset_noise_and_goal_observation() {
    for id in ["pointmaze-large", "antmaze-giant", "humanoidmaze-medium"] {
        let mut e = env(id);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let tasks = e.maze().tasks();
        for (k, &(init, goal)) in tasks.iter().enumerate() {
            let (ob, goal_ob) = e.reset_task(init, goal, &mut rng).unwrap();
            assert_eq!(ob.len(), e.obs_dim());
            assert_eq!(goal_ob.len(), e.obs_dim());
            let (c, g) = (Maze::ij_to_xy(init), Maze::ij_to_xy(goal));
            for a in 0..2 {
                // U(-1, 1) * maze_unit / 4 = U(-1, 1) per axis on both ends.
                assert!(
                    (ob[a] - c[a]).abs() <= 1.0,
                    "{id} task {}: start {:?}",
                    k + 1,
                    &ob[..2]
                );
                assert!(
                    (goal_ob[a] - g[a]).abs() <= 1.0,
                    "{id} task {}: goal {:?}",
                    k + 1,
                    &goal_ob[..2]
                );
            }
            assert_eq!(
                e.goal_xy(),
                [goal_ob[0], goal_ob[1]],
                "goal obs xy is the noisy goal"
            );
            assert_eq!(e.xy(), [ob[0], ob[1]]);
            assert!(!e.is_success(), "no task starts inside its goal");
            if ob.len() > 2 {
                // The goal posture comes from random actions after a separate base reset.
                let d: f64 = ob[2..]
                    .iter()
                    .zip(&goal_ob[2..])
                    .map(|(a, b)| (a - b).abs())
                    .sum();
                assert!(d > 1e-3, "{id}: goal posture equals the start posture");
            }
        }
    }
}

#[test]
fn point_moves_by_position_increments() {
    // Free space: exactly 0.2 * action per step (actions are not clipped by the env).
    let mut e = env("pointmaze-medium");
    e.set_state(&[0.0, 0.0], &[0.0, 0.0]).unwrap();
    e.step(&[0.5, -1.5]).unwrap();
    let xy = e.xy();
    assert!(
        (xy[0] - 0.1).abs() < 1e-9 && (xy[1] + 0.3).abs() < 1e-9,
        "{xy:?}"
    );
    assert_eq!(e.qvel(), &[0.0, 0.0]);
    // Into the wall below cell (1, 1) (face at y = -2): the sphere (radius 0.7) stops about
    // 0.657 from the face.
    for _ in 0..40 {
        e.step(&[0.0, -1.0]).unwrap();
    }
    let y = e.xy()[1];
    assert!((y - (-2.0 + 0.657)).abs() < 0.02, "settled at y = {y}");
    assert!(e.step(&[0.0; 3]).is_err() && e.step(&[f64::NAN, 0.0]).is_err());
}

#[test]
fn torso_up_axis() {
    let mut e = env("antmaze-medium");
    let mut q = e.model().qpos0().to_vec();
    let v = vec![0.0; e.nv()];
    e.set_state(&q, &v).unwrap();
    assert!((e.torso_up_z().unwrap() - 1.0).abs() < 1e-12);
    // Half a turn about x: upside down. A quarter turn: on its side.
    q[3..7].copy_from_slice(&[0.0, 1.0, 0.0, 0.0]);
    e.set_state(&q, &v).unwrap();
    assert!((e.torso_up_z().unwrap() + 1.0).abs() < 1e-12);
    let h = std::f64::consts::FRAC_1_SQRT_2;
    q[3..7].copy_from_slice(&[h, 0.0, h, 0.0]);
    e.set_state(&q, &v).unwrap();
    assert!(e.torso_up_z().unwrap().abs() < 1e-12);
    assert_eq!(env("pointmaze-medium").torso_up_z(), None);
}

#[test]
fn replay_checks_shapes_and_reproduces_steps() {
    use lavl_datafiles::npy::Array;
    use sim_harness::replay::replay;
    let mut e = env("antmaze-medium");
    let q0 = e.model().qpos0().to_vec();
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let qpos = Array {
        shape: vec![15],
        data: lavl_datafiles::npy::Data::F32(f32s(&q0)),
    };
    let qvel = Array::f32_2d(1, 14, vec![0.0; 14]);
    let acts: Vec<f32> = (0..3 * 8).map(|k| ((k as f32) * 0.37).sin()).collect();
    let actions = Array::f32_2d(3, 8, acts.clone());
    let (obs, summary) = replay(&mut e, &qpos, &qvel, &actions).unwrap();
    assert_eq!((obs.shape.clone(), summary.rows), (vec![3, 29], 3));
    assert_eq!(
        summary.max_qpos_dev, None,
        "one recorded state, nothing to compare"
    );
    // Row 0 is the start state; row 2 is the state after two steps, as stepping directly gives.
    let mut direct = env("antmaze-medium");
    let q0_rounded: Vec<f64> = f32s(&q0).iter().map(|&x| x as f64).collect();
    direct.set_state(&q0_rounded, &[0.0; 14]).unwrap();
    for t in 0..2 {
        let a: Vec<f64> = acts[t * 8..(t + 1) * 8].iter().map(|&x| x as f64).collect();
        direct.step(&a).unwrap();
    }
    let row2: Vec<f64> = obs.to_f64()[2 * 29..3 * 29].to_vec();
    for (x, y) in row2.iter().zip(direct.obs()) {
        assert!((x - y).abs() <= 1e-6 * (1.0 + y.abs()), "{x} vs {y}");
    }
    // Shapes that do not fit the env are refused, naming the array.
    let bad = Array::f32_2d(1, 13, vec![0.0; 13]);
    let err = replay(&mut e, &qpos, &bad, &actions)
        .unwrap_err()
        .to_string();
    assert!(err.contains("qvel") && err.contains("14"), "{err}");
    let two = Array::f32_2d(2, 14, vec![0.0; 28]);
    let err = replay(&mut e, &qpos, &two, &actions)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("qvel") && err.contains("as many rows as qpos"),
        "{err}"
    );
}
