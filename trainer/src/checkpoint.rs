//! Safetensors checkpoints (FORMAT.md section 1) with the full training state, written atomically.
//!
//! Model tensors use the canonical names; EMA targets live under `target.`, Adam moments under
//! `train.adam_m.` / `train.adam_v.`, and `train.step`, `train.rng` (U64) and `train.ema_v` hold
//! the rest of the state that `--resume` needs.

use std::collections::HashMap;
use std::path::Path;

use burn::tensor::{Device, Tensor};
use lavl_runtime::names::{CHECKPOINT_VERSION, TRAIN_PREFIX, meta, obs_norm};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::agent::Agent;
use crate::config::{AgentKind, Config};
use crate::data::ObsNorm;
use crate::error::{Result, TrainerError};
use crate::nn::{Adam, tensor2, to_vec};
use crate::rng::Rng;

/// Tensor name of the step counter.
pub const STEP: &str = "train.step";
/// Tensor name of the RNG state.
pub const RNG: &str = "train.rng";
/// Tensor name of LAVL's EMA of V.
pub const EMA_V: &str = "train.ema_v";

/// Everything that evolves during training.
#[derive(Clone, Debug)]
pub struct TrainState {
    /// Online parameters (flat, per [`Agent::layout`]).
    pub params: Vec<Tensor<2>>,
    /// EMA targets (per [`Agent::target_layout`]).
    pub target: Vec<Tensor<2>>,
    /// Optimizer.
    pub adam: Adam,
    /// LAVL's EMA of the batch mean of V, shape `[1]`.
    pub ema_v: Tensor<1>,
    /// Sampling RNG.
    pub rng: Rng,
    /// Gradient steps done.
    pub step: u64,
    /// Observation standardisation (`normalize_obs`), fixed at the start of training.
    pub obs_norm: Option<ObsNorm>,
}

impl TrainState {
    /// Fresh state: init from `seed`, targets copied, `ema_v = -1 / (1 - gamma)`.
    pub fn new(agent: &Agent, device: &Device) -> TrainState {
        let mut rng = Rng::new(agent.config.seed);
        let params = agent.layout.init(&mut rng, device);
        let target = agent.initial_targets(&params);
        let adam = Adam::new(agent.config.lr, &params);
        let ema_v = Tensor::from_floats([(-1.0 / (1.0 - agent.config.discount)) as f32], device);
        TrainState {
            params,
            target,
            adam,
            ema_v,
            rng,
            step: 0,
            obs_norm: None,
        }
    }
}

fn moment_name(kind: &str, name: &str) -> String {
    format!(
        "{TRAIN_PREFIX}adam_{kind}.{}",
        name.strip_prefix(TRAIN_PREFIX).unwrap_or(name)
    )
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Canonical shape on disk: `[in, out]` for weights, `[out]` for vectors.
fn disk_shape(shape: [usize; 2], is_weight: bool) -> Vec<usize> {
    if is_weight {
        shape.to_vec()
    } else {
        vec![shape[1]]
    }
}

/// The provenance string of this build: `git describe` at build time (see `build.rs`), or the
/// crate version when the sources were not a git checkout.
pub fn trainer_revision() -> String {
    env!("LAVL_TRAINER_REVISION").to_string()
}

/// Metadata of FORMAT.md section 1 for an agent.
pub fn metadata(
    agent: &Agent,
    dataset: &str,
    step: u64,
    revision: &str,
) -> HashMap<String, String> {
    let c = &agent.config;
    let mut m = HashMap::new();
    m.insert(meta::CHECKPOINT.into(), CHECKPOINT_VERSION.into());
    m.insert(meta::AGENT.into(), c.agent.as_str().into());
    m.insert(meta::ENV_ID.into(), c.env_id.clone());
    m.insert(meta::OBS_DIM.into(), agent.obs_dim.to_string());
    m.insert(meta::GOAL_DIM.into(), agent.goal_dim.to_string());
    m.insert(meta::ACTION_DIM.into(), agent.action_dim.to_string());
    if c.agent.hierarchical() {
        m.insert(meta::SUBGOAL_DIM.into(), c.policy_subgoal_dim().to_string());
    }
    if c.agent == AgentKind::Lavl {
        m.insert(meta::LATENT_DIM.into(), c.latent_dim.to_string());
    }
    m.insert(meta::SUBGOAL_STEPS.into(), c.subgoal_steps.to_string());
    m.insert(meta::DISCOUNT.into(), c.discount.to_string());
    m.insert(meta::ACTION_LOW.into(), "-1".into());
    m.insert(meta::ACTION_HIGH.into(), "1".into());
    m.insert(meta::ACTIVATION.into(), meta::ACTIVATION_GELU_TANH.into());
    m.insert(meta::DATASET.into(), dataset.into());
    m.insert(meta::TRAIN_STEPS.into(), step.to_string());
    m.insert(meta::TRAINER_REVISION.into(), revision.into());
    m.insert(
        meta::CONFIG.into(),
        serde_json::to_string(c).expect("config serialises"),
    );
    m
}

/// Writes `path` atomically (`lavl_datafiles::write_atomic`: temp file in the same folder,
/// fsync, rename, fsync of the folder, the temp file removed on error).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    lavl_datafiles::write_atomic(path, bytes).map_err(|e| TrainerError::io(path, e))
}

/// Serialises the agent's state with metadata into safetensors bytes.
pub fn to_bytes(
    agent: &Agent,
    state: &TrainState,
    dataset: &str,
    revision: &str,
) -> Result<Vec<u8>> {
    let mut entries: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    let names = agent.layout.names();
    for (i, (name, shape)) in names.iter().enumerate() {
        let is_w = name.ends_with(".weight");
        let shape_d = disk_shape(*shape, is_w);
        entries.push((
            name.clone(),
            Dtype::F32,
            shape_d.clone(),
            f32_bytes(&to_vec(state.params[i].clone())),
        ));
        entries.push((
            moment_name("m", name),
            Dtype::F32,
            shape_d.clone(),
            f32_bytes(&to_vec(state.adam.m[i].clone())),
        ));
        entries.push((
            moment_name("v", name),
            Dtype::F32,
            shape_d,
            f32_bytes(&to_vec(state.adam.v[i].clone())),
        ));
    }
    let tnames = agent.target_layout.names();
    for (i, (tname, (_, shape))) in agent
        .target_layout
        .target_names()
        .into_iter()
        .zip(tnames)
        .enumerate()
    {
        let is_w = tname.ends_with(".weight");
        entries.push((
            tname,
            Dtype::F32,
            disk_shape(shape, is_w),
            f32_bytes(&to_vec(state.target[i].clone())),
        ));
    }
    if let Some(n) = &state.obs_norm {
        for (name, v) in [(obs_norm::MEAN, &n.mean), (obs_norm::STD, &n.std)] {
            entries.push((name.into(), Dtype::F32, vec![v.len()], f32_bytes(v)));
        }
    }
    entries.push((
        EMA_V.into(),
        Dtype::F32,
        vec![1],
        f32_bytes(&to_vec(state.ema_v.clone())),
    ));
    entries.push((
        RNG.into(),
        Dtype::U64,
        vec![4],
        state
            .rng
            .state()
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect(),
    ));
    entries.push((
        STEP.into(),
        Dtype::U64,
        vec![1],
        state.step.to_le_bytes().to_vec(),
    ));
    let views: Vec<(String, TensorView<'_>)> = entries
        .iter()
        .map(|(n, d, s, b)| {
            (
                n.clone(),
                TensorView::new(*d, s.clone(), b).expect("sizes match by construction"),
            )
        })
        .collect();
    let md = metadata(agent, dataset, state.step, revision);
    safetensors::serialize(views, Some(md)).map_err(|e| TrainerError::Checkpoint {
        path: dataset.into(),
        message: format!("serialise: {e}"),
    })
}

/// Writes a checkpoint atomically.
pub fn save(
    path: &Path,
    agent: &Agent,
    state: &TrainState,
    dataset: &str,
    revision: &str,
) -> Result<()> {
    let bytes = to_bytes(agent, state, dataset, revision)?;
    write_atomic(path, &bytes)
}

/// Writes a training checkpoint with random parameters in every tensor (see
/// [`crate::nn::Layout::init_random`]) for `config`'s agent and networks, without any data or
/// training: a quick fixture for parity tests (trainer forward pass versus an exported blob).
/// Targets equal the online parameters, Adam moments are zero, the step is 0 and the dataset
/// metadata is `random-init`.
pub fn write_random_checkpoint_with_config(
    path: &Path,
    config: &Config,
    obs_dim: usize,
    action_dim: usize,
) -> Result<()> {
    config.validate()?;
    if obs_dim == 0 || action_dim == 0 {
        return Err(TrainerError::config(
            "obs_dim/action_dim",
            "> 0",
            format!("{obs_dim}/{action_dim}"),
        ));
    }
    config.goal_dim(obs_dim)?;
    let device = crate::train::default_device();
    let agent = Agent::new(config.clone(), obs_dim, action_dim);
    let mut state = TrainState::new(&agent, &device);
    state.params = agent
        .layout
        .init_random(&mut Rng::new(config.seed ^ 0x7A4D_0111), &device);
    state.target = agent.initial_targets(&state.params);
    if config.normalize_obs {
        // Scales and shifts away from the identity, so that a parity test sees the fold.
        let mut rng = Rng::new(config.seed ^ 0x0B5_4012);
        state.obs_norm = Some(ObsNorm {
            mean: (0..obs_dim).map(|_| rng.symmetric(2.0)).collect(),
            std: (0..obs_dim).map(|_| 1.25 + rng.symmetric(0.75)).collect(),
        });
    }
    save(path, &agent, &state, "random-init", &trainer_revision())
}

/// [`write_random_checkpoint_with_config`] with the agent's default config (subgoal 10, latent
/// 64), every value and actor MLP of hidden widths `hidden`, and `seed`. Returns the config used.
pub fn write_random_checkpoint(
    path: &Path,
    agent: AgentKind,
    obs_dim: usize,
    action_dim: usize,
    hidden: &[usize],
    seed: u64,
) -> Result<Config> {
    let mut config = Config::defaults(agent);
    config.value_hidden = hidden.to_vec();
    config.actor_hidden = hidden.to_vec();
    config.seed = seed;
    write_random_checkpoint_with_config(path, &config, obs_dim, action_dim)?;
    Ok(config)
}

/// A checkpoint read into host memory.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// `__metadata__`.
    pub metadata: HashMap<String, String>,
    /// F32 tensors: shape and values.
    pub f32s: HashMap<String, (Vec<usize>, Vec<f32>)>,
    /// U64 tensors.
    pub u64s: HashMap<String, Vec<u64>>,
}

impl Checkpoint {
    /// Reads and parses a safetensors file.
    pub fn read(path: &Path) -> Result<Checkpoint> {
        let bytes = std::fs::read(path).map_err(|e| TrainerError::io(path, e))?;
        let err = |m: String| TrainerError::Checkpoint {
            path: path.to_path_buf(),
            message: m,
        };
        let (_, header) =
            SafeTensors::read_metadata(&bytes).map_err(|e| err(format!("header: {e}")))?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| err(format!("tensors: {e}")))?;
        let mut f32s = HashMap::new();
        let mut u64s = HashMap::new();
        for (name, view) in st.tensors() {
            let data = view.data();
            match view.dtype() {
                Dtype::F32 => {
                    let v = data
                        .chunks_exact(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                        .collect();
                    f32s.insert(name, (view.shape().to_vec(), v));
                }
                Dtype::U64 => {
                    let v = data
                        .chunks_exact(8)
                        .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
                        .collect();
                    u64s.insert(name, v);
                }
                other => {
                    return Err(err(format!(
                        "tensor `{name}`: expected F32 or U64, found {other:?}"
                    )));
                }
            }
        }
        Ok(Checkpoint {
            metadata: header.metadata().clone().unwrap_or_default(),
            f32s,
            u64s,
        })
    }

    /// The effective config stored under [`meta::CONFIG`].
    pub fn config(&self, path: &Path) -> Result<Config> {
        let json = self
            .metadata
            .get(meta::CONFIG)
            .ok_or_else(|| TrainerError::Checkpoint {
                path: path.to_path_buf(),
                message: format!("metadata key `{}` missing", meta::CONFIG),
            })?;
        serde_json::from_str(json).map_err(|e| TrainerError::Checkpoint {
            path: path.to_path_buf(),
            message: format!("metadata `{}`: {e}", meta::CONFIG),
        })
    }

    /// A metadata value parsed as usize.
    pub fn meta_usize(&self, path: &Path, key: &str) -> Result<usize> {
        self.metadata
            .get(key)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| TrainerError::Checkpoint {
                path: path.to_path_buf(),
                message: format!(
                    "metadata key `{key}`: expected an integer, found {:?}",
                    self.metadata.get(key)
                ),
            })
    }

    fn tensor(
        &self,
        path: &Path,
        name: &str,
        shape: [usize; 2],
        device: &Device,
    ) -> Result<Tensor<2>> {
        let (s, v) = self
            .f32s
            .get(name)
            .ok_or_else(|| TrainerError::Checkpoint {
                path: path.to_path_buf(),
                message: format!("tensor `{name}` missing"),
            })?;
        let expected = disk_shape(shape, name.ends_with(".weight"));
        if *s != expected {
            return Err(TrainerError::Checkpoint {
                path: path.to_path_buf(),
                message: format!("tensor `{name}`: expected shape {expected:?}, found {s:?}"),
            });
        }
        Ok(tensor2(v.clone(), shape, device))
    }

    /// Online parameters only (what inference needs).
    pub fn params(&self, path: &Path, agent: &Agent, device: &Device) -> Result<Vec<Tensor<2>>> {
        agent
            .layout
            .names()
            .iter()
            .map(|(n, s)| self.tensor(path, n, *s, device))
            .collect()
    }

    /// The observation standardisation, present exactly when the config asks for it.
    pub fn obs_norm(&self, path: &Path, agent: &Agent) -> Result<Option<ObsNorm>> {
        let err = |message: String| TrainerError::Checkpoint {
            path: path.to_path_buf(),
            message,
        };
        let d = agent.obs_dim;
        let read = |name: &str| -> Result<Option<Vec<f32>>> {
            match self.f32s.get(name) {
                None => Ok(None),
                Some((s, v)) if *s == [d] => Ok(Some(v.clone())),
                Some((s, _)) => Err(err(format!(
                    "tensor `{name}`: expected shape [{d}], found {s:?}"
                ))),
            }
        };
        let (mean, std) = (read(obs_norm::MEAN)?, read(obs_norm::STD)?);
        match (agent.config.normalize_obs, mean, std) {
            (true, Some(mean), Some(std)) => {
                if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
                    return Err(err(format!(
                        "tensor `{}`: expected positive finite scales, found {} at {i}",
                        obs_norm::STD,
                        std[i]
                    )));
                }
                Ok(Some(ObsNorm { mean, std }))
            }
            (false, None, None) => Ok(None),
            (want, mean, std) => Err(err(format!(
                "config normalize_obs = {want}, but the checkpoint has {} and {}",
                if mean.is_some() {
                    "obs_norm.mean"
                } else {
                    "no obs_norm.mean"
                },
                if std.is_some() {
                    "obs_norm.std"
                } else {
                    "no obs_norm.std"
                },
            ))),
        }
    }

    /// The full training state.
    pub fn train_state(&self, path: &Path, agent: &Agent, device: &Device) -> Result<TrainState> {
        let names = agent.layout.names();
        let params = self.params(path, agent, device)?;
        let mut m = Vec::new();
        let mut v = Vec::new();
        for (n, s) in &names {
            m.push(self.tensor(path, &moment_name("m", n), *s, device)?);
            v.push(self.tensor(path, &moment_name("v", n), *s, device)?);
        }
        let target = agent
            .target_layout
            .target_names()
            .iter()
            .zip(agent.target_layout.names())
            .map(|(n, (_, s))| self.tensor(path, n, s, device))
            .collect::<Result<Vec<_>>>()?;
        let missing = |n: &str| TrainerError::Checkpoint {
            path: path.to_path_buf(),
            message: format!("training-state tensor `{n}` missing (not a training checkpoint?)"),
        };
        let step = *self
            .u64s
            .get(STEP)
            .and_then(|s| s.first())
            .ok_or_else(|| missing(STEP))?;
        let rng = self
            .u64s
            .get(RNG)
            .filter(|r| r.len() == 4)
            .ok_or_else(|| missing(RNG))?;
        let ema = self.f32s.get(EMA_V).ok_or_else(|| missing(EMA_V))?;
        Ok(TrainState {
            params,
            target,
            adam: Adam {
                lr: agent.config.lr,
                m,
                v,
                count: step,
            },
            ema_v: Tensor::from_floats([ema.1[0]], device),
            rng: Rng::from_state([rng[0], rng[1], rng[2], rng[3]]),
            step,
            obs_norm: self.obs_norm(path, agent)?,
        })
    }
}
