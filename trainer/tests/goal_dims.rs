//! Goals of the observation's first coordinates (`goal_dims`) and xy-direction subgoals: which
//! tensors are goals, which stay whole states, and what the networks take.

use lavl_runtime::names::Net;
use lavl_trainer::agent::{Agent, DeviceBatch};
use lavl_trainer::config::{AgentKind, Config, SubgoalSpace};
use lavl_trainer::data::ObsNorm;
use lavl_trainer::nn::{NetId, to_vec};
use lavl_trainer::rng::Rng;
use lavl_trainer::sampler::BatchIndices;
use lavl_trainer::synthetic::antmaze_shaped;
use lavl_trainer::train::default_device;

const OBS: usize = 29;
const ACT: usize = 8;

fn xy_config(agent: AgentKind) -> Config {
    let mut c = Config::preset(agent, "antmaze-medium-navigate", false).unwrap();
    c.goal_dims = 2;
    c.subgoals = SubgoalSpace::XyDirection;
    c
}

fn dims(agent: &Agent, id: NetId) -> (usize, usize) {
    let n = agent.layout.nets.iter().find(|n| n.id == id).unwrap();
    (n.dims[0], *n.dims.last().unwrap())
}

#[test]
fn networks_read_xy_goals_and_xy_direction_subgoals() {
    let lavl = Agent::new(xy_config(AgentKind::Lavl), OBS, ACT);
    assert_eq!(lavl.goal_dim, 2);
    assert_eq!(dims(&lavl, NetId::Runtime(Net::HighActor)), (OBS + 2, 2));
    assert_eq!(dims(&lavl, NetId::Runtime(Net::LowActor)), (OBS + 2, ACT));
    // phi keeps its width (10): only the policy's subgoal is the 2-d direction.
    assert_eq!(dims(&lavl, NetId::Runtime(Net::Rep)), (2, 10));
    assert_eq!(dims(&lavl, NetId::Runtime(Net::ValueState)).0, OBS);
    let hiql = Agent::new(xy_config(AgentKind::Hiql), OBS, ACT);
    assert_eq!(dims(&hiql, NetId::TrainOnly("goal_rep")).0, OBS + 2);
    let mut gcivl = xy_config(AgentKind::Gcivl);
    gcivl.subgoals = SubgoalSpace::Representation;
    let gcivl = Agent::new(gcivl, OBS, ACT);
    assert_eq!(dims(&gcivl, NetId::Runtime(Net::Actor)).0, OBS + 2);
    assert_eq!(dims(&gcivl, NetId::TrainOnly("value.0")).0, OBS + 2);
}

#[test]
fn uploaded_goals_are_the_prefix_and_high_targets_stay_whole() {
    let data = antmaze_shaped(4, 60, 3);
    let agent = Agent::new(xy_config(AgentKind::Lavl), data.obs_dim, data.action_dim);
    let idx = BatchIndices::sample(&data, &agent.batch_spec(16), &mut Rng::new(5));
    let norm = ObsNorm::of(&data, true);
    let b = DeviceBatch::upload(&data, &idx, agent.goal_dim, Some(&norm), &default_device());
    let check = |name: &str, t: &burn::tensor::Tensor<2>, rows: &[usize], width: usize| {
        assert_eq!(t.dims(), [rows.len(), width], "{name}");
        let v = to_vec(t.clone());
        for (k, &r) in rows.iter().enumerate() {
            for j in 0..width {
                // Standardised with the observation's statistics of coordinate j.
                let want = (data.obs(r)[j] - norm.mean[j]) / norm.std[j];
                assert_eq!(v[k * width + j], want, "{name} row {k} coordinate {j}");
            }
        }
    };
    check("obs", &b.obs, &idx.obs, OBS);
    check("value_goals", &b.value_goals, &idx.value_goals, 2);
    check(
        "low_goals",
        b.low_goals.as_ref().unwrap(),
        &idx.low_goals,
        2,
    );
    check(
        "high_goals",
        b.high_goals.as_ref().unwrap(),
        &idx.high_goals,
        2,
    );
    check(
        "random_goals",
        b.random_goals.as_ref().unwrap(),
        &idx.random_goals,
        2,
    );
    // High targets are also states (phi_S of the value): whole observations.
    check(
        "high_targets",
        b.high_targets.as_ref().unwrap(),
        &idx.high_targets,
        OBS,
    );
}

#[test]
fn rejects_goal_dims_wider_than_the_observation() {
    let mut c = xy_config(AgentKind::Lavl);
    c.goal_dims = OBS + 1;
    let e = c.goal_dim(OBS).unwrap_err().to_string();
    assert!(
        e.contains("goal_dims") && e.contains("30") && e.contains("29"),
        "{e}"
    );
}

#[test]
fn rejects_xy_direction_subgoals_on_goals_without_xy() {
    let mut c = xy_config(AgentKind::Lavl);
    c.goal_dims = 1;
    let e = c.goal_dim(OBS).unwrap_err().to_string();
    assert!(e.contains("subgoals") && e.contains("xy_direction"), "{e}");
}

#[test]
fn old_configs_without_the_fields_read_as_whole_goals_and_representations() {
    let mut v = serde_json::to_value(Config::defaults(AgentKind::Lavl)).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("goal_dims");
    o.remove("subgoals");
    let c: Config = serde_json::from_value(v).unwrap();
    assert_eq!(c.goal_dims, 0);
    assert_eq!(c.subgoals, SubgoalSpace::Representation);
    assert_eq!(c.goal_dim(OBS).unwrap(), OBS);
}
