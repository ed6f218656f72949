//! End-to-end: a short run on a tiny point dataset learns an ordered value; checkpoints resume
//! exactly; the forward API reads checkpoints.

use std::path::PathBuf;

use burn::tensor::Tensor;
use lavl_trainer::agent::Agent;
use lavl_trainer::checkpoint::Checkpoint;
use lavl_trainer::config::{AgentKind, Config};
use lavl_trainer::data::Dataset;
use lavl_trainer::forward_checkpoint;
use lavl_trainer::nn::{tensor2, to_vec};
use lavl_trainer::synthetic::point_line;
use lavl_trainer::train::{METRICS_FILE, Trainer, checkpoint_path, default_device};

fn tmp(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("lavl-train-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn small_config(agent: AgentKind) -> Config {
    let mut c = Config::preset(agent, "pointmaze-medium-navigate", false).unwrap();
    c.value_hidden = vec![64, 64];
    c.actor_hidden = vec![32, 32];
    c.batch_size = 128;
    c.lr = 1e-3;
    c.log_interval = 50;
    c.checkpoint_interval = 100;
    c.val_batch_size = 64;
    c
}

fn metric_series(dir: &std::path::Path, key: &str) -> Vec<f64> {
    std::fs::read_to_string(dir.join(METRICS_FILE))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()[key]
                .as_f64()
                .unwrap()
        })
        .collect()
}

/// The mean of the last two logged value losses is under half the mean of the first two.
fn assert_value_loss_halves(dir: &std::path::Path) {
    let loss = metric_series(dir, "value/ivl_loss");
    let first = loss[..2].iter().sum::<f64>() / 2.0;
    let last = loss[loss.len() - 2..].iter().sum::<f64>() / 2.0;
    assert!(
        last < 0.5 * first,
        "value loss did not fall: {first} -> {last}"
    );
}

#[test]
fn lavl_learns_an_ordered_value_on_a_point_line() {
    let data = point_line(40, 101, 10.0, 1);
    let val = point_line(4, 101, 10.0, 2);
    let mut c = small_config(AgentKind::Lavl);
    c.steps = 600;
    c.discount = 0.99;
    let dir = tmp("learn");
    let mut t = Trainer::new(c, data, Some(val), default_device()).unwrap();
    t.run(&dir, false, None).unwrap();

    assert_value_loss_halves(&dir);
    assert!(
        metric_series(&dir, "val/value/ivl_loss")
            .iter()
            .all(|v| v.is_finite())
    );

    // An optimal trajectory from x = 0 to the goal x = 10: V should increase along it.
    let d = default_device();
    let states: Vec<f32> = (0..=50).flat_map(|i| [i as f32 * 0.2, 0.0]).collect();
    let goal: Vec<f32> = (0..=50).flat_map(|_| [10.0, 0.0]).collect();
    let v = to_vec(t.agent.lavl_value(
        &t.state.params,
        tensor2(states, [51, 2], &d),
        tensor2(goal, [51, 2], &d),
    ));
    let k = kendall(&v);
    assert!(
        k > 0.8,
        "Kendall order consistency {k} (chance is 0.5); values {v:?}"
    );

    let out = forward_checkpoint(&checkpoint_path(&dir), &[0.0, 0.0], &[10.0, 0.0]).unwrap();
    assert_eq!(out.subgoal.len(), 10);
    let n: f32 = out.subgoal.iter().map(|x| x * x).sum::<f32>().sqrt();
    assert!((n - 10f32.sqrt()).abs() < 1e-4, "subgoal norm {n}");
    assert!(out.action.iter().all(|a| (-1.0..=1.0).contains(a)));
    let value = out.value.unwrap();
    assert!(
        (value - v[0]).abs() < 1e-4,
        "forward value {value} vs trainer {}",
        v[0]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The pointmaze-medium files of `tests/data`, made by `sim-harness generate` (MuJoCo dynamics,
/// the noisy-oracle expert; `tests/data/generate.sh`): 30 training episodes of 201 rows with 3
/// validation episodes, and 10 held-out episodes from another seed.
fn generated_pointmaze(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

#[test]
fn lavl_learns_an_ordered_value_on_a_generated_pointmaze_dataset() {
    let path = generated_pointmaze("pointmaze-medium-tiny.npz");
    let data = Dataset::load_npz(&path).unwrap();
    let val = Dataset::load_npz(&Dataset::val_path(&path)).unwrap();
    let held_out =
        Dataset::load_npz(&generated_pointmaze("pointmaze-medium-held-out.npz")).unwrap();
    assert_eq!(
        (data.rows(), data.obs_dim, data.action_dim),
        (30 * 201, 2, 2)
    );
    let mut c = small_config(AgentKind::Lavl);
    c.steps = 800;
    let dir = tmp("pointmaze");
    let mut t = Trainer::new(c, data, Some(val), default_device()).unwrap();
    t.run(&dir, false, None).unwrap();

    assert_value_loss_halves(&dir);

    // The first 60 rows of each held-out episode, where the expert heads for its first goal
    // (it reaches about 1.9 goals per 201 rows), every 4th state, towards the state at row 60:
    // V should rise along the way. Later segments mix goals and hovering, so no value orders
    // them; the mean over episodes is the test (chance is 0.5).
    let d = default_device();
    let mut ks = Vec::new();
    let mut start = 0;
    while start < held_out.rows() {
        let end = held_out.final_valid_row[start] as usize + 1;
        let goal_row = start + 60;
        let rows: Vec<usize> = (start..=goal_row).step_by(4).collect();
        let states: Vec<f32> = rows
            .iter()
            .flat_map(|&r| held_out.obs(r).to_vec())
            .collect();
        let goals: Vec<f32> = rows
            .iter()
            .flat_map(|_| held_out.obs(goal_row).to_vec())
            .collect();
        let n = rows.len();
        let v = to_vec(t.agent.lavl_value(
            &t.state.params,
            tensor2(states, [n, 2], &d),
            tensor2(goals, [n, 2], &d),
        ));
        ks.push(kendall(&v));
        start = end + 1;
    }
    assert_eq!(ks.len(), 10);
    let mean = ks.iter().sum::<f64>() / ks.len() as f64;
    assert!(
        mean > 0.8,
        "mean Kendall order consistency {mean} over held-out episodes {ks:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn flat(ts: &[Tensor<2>]) -> Vec<f32> {
    ts.iter().flat_map(|t| to_vec(t.clone())).collect()
}

fn resume_matches_uninterrupted(agent: AgentKind) {
    resume_matches_uninterrupted_with(agent, agent.as_str(), |_| {});
}

/// `label` names the run folders (tests run in parallel).
fn resume_matches_uninterrupted_with(agent: AgentKind, label: &str, tweak: fn(&mut Config)) {
    let data = point_line(10, 51, 5.0, 3);
    let mut c = small_config(agent);
    tweak(&mut c);
    c.steps = 40;
    c.checkpoint_interval = 20;
    c.log_interval = 10;
    c.val_batch_size = 0;
    let d = default_device();

    let full_dir = tmp(&format!("full-{label}"));
    let mut full = Trainer::new(c.clone(), data.clone(), None, d.clone()).unwrap();
    full.run(&full_dir, false, None).unwrap();

    // "Killed" after step 25: the last checkpoint is from step 20.
    let dir = tmp(&format!("resume-{label}"));
    let mut first = Trainer::new(c.clone(), data.clone(), None, d.clone()).unwrap();
    first.run(&dir, false, Some(25)).unwrap();
    let ck = Checkpoint::read(&checkpoint_path(&dir)).unwrap();
    assert_eq!(ck.u64s["train.step"], vec![25]);
    // Simulate the kill: restore the step-20 checkpoint from a third run that stopped there.
    let mut at20 = Trainer::new(c.clone(), data.clone(), None, d.clone()).unwrap();
    at20.run(&dir, false, Some(20)).unwrap();
    let restored =
        Trainer::from_checkpoint(&checkpoint_path(&dir), None, data.clone(), None, d.clone())
            .unwrap();
    assert_eq!(restored.state.step, 20);
    assert_eq!(restored.state.rng, at20.state.rng);
    assert_eq!(flat(&restored.state.params), flat(&at20.state.params));
    assert_eq!(flat(&restored.state.target), flat(&at20.state.target));
    assert_eq!(flat(&restored.state.adam.m), flat(&at20.state.adam.m));
    assert_eq!(flat(&restored.state.adam.v), flat(&at20.state.adam.v));
    assert_eq!(
        to_vec(restored.state.ema_v.clone()),
        to_vec(at20.state.ema_v.clone())
    );
    assert_eq!(restored.agent.config, c);
    assert_eq!(restored.state.obs_norm, at20.state.obs_norm);
    assert_eq!(restored.state.obs_norm.is_some(), c.normalize_obs);

    let mut resumed = restored;
    resumed.run(&dir, false, None).unwrap();
    assert_eq!(resumed.state.step, 40);
    assert_eq!(resumed.state.rng, full.state.rng);
    let (a, b) = (flat(&resumed.state.params), flat(&full.state.params));
    let max_diff = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(max_diff < 1e-5, "resumed params differ by {max_diff}");
    let (a, b) = (flat(&resumed.state.target), flat(&full.state.target));
    let max_diff = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(max_diff < 1e-5, "resumed targets differ by {max_diff}");
    // Metric lines after the checkpoint are replaced, not duplicated.
    let steps = metric_series(&dir, "step");
    assert_eq!(steps, vec![10.0, 20.0, 30.0, 40.0]);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&full_dir);
}

#[test]
fn lavl_resume_matches_uninterrupted_run() {
    resume_matches_uninterrupted(AgentKind::Lavl);
}

#[test]
fn hiql_resume_matches_uninterrupted_run() {
    resume_matches_uninterrupted(AgentKind::Hiql);
}

#[test]
fn new_agents_resume_exactly() {
    // QRL's scalar parameters (IQE logit, log lambda), GCIQL's and LAVL-HV's extra targets and
    // CRL's critic all round-trip through the checkpoint.
    resume_matches_uninterrupted_with(AgentKind::Qrl, "qrl-resume", |c| c.latent_dim = 16);
    resume_matches_uninterrupted_with(AgentKind::Crl, "crl-resume", |c| c.latent_dim = 16);
    resume_matches_uninterrupted(AgentKind::Gciql);
    resume_matches_uninterrupted(AgentKind::LavlHv);
}

#[test]
fn lavl_of_standardised_inputs_and_xy_direction_subgoals_resumes_exactly() {
    resume_matches_uninterrupted_with(AgentKind::Lavl, "lavl-xy", |c| {
        c.normalize_obs = true;
        c.goal_dims = 2;
        c.subgoals = lavl_trainer::config::SubgoalSpace::XyDirection;
    });
}

#[test]
fn gcivl_trains_and_forward_reads_its_checkpoint() {
    let data = point_line(10, 51, 5.0, 4);
    let mut c = small_config(AgentKind::Gcivl);
    c.steps = 20;
    let dir = tmp("gcivl");
    let mut t = Trainer::new(c, data, None, default_device()).unwrap();
    t.run(&dir, false, None).unwrap();
    let out = forward_checkpoint(&checkpoint_path(&dir), &[1.0, 0.0], &[4.0, 0.0]).unwrap();
    assert!(out.subgoal.is_empty() && out.value.is_none());
    assert_eq!(out.action.len(), 2);
    let err = forward_checkpoint(&checkpoint_path(&dir), &[1.0], &[4.0, 0.0]).unwrap_err();
    assert!(err.to_string().contains("obs"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn gcbc_learns_the_datasets_actions_and_forward_reads_its_checkpoint() {
    let data = point_line(10, 51, 5.0, 4);
    let mut c = small_config(AgentKind::Gcbc);
    c.steps = 300;
    c.log_interval = 10;
    let dir = tmp("gcbc");
    let mut t = Trainer::new(c, data, None, default_device()).unwrap();
    t.run(&dir, false, None).unwrap();
    // Behaviour cloning: the actions' squared error falls as the actor fits them, and the
    // actor steers along the line towards the goal, as the data's actions do.
    let mse = metric_series(&dir, "actor/mse");
    let (first, last) = (mse[0], mse[mse.len() - 1]);
    assert!(last < first, "actor/mse {first} -> {last}");
    for (x, goal, sign) in [(1.0, 4.0, 1.0), (4.0, 0.5, -1.0), (2.5, 4.5, 1.0)] {
        let out = forward_checkpoint(&checkpoint_path(&dir), &[x, 0.0], &[goal, 0.0]).unwrap();
        assert!(
            sign * out.action[0] > 0.3,
            "x {x}, goal {goal}: action {:?}",
            out.action
        );
    }
    let out = forward_checkpoint(&checkpoint_path(&dir), &[1.0, 0.0], &[4.0, 0.0]).unwrap();
    assert!(out.subgoal.is_empty() && out.value.is_none());
    assert_eq!(out.action.len(), 2);
    let model = lavl_trainer::ForwardModel::load(&checkpoint_path(&dir)).unwrap();
    let err = model.values(&[1.0, 0.0], &[4.0, 0.0]).unwrap_err();
    assert!(err.to_string().contains("gcbc"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn checkpoint_has_format_names_and_metadata() {
    let data = point_line(5, 31, 5.0, 5);
    let mut c = small_config(AgentKind::Lavl);
    c.steps = 2;
    let dir = tmp("names");
    let mut t = Trainer::new(c, data, None, default_device()).unwrap();
    t.run(&dir, false, None).unwrap();
    let ck = Checkpoint::read(&checkpoint_path(&dir)).unwrap();
    use lavl_runtime::names::{TensorName, meta};
    let mut model = 0;
    for name in ck.f32s.keys() {
        if name.starts_with("target.") || name.starts_with("train.") {
            continue;
        }
        assert!(
            TensorName::parse(name).is_some(),
            "non-canonical name {name}"
        );
        model += 1;
    }
    assert!(ck.f32s.contains_key("target.rep.layers.0.weight"));
    assert_eq!(ck.f32s["rep.layers.0.weight"].0, vec![2, 64]);
    assert_eq!(ck.f32s["rep.layers.0.bias"].0, vec![64]);
    assert_eq!(ck.f32s["high_actor.layers.2.weight"].0, vec![32, 10]);
    let agent = Agent::new(t.agent.config.clone(), 2, 2);
    assert_eq!(model, agent.layout.num_tensors());
    for (k, v) in [
        (meta::CHECKPOINT, "1"),
        (meta::AGENT, "lavl"),
        (meta::ENV_ID, "pointmaze-medium-navigate-v0"),
        (meta::OBS_DIM, "2"),
        (meta::GOAL_DIM, "2"),
        (meta::ACTION_DIM, "2"),
        (meta::SUBGOAL_DIM, "10"),
        (meta::LATENT_DIM, "64"),
        (meta::SUBGOAL_STEPS, "25"),
        (meta::DISCOUNT, "0.999"),
        (meta::ACTION_LOW, "-1"),
        (meta::ACTION_HIGH, "1"),
        (meta::ACTIVATION, "gelu_tanh"),
        (meta::DATASET, "synthetic-point-line"),
        (meta::TRAIN_STEPS, "2"),
    ] {
        assert_eq!(
            ck.metadata.get(k).map(String::as_str),
            Some(v),
            "metadata {k}"
        );
    }
    assert!(ck.metadata.contains_key(meta::TRAINER_REVISION));
    assert_eq!(ck.config(&checkpoint_path(&dir)).unwrap(), t.agent.config);
    assert!(dir.join("config.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Kendall order consistency of f32 values (trajectories here have many states).
fn kendall(v: &[f32]) -> f64 {
    let v: Vec<f64> = v.iter().map(|&x| x as f64).collect();
    lavl_datafiles::kendall::order_consistency(&v).expect("two or more states")
}

#[test]
fn gciql_qrl_crl_and_lavl_hv_train_and_their_values_rank_distance_to_the_goal() {
    // Each new agent trains on the line and the loss of what it learns first falls. Its value
    // (GCIQL's V, QRL's -d, LAVL-HV's high value) is higher near the goal than far from it, on
    // both sides; CRL, which has no V, steers towards the goal, as the data's actions do.
    // (Steering is not asserted for the others: on this 2-d line a 1,000-step critic or HIQL's
    // 10-d goal representation leaves the actions of some states wrong, HIQL's own too.)
    for (kind, watched) in [
        (AgentKind::Gciql, "critic/loss"),
        (AgentKind::Qrl, "dynamics/loss"),
        (AgentKind::Crl, "critic/loss"),
        (AgentKind::LavlHv, "high_value/ivl_loss"),
    ] {
        let data = point_line(10, 51, 5.0, 4);
        let mut c = small_config(kind);
        c.steps = 1000;
        c.log_interval = 20;
        if kind == AgentKind::Qrl || kind == AgentKind::Crl {
            c.latent_dim = 16;
        }
        if kind != AgentKind::LavlHv {
            // A BC weight of 1 and a short horizon: the pointmaze presets' weights (0.0003 to
            // 0.03) and discount 0.99 need far more than 1,000 steps of critic.
            c.alpha = 1.0;
            c.discount = 0.9;
        }
        let dir = tmp(kind.as_str());
        let mut t = Trainer::new(c, data, None, default_device()).unwrap();
        t.run(&dir, false, None).unwrap();
        let series = metric_series(&dir, watched);
        let head = series[..5].iter().sum::<f64>() / 5.0;
        let tail = series[series.len() - 5..].iter().sum::<f64>() / 5.0;
        assert!(tail < head, "{kind:?}: {watched} {head} -> {tail}");
        let ck = checkpoint_path(&dir);
        if kind == AgentKind::Crl {
            for (x, goal, sign) in [(1.0, 4.0, 1.0), (4.0, 0.5, -1.0), (2.5, 4.5, 1.0)] {
                let out = forward_checkpoint(&ck, &[x, 0.0], &[goal, 0.0]).unwrap();
                assert!(
                    sign * out.action[0] > 0.2,
                    "{kind:?}: x {x}, goal {goal}: action {:?}",
                    out.action
                );
            }
        } else {
            let model = lavl_trainer::ForwardModel::load(&ck).unwrap();
            for (near, far, goal) in [(3.6, 1.0, 4.0), (0.8, 4.0, 0.5)] {
                let v = model
                    .values(&[near, 0.0, far, 0.0], &[goal, 0.0, goal, 0.0])
                    .unwrap();
                assert!(
                    v[0] > v[1],
                    "{kind:?}: goal {goal}: V(x = {near}) = {} <= V(x = {far}) = {}",
                    v[0],
                    v[1]
                );
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
