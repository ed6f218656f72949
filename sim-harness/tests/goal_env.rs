//! `evaluate()` on an environment that is no maze: a point on a line with no planar position,
//! no grid and no torso, written against `GoalEnv` alone. Its numbers are worked out by hand.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use sim_harness::env::{EnvError, StepInfo};
use sim_harness::eval::{Controller, EvalConfig, evaluate};
use sim_harness::goal_env::GoalEnv;

/// Task k starts at 0 with the goal at `k`; a step moves by the action (clamped to [-1, 1]).
/// Success when within 0.5 of the goal.
struct Line {
    x: f64,
    goal: f64,
}

impl GoalEnv for Line {
    fn id(&self) -> String {
        "line-v0".into()
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn eval_cap(&self) -> usize {
        3
    }
    fn task_count(&self) -> usize {
        5
    }
    fn reset_for_task(
        &mut self,
        task: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<(Vec<f64>, Vec<f64>), EnvError> {
        // Noise that cannot change the outcome, so the rng is drawn from as a real env does.
        self.x = rng.random_range(-0.01..0.01);
        self.goal = task as f64;
        Ok((vec![self.x], vec![self.goal]))
    }
    fn step(&mut self, action: &[f64]) -> Result<StepInfo, EnvError> {
        self.x += action[0];
        Ok(StepInfo {
            success: (self.x - self.goal).abs() <= 0.5,
        })
    }
    fn observe(&self, out: &mut Vec<f64>) {
        out.clear();
        out.push(self.x);
    }
    fn task_cells(&self, _task: usize) -> Option<([usize; 2], [usize; 2])> {
        None
    }
    fn xy(&self) -> Option<[f64; 2]> {
        None
    }
    fn goal_xy(&self) -> Option<[f64; 2]> {
        None
    }
    fn torso_up_z(&self) -> Option<f64> {
        None
    }
}

/// Full speed towards the goal.
struct Towards;

impl Controller<Line> for Towards {
    fn reset(&mut self, _rng: &mut ChaCha8Rng) {}
    fn act(
        &mut self,
        _env: &Line,
        obs: &[f64],
        goal: &[f64],
        _rng: &mut ChaCha8Rng,
        out: &mut [f64],
    ) -> Result<(), String> {
        out[0] = (goal[0] - obs[0]).signum();
        Ok(())
    }
}

#[test]
fn evaluates_an_env_without_a_maze() {
    let mut env = Line { x: 0.0, goal: 0.0 };
    let cfg = EvalConfig {
        episodes: 4,
        seed: 0,
        max_steps: None,
        realtime_period: None,
        keep_paths: true,
        tasks: Vec::new(),
        faults: Vec::new(),
    };
    let mut episodes = 0;
    let report = evaluate(&mut env, &mut Towards, "towards", &cfg, &mut |_, _| {
        episodes += 1
    })
    .unwrap();
    assert_eq!(episodes, 20);
    assert_eq!(report.env, "line-v0");
    assert_eq!(report.max_steps, 3, "the env's cap");
    // One unit a step and 3 steps: goals 1, 2 and 3 are reached (in 1, 2, 3 steps), 4 and 5 not.
    let rates: Vec<f64> = report.tasks.iter().map(|t| t.success_rate).collect();
    assert_eq!(rates, [1.0, 1.0, 1.0, 0.0, 0.0]);
    assert!((report.success_rate - 0.6).abs() < 1e-12);
    let lengths: Vec<f64> = report.tasks.iter().map(|t| t.mean_length).collect();
    assert_eq!(lengths, [1.0, 2.0, 3.0, 3.0, 3.0]);
    for t in &report.tasks {
        assert_eq!((t.init_ij, t.goal_ij), (None, None));
        for e in &t.episodes {
            assert!(
                e.start.is_none() && e.end.is_none() && e.path.is_empty() && e.end_up_z.is_none()
            );
        }
    }
    let bad = EvalConfig {
        tasks: vec![6],
        ..cfg
    };
    let e = evaluate(&mut env, &mut Towards, "towards", &bad, &mut |_, _| ()).unwrap_err();
    assert_eq!(e.to_string(), "task id 6 out of range: expected 1..=5");
}

#[test]
fn the_registry_lists_every_maze_id_and_opens_each_family() {
    use sim_harness::registry::{FAMILIES, all_ids, family_of, open};
    let ids = all_ids();
    // 3 bodies x 3 mazes x 2 dataset kinds.
    assert_eq!(ids.len(), 18);
    assert!(ids.contains(&"antmaze-medium-navigate-v0".to_string()));
    assert!(ids.contains(&"humanoidmaze-giant-stitch-v0".to_string()));
    for id in &ids {
        assert_eq!(sim_harness::env::EnvSpec::parse(id).unwrap().id(), *id);
    }
    let assets = sim_harness::env::default_assets_dir();
    for (f, dims) in FAMILIES.iter().zip([(2, 2), (29, 8), (69, 21)]) {
        let id = (f.ids)()[0].clone();
        assert_eq!(family_of(&id).unwrap().name, f.name);
        let env = open(&id, &assets).unwrap();
        assert_eq!((env.obs_dim(), env.action_dim()), dims, "{id}");
        assert_eq!(env.id(), id);
        assert_eq!(env.task_count(), 5);
    }
}

#[test]
fn an_id_of_no_family_is_named_with_the_families() {
    let e = sim_harness::registry::open("cube-single-play-v0", std::path::Path::new("."))
        .err()
        .unwrap();
    assert_eq!(
        e.to_string(),
        "unknown env id 'cube-single-play-v0': expected an id of one of the families pointmaze, antmaze, humanoidmaze (`sim-harness envs` lists every id)"
    );
    // A maze id spelt wrong keeps the maze grammar's message.
    let e = sim_harness::env::EnvSpec::parse("antmaze-huge").unwrap_err();
    assert!(e.to_string().contains("{medium,large,giant}"), "{e}");
}
