//! Inference from a checkpoint with the burn model, for parity tests against `lavl-runtime`.

use std::path::Path;

use burn::tensor::Device;
use lavl_runtime::names::{Net, meta};

use crate::agent::Agent;
use crate::checkpoint::Checkpoint;
use crate::config::AgentKind;
use crate::data::ObsNorm;
use crate::error::{Result, TrainerError};
use crate::nn::{Tensor2Ext, length_normalize, tensor2, to_vec};

/// What the policy computes for one (observation, goal) pair.
#[derive(Clone, Debug, PartialEq)]
pub struct ForwardOut {
    /// High-actor mean normalised to length `sqrt(subgoal_dim)` (empty for flat GCIVL).
    pub subgoal: Vec<f32>,
    /// Low-actor (or flat actor) mean clipped to the action bounds.
    pub action: Vec<f32>,
    /// LAVL's value (LAVL only): for `value_arch` `lan`
    /// `-sqrt(sum (phi_S(s) - phi_G(phi(g)))^2 + 1e-6)` (epsilon as in docs/lavl.md 2, see
    /// [`crate::agent::LAN_EPS`]), otherwise the variant's value ([`crate::value_arch`]).
    pub value: Option<f32>,
}

/// A checkpoint's policy loaded into burn tensors.
pub struct ForwardModel {
    agent: Agent,
    params: Vec<burn::tensor::Tensor<2>>,
    device: Device,
    action_low: Vec<f32>,
    action_high: Vec<f32>,
    obs_norm: Option<ObsNorm>,
}

fn bounds(ck: &Checkpoint, path: &Path, key: &str, dim: usize) -> Result<Vec<f32>> {
    let raw = ck
        .metadata
        .get(key)
        .ok_or_else(|| TrainerError::Checkpoint {
            path: path.to_path_buf(),
            message: format!("metadata key `{key}` missing"),
        })?;
    // The one parser of this metadata format (the exporter uses it too).
    meta::parse_bounds(raw, dim)
        .map(|v| v.to_vec())
        .map_err(|e| TrainerError::Checkpoint {
            path: path.to_path_buf(),
            message: match e {
                meta::BoundsError::NotANumber => {
                    format!("metadata `{key}`: expected numbers, found {raw:?}")
                }
                meta::BoundsError::Count { found } => {
                    format!("metadata `{key}`: expected 1 or {dim} values, found {found}")
                }
            },
        })
}

impl ForwardModel {
    /// Loads the online networks of a checkpoint.
    pub fn load(path: &Path) -> Result<ForwardModel> {
        let device = crate::train::default_device();
        let ck = Checkpoint::read(path)?;
        let config = ck.config(path)?;
        let obs_dim = ck.meta_usize(path, meta::OBS_DIM)?;
        let action_dim = ck.meta_usize(path, meta::ACTION_DIM)?;
        config.goal_dim(obs_dim)?;
        let agent = Agent::new(config, obs_dim, action_dim);
        let params = ck.params(path, &agent, &device)?;
        let obs_norm = ck.obs_norm(path, &agent)?;
        Ok(ForwardModel {
            obs_norm,
            action_low: bounds(&ck, path, meta::ACTION_LOW, action_dim)?,
            action_high: bounds(&ck, path, meta::ACTION_HIGH, action_dim)?,
            agent,
            params,
            device,
        })
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.agent.obs_dim
    }

    /// Goal dimension (the observation's, or its first `goal_dims` coordinates).
    pub fn goal_dim(&self) -> usize {
        self.agent.goal_dim
    }

    /// Policy outputs for one observation and goal.
    pub fn forward(&self, obs: &[f32], goal: &[f32]) -> Result<ForwardOut> {
        let (d, gd) = (self.agent.obs_dim, self.agent.goal_dim);
        for (what, v, want) in [("obs", obs, d), ("goal", goal, gd)] {
            if v.len() != want {
                return Err(TrainerError::Shape {
                    what: what.into(),
                    expected: want,
                    found: v.len(),
                });
            }
        }
        let s = tensor2(self.standardised(obs, d), [1, d], &self.device);
        let g = tensor2(self.standardised(goal, gd), [1, gd], &self.device);
        let p = &self.params;
        let net = |n: Net| &self.agent.layout.nets[self.agent.net_index(n).expect("net present")];
        let clip = |a: Vec<f32>| -> Vec<f32> {
            a.iter()
                .enumerate()
                .map(|(i, x)| x.clamp(self.action_low[i], self.action_high[i]))
                .collect()
        };
        if !self.agent.config.agent.hierarchical() {
            let a = net(Net::Actor).forward(p, s.cat1(g));
            return Ok(ForwardOut {
                subgoal: Vec::new(),
                action: clip(to_vec(a)),
                value: None,
            });
        }
        let w = length_normalize(net(Net::HighActor).forward(p, s.clone().cat1(g.clone())));
        let a = net(Net::LowActor).forward(p, s.clone().cat1(w.clone()));
        // The runtime's value is LAVL's (LAN) only.
        let value = (self.agent.config.agent == AgentKind::Lavl)
            .then(|| to_vec(self.agent.lavl_value(p, s, g))[0]);
        Ok(ForwardOut {
            subgoal: to_vec(w),
            action: clip(to_vec(a)),
            value,
        })
    }
}

impl ForwardModel {
    /// Rows of `width` coordinates as the networks read them (standardised when the checkpoint
    /// has `obs_norm`).
    fn standardised(&self, rows: &[f32], width: usize) -> Vec<f32> {
        let mut v = rows.to_vec();
        if let Some(n) = &self.obs_norm {
            n.apply(&mut v, width);
        }
        v
    }

    /// The agent (config and layouts) of the checkpoint.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    /// V(s, g) for `n` row-major observations and goals (`obs` `[n, obs_dim]`, `goals`
    /// `[n, goal_dim]`), in batches of [`VALUE_BATCH`] rows: LAVL's value of its `value_arch`,
    /// for the others their value of [`Agent::value`]; an error for an agent without one (GCBC,
    /// CRL).
    pub fn values(&self, obs: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        let (d, gd) = (self.agent.obs_dim, self.agent.goal_dim);
        if !obs.len().is_multiple_of(d) {
            return Err(TrainerError::Shape {
                what: "observations (a multiple of obs_dim)".into(),
                expected: obs.len() / d * d,
                found: obs.len(),
            });
        }
        let n = obs.len() / d;
        if goals.len() != n * gd {
            return Err(TrainerError::Shape {
                what: "goals (one of goal_dim per observation)".into(),
                expected: n * gd,
                found: goals.len(),
            });
        }
        let mut out = Vec::with_capacity(n);
        for (o, g) in obs
            .chunks(VALUE_BATCH * d)
            .zip(goals.chunks(VALUE_BATCH * gd))
        {
            let rows = o.len() / d;
            let s = tensor2(self.standardised(o, d), [rows, d], &self.device);
            let g = tensor2(self.standardised(g, gd), [rows, gd], &self.device);
            let Some(v) = self.agent.value(&self.params, s, g) else {
                return Err(TrainerError::config(
                    "agent",
                    "an agent with a value function (any but gcbc and crl)",
                    self.agent.config.agent.as_str(),
                ));
            };
            out.extend(to_vec(v));
        }
        Ok(out)
    }
}

/// Rows per forward call of [`ForwardModel::values`].
pub const VALUE_BATCH: usize = 4096;

/// Loads `path` and runs [`ForwardModel::forward`] once.
///
/// `subgoal` is the high-actor mean rescaled to norm `sqrt(subgoal_dim)`, `action` the low-actor
/// mean given that subgoal, clipped to the checkpoint's action bounds, and `value` (LAVL only)
/// `-sqrt(sum (phi_S(s) - phi_G(phi(g)))^2 + 1e-6)`: the trainer's epsilon, inside the square root,
/// as in docs/lavl.md 2.
pub fn forward_checkpoint(path: &Path, obs: &[f32], goal: &[f32]) -> Result<ForwardOut> {
    ForwardModel::load(path)?.forward(obs, goal)
}
