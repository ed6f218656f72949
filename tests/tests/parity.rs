//! The trainer's forward pass (burn) on a checkpoint == `lavl-runtime` on the exported blob.
//!
//! The checkpoint is one the trainer writes (its own names, shapes and metadata), with every
//! tensor then perturbed at random (LayerNorm scales and shifts included, which a fresh
//! initialisation leaves at 1 and 0) so that each parameter matters.

use std::path::Path;

use lavl_exporter::{ExportOptions, export};
use lavl_runtime::random::SplitMix64;
use lavl_runtime::{Model, Policy};
use lavl_trainer::ForwardModel;
use lavl_trainer::checkpoint::write_random_checkpoint_with_config;
use lavl_trainer::config::{AgentKind, Config, SubgoalSpace};
use safetensors::SafeTensors;
use safetensors::tensor::TensorView;

/// The required bound on |trainer - runtime| for every output (the parity acceptance
/// criterion).
const TOLERANCE: f32 = 1e-5;

fn perturb(path: &Path, seed: u64) {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let mut rng = SplitMix64(seed);
    let mut owned: Vec<(String, Vec<usize>, Vec<u8>, safetensors::Dtype)> = Vec::new();
    for (name, view) in st.tensors() {
        let mut data = view.data().to_vec();
        if view.dtype() == safetensors::Dtype::F32 && !name.starts_with("train.") {
            for c in data.chunks_exact_mut(4) {
                let v = f32::from_le_bytes(c.try_into().unwrap()) + rng.uniform(-0.1, 0.1);
                c.copy_from_slice(&v.to_le_bytes());
            }
        }
        owned.push((name, view.shape().to_vec(), data, view.dtype()));
    }
    let views: Vec<(String, TensorView<'_>)> = owned
        .iter()
        .map(|(n, s, d, t)| (n.clone(), TensorView::new(*t, s.clone(), d).unwrap()))
        .collect();
    let out = safetensors::serialize(views, meta.metadata().clone()).unwrap();
    std::fs::write(path, out).unwrap();
}

fn max_err(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn check(agent: AgentKind, obs_dim: usize, action_dim: usize, seed: u64) {
    check_config(agent, obs_dim, action_dim, seed, |_| {});
}

/// [`check`] with the agent's default config changed by `tweak`.
fn check_config(
    agent: AgentKind,
    obs_dim: usize,
    action_dim: usize,
    seed: u64,
    tweak: fn(&mut Config),
) {
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("checkpoint.safetensors");
    let mut config = Config::defaults(agent);
    config.value_hidden = vec![64, 48];
    config.actor_hidden = vec![64, 48];
    config.seed = seed;
    tweak(&mut config);
    write_random_checkpoint_with_config(&ck, &config, obs_dim, action_dim).unwrap();
    perturb(&ck, seed + 1);

    let trainer = ForwardModel::load(&ck).unwrap();
    let goal_dim = trainer.goal_dim();
    // A blob's `rep` outputs the policy's subgoal width, which xy-direction subgoals are not.
    let with_value = agent == AgentKind::Lavl && config.subgoals == SubgoalSpace::Representation;
    let opts = ExportOptions {
        with_value,
        ..Default::default()
    };
    let blob = export(&std::fs::read(&ck).unwrap(), &opts).unwrap().blob;
    let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
    let model = Model::load_into(&blob, &mut storage).unwrap();
    let meta = model.meta();
    assert_eq!(
        (meta.obs_dim, meta.goal_dim, meta.action_dim),
        (obs_dim, goal_dim, action_dim)
    );
    let mut policy = Policy::new(&model);

    let mut rng = SplitMix64(seed + 2);
    let mut worst = 0.0f32;
    let mut moved = 0.0f32;
    for _ in 0..50 {
        let obs: Vec<f32> = (0..obs_dim).map(|_| rng.uniform(-3.0, 3.0)).collect();
        let goal: Vec<f32> = (0..goal_dim).map(|_| rng.uniform(-3.0, 3.0)).collect();
        let want = trainer.forward(&obs, &goal).unwrap();
        let mut action = vec![0.0f32; action_dim];
        policy.step(&obs, &goal, &mut action).unwrap();
        worst = worst.max(max_err(&action, &want.action));
        moved = moved.max(action.iter().fold(0.0, |m, a| m.max(a.abs())));
        if !want.subgoal.is_empty() {
            let mut sub = vec![0.0f32; meta.subgoal_dim];
            policy.subgoal(&obs, &goal, &mut sub).unwrap();
            worst = worst.max(max_err(&sub, &want.subgoal));
        }
        // A blob exported without the value networks has no value, whatever the checkpoint has.
        match want.value.filter(|_| with_value) {
            Some(v) => worst = worst.max((policy.value(&obs, &goal).unwrap() - v).abs()),
            None => assert!(policy.value(&obs, &goal).is_err()),
        }
    }
    assert!(worst <= TOLERANCE, "{agent:?}: max abs error {worst:e}");
    assert!(
        moved > 1e-3,
        "{agent:?}: actions all ~0, the comparison proves little"
    );
}

#[test]
fn lavl_checkpoint_matches_runtime() {
    check(AgentKind::Lavl, 29, 8, 1);
}

#[test]
fn hiql_checkpoint_matches_runtime() {
    check(AgentKind::Hiql, 29, 8, 2);
}

#[test]
fn gcivl_checkpoint_matches_runtime() {
    check(AgentKind::Gcivl, 2, 2, 3);
}

#[test]
fn gcbc_checkpoint_matches_runtime() {
    check(AgentKind::Gcbc, 29, 8, 8);
}

#[test]
fn gciql_checkpoint_matches_runtime() {
    check(AgentKind::Gciql, 29, 8, 11);
}

#[test]
fn qrl_checkpoint_matches_runtime() {
    check(AgentKind::Qrl, 29, 8, 12);
}

#[test]
fn crl_checkpoint_matches_runtime() {
    check(AgentKind::Crl, 29, 8, 13);
}

#[test]
fn lavl_hv_checkpoint_matches_runtime() {
    check(AgentKind::LavlHv, 29, 8, 14);
}

/// Goals of xy only, subgoals of xy direction, standardised observations (`goal_dims = 2`,
/// `subgoals = "xy_direction"`, `normalize_obs = true`).
fn xy(c: &mut Config) {
    c.goal_dims = 2;
    c.subgoals = SubgoalSpace::XyDirection;
    c.normalize_obs = true;
}

#[test]
fn lavl_checkpoint_with_standardised_observations_matches_runtime() {
    check_config(AgentKind::Lavl, 29, 8, 7, |c| c.normalize_obs = true);
}

#[test]
fn lavl_checkpoint_of_xy_goals_and_subgoals_matches_runtime() {
    check_config(AgentKind::Lavl, 29, 8, 4, xy);
}

#[test]
fn hiql_checkpoint_of_xy_goals_and_subgoals_matches_runtime() {
    check_config(AgentKind::Hiql, 29, 8, 5, xy);
}

#[test]
fn gcivl_checkpoint_of_xy_goals_matches_runtime() {
    check_config(AgentKind::Gcivl, 29, 8, 6, |c| {
        c.goal_dims = 2;
        c.normalize_obs = true;
    });
}
