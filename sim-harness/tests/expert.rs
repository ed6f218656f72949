//! The scripted experts reach the goals of the evaluation tasks (a cheap subset of the
//! README's success table: a broken env, oracle or gait makes these fail).

use sim_harness::env::{Env, EnvSpec, default_assets_dir};
use sim_harness::eval::{EvalConfig, evaluate};
use sim_harness::expert::Expert;

fn success(id: &str, episodes: usize, tasks: Vec<usize>) -> f64 {
    let spec = EnvSpec::parse(id).unwrap();
    let mut env = Env::new(spec, &default_assets_dir()).unwrap();
    let mut ex = Expert::for_agent(spec.agent).unwrap();
    let cfg = EvalConfig {
        episodes,
        seed: 9,
        max_steps: None,
        realtime_period: None,
        keep_paths: false,
        tasks,
    };
    let r = evaluate(&mut env, &mut ex, "expert", &cfg, &mut |_, _| {}).unwrap();
    for t in &r.tasks {
        assert_eq!(t.episodes.len(), episodes);
        assert!(t.mean_length <= r.max_steps as f64);
    }
    r.success_rate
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
fn short_cap_fails_ant_tasks() {
    // Guard against a success check that is always true: with a 5-step cap no task can be
    // reached, so every episode must fail and run to the cap.
    let spec = EnvSpec::parse("antmaze-medium").unwrap();
    let mut env = Env::new(spec, &default_assets_dir()).unwrap();
    let mut ex = Expert::for_agent(spec.agent).unwrap();
    let cfg = EvalConfig {
        episodes: 2,
        seed: 1,
        max_steps: Some(5),
        realtime_period: None,
        keep_paths: false,
        tasks: vec![1],
    };
    let r = evaluate(&mut env, &mut ex, "expert", &cfg, &mut |_, _| {}).unwrap();
    assert_eq!(r.success_rate, 0.0);
    assert_eq!(r.tasks[0].mean_length, 5.0);
}
