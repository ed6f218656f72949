//! The scripted experts reach the goals of the evaluation tasks (a cheap subset of the
//! README's success table: a broken env, oracle or gait makes these fail).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim_harness::env::{Env, EnvSpec, default_assets_dir};
use sim_harness::eval::{EvalConfig, evaluate};
use sim_harness::expert::{
    AntGait, Expert, REFLEX_LEAD, TrotParams, gait_torques, leg_gains, reflex_phase, upright_factor,
};
use std::f64::consts::PI;

fn success_with(id: &str, gait: AntGait, episodes: usize, tasks: Vec<usize>) -> f64 {
    let spec = EnvSpec::parse(id).unwrap();
    let mut env = Env::new(spec, &default_assets_dir()).unwrap();
    let mut ex = Expert::for_body(spec.body).unwrap().with_gait(gait);
    let cfg = EvalConfig {
        episodes,
        seed: 9,
        max_steps: None,
        realtime_period: None,
        keep_paths: false,
        tasks,
        faults: vec![],
    };
    let r = evaluate(&mut env, &mut ex, "expert", &cfg, &mut |_, _| {}).unwrap();
    for t in &r.tasks {
        assert_eq!(t.episodes.len(), episodes);
        assert!(t.mean_length <= r.max_steps as f64);
    }
    r.success_rate
}

fn success(id: &str, episodes: usize, tasks: Vec<usize>) -> f64 {
    success_with(id, AntGait::default(), episodes, tasks)
}

#[test]
fn point_expert_solves_medium() {
    assert_eq!(success("pointmaze-medium", 4, vec![]), 1.0);
}

#[test]
fn ant_expert_solves_medium_tasks() {
    // Two tasks, two episodes each (about 1000 env steps): the trot, the body-frame steering and
    // the oracle all have to work for the ant to cross the maze within the cap.
    assert_eq!(success("antmaze-medium", 2, vec![1, 3]), 1.0);
}

#[test]
fn clocked_trot_solves_medium_tasks() {
    assert_eq!(
        success_with("antmaze-medium", AntGait::Trot, 2, vec![2, 5]),
        1.0
    );
}

#[test]
fn reflex_is_the_default_gait() {
    let ex = Expert::for_body(EnvSpec::parse("antmaze-medium").unwrap().body).unwrap();
    assert_eq!(ex.gait(), Some(AntGait::Reflex));
}

/// Hip angles and rates of a trot at phase `phi` with steering `gains`, amplitude `amp`, written
/// into a neutral ant state (qpos order: hip1, ankle1, ..., hip4, ankle4).
fn state_at_phase(phi: f64, gains: &[f64; 4], amp: f64, p: &TrotParams) -> (Vec<f64>, Vec<f64>) {
    let mut qpos = vec![0.0; 15];
    let mut qvel = vec![0.0; 14];
    qpos[2] = 0.5;
    qpos[3] = 1.0; // identity quaternion: yaw 0
    let omega = 2.0 * PI * p.f;
    for k in 0..4 {
        let off = if k % 2 == 0 { 0.0 } else { PI };
        qpos[7 + 2 * k] = amp * gains[k] * (phi + off).sin();
        qvel[6 + 2 * k] = amp * omega * gains[k] * (phi + off).cos();
    }
    (qpos, qvel)
}

#[test]
fn reflex_phase_reads_the_trot_phase_back_plus_the_lead() {
    // A state on the trot's ideal hip trajectory at phase phi must read back as phi + lead,
    // whatever the steering and the amplitude: X = sum sign_k c_k hip_k = amp sin(phi) sum c_k^2
    // and its rate = amp omega cos(phi) sum c_k^2.
    let p = TrotParams::TUNED;
    for gains in [
        [0.7, -0.7, -0.7, 0.7],
        [1.0, 0.2, -1.0, -0.2],
        [-0.3, 1.2, 0.3, -1.2],
    ] {
        for i in 0..16 {
            let phi = 2.0 * PI * (i as f64 + 0.25) / 16.0;
            for amp in [0.05, 0.5] {
                let (qpos, qvel) = state_at_phase(phi, &gains, amp, &p);
                let got = reflex_phase(&p, &qpos, &qvel, &gains);
                let want = (phi + REFLEX_LEAD).rem_euclid(2.0 * PI);
                let diff = (got - want + PI).rem_euclid(2.0 * PI) - PI;
                assert!(
                    diff.abs() < 1e-9,
                    "phi {phi} gains {gains:?}: {got} vs {want}"
                );
            }
        }
    }
}

#[test]
fn reflex_action_is_a_function_of_the_state_and_the_trot_is_not() {
    // Two experts with different histories (episode seeds, earlier steps) must give the reflex
    // gait's noise-free action the same bits on the same state and goal; the trot's clock makes
    // it differ (the hidden state this gait exists to remove).
    let spec = EnvSpec::parse("antmaze-medium").unwrap();
    let mut env = Env::new(spec, &default_assets_dir()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    env.reset_task((1, 1), (6, 6), &mut rng).unwrap();
    let mut walker = Expert::for_body(spec.body).unwrap().with_sigma(0.2);
    walker.reset(&mut rng);
    let mut a = vec![0.0; 8];
    for _ in 0..30 {
        walker.act(&env, &mut rng, &mut a);
        env.step(&a).unwrap();
    }
    let (qpos, qvel) = (env.qpos().to_vec(), env.qvel().to_vec());
    for (gait, same) in [(AntGait::Reflex, true), (AntGait::Trot, false)] {
        let mut actions = Vec::new();
        for seed in [10, 11] {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            let mut ex = Expert::for_body(spec.body)
                .unwrap()
                .with_sigma(0.0)
                .with_gait(gait);
            ex.reset(&mut r);
            for _ in 0..seed - 9 {
                ex.act(&env, &mut r, &mut a);
            }
            env.set_state(&qpos, &qvel).unwrap();
            ex.act(&env, &mut r, &mut a);
            actions.push(a.clone());
        }
        assert_eq!(actions[0] == actions[1], same, "{gait:?}: {actions:?}");
    }
}

#[test]
fn reflex_action_is_the_pd_law_at_the_read_phase() {
    // Outside the goal cell the expert's noise-free action equals gait_torques at the phase
    // reflex_phase reads, with the oracle direction's gains scaled by the righting reflex
    // (catches a gait wired to the wrong phase or gains).
    let spec = EnvSpec::parse("antmaze-medium").unwrap();
    let mut env = Env::new(spec, &default_assets_dir()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    env.reset_task((1, 1), (1, 6), &mut rng).unwrap();
    let mut ex = Expert::for_body(spec.body).unwrap().with_sigma(0.0);
    let mut a = vec![0.0; 8];
    let p = TrotParams::TUNED;
    for _ in 0..20 {
        let d = sim_harness::expert::oracle_direction(env.maze(), env.xy(), env.goal_xy());
        let level = upright_factor(env.qpos());
        let gains = leg_gains(&p, env.qpos(), env.qvel(), d).map(|c| c * level);
        let phase = reflex_phase(&p, env.qpos(), env.qvel(), &gains);
        let mut want = vec![0.0; 8];
        gait_torques(&p, phase, env.qpos(), env.qvel(), &gains, &mut want);
        ex.act(&env, &mut rng, &mut a);
        assert_eq!(a, want);
        assert_eq!(ex.phase(), phase);
        env.step(&a).unwrap();
    }
}

#[test]
fn righting_reflex_scales_the_steering_by_tilt_and_height() {
    // qpos[2] = torso height, qpos[3..7] = quaternion (w, x, y, z).
    let pose = |height: f64, tilt_deg: f64| {
        let h = (tilt_deg.to_radians() / 2.0).sin_cos();
        let mut q = vec![0.0; 15];
        q[2] = height;
        q[3] = h.1;
        q[4] = h.0; // about the x axis: up-axis z = cos(tilt)
        q
    };
    assert_eq!(upright_factor(&pose(0.5, 0.0)), 1.0);
    assert_eq!(upright_factor(&pose(0.5, 15.0)), 1.0); // cos 15 deg = 0.966 >= 0.95
    assert_eq!(upright_factor(&pose(0.5, 40.0)), 0.0); // cos 40 deg = 0.766 <= 0.8
    let mid = upright_factor(&pose(0.5, 25.0)); // (cos 25 deg - 0.8) / 0.15
    assert!((mid - (25f64.to_radians().cos() - 0.8) / 0.15).abs() < 1e-12);
    assert_eq!(upright_factor(&pose(0.8, 0.0)), 0.0);
    assert!((upright_factor(&pose(0.725, 0.0)) - 0.5).abs() < 1e-12);
    // The smaller of the two wins.
    assert!((upright_factor(&pose(0.725, 25.0)) - mid.min(0.5)).abs() < 1e-12);
}

#[test]
fn short_cap_fails_ant_tasks() {
    // Guard against a success check that is always true: with a 5-step cap no task can be
    // reached, so every episode must fail and run to the cap.
    let spec = EnvSpec::parse("antmaze-medium").unwrap();
    let mut env = Env::new(spec, &default_assets_dir()).unwrap();
    let mut ex = Expert::for_body(spec.body).unwrap();
    let cfg = EvalConfig {
        episodes: 2,
        seed: 1,
        max_steps: Some(5),
        realtime_period: None,
        keep_paths: false,
        tasks: vec![1],
        faults: vec![],
    };
    let r = evaluate(&mut env, &mut ex, "expert", &cfg, &mut |_, _| {}).unwrap();
    assert_eq!(r.success_rate, 0.0);
    assert_eq!(r.tasks[0].mean_length, 5.0);
}
