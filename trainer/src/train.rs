//! The training loop: one jitted-free burn step per batch, metrics JSONL, checkpoints, resume.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::{Device, Tensor};

use crate::agent::{Agent, DeviceBatch};
use crate::checkpoint::{self, Checkpoint, TrainState};
use crate::config::{Config, SubgoalSpace};
use crate::data::{Dataset, ObsNorm};
use crate::error::{Result, TrainerError};
use crate::nn::{clip_scale, global_norm, grads_of, scalar, with_grad};
use crate::rng::Rng;
use crate::sampler::BatchIndices;

/// File name of the latest checkpoint inside a run folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
/// File name of the metrics log inside a run folder.
pub const METRICS_FILE: &str = "metrics.jsonl";
/// File name of the effective config inside a run folder.
pub const CONFIG_FILE: &str = "config.json";

/// The CPU device the trainer uses by default (burn's `flex` backend).
pub fn default_device() -> Device {
    Device::flex()
}

/// Where training tensors live.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Backend {
    /// burn's `flex` CPU backend (the one this workspace builds by default).
    #[default]
    Flex,
    /// A GPU through `wgpu` (Vulkan, Metal, DX12 or GL, whichever the machine has), in builds
    /// with the `wgpu` feature. It builds offline from crates.io (burn's `cuda` and `cpu`
    /// backends download an LLVM bundle at build time).
    Wgpu,
}

impl Backend {
    /// `flex` or `wgpu`.
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Flex => "flex",
            Backend::Wgpu => "wgpu",
        }
    }

    /// The backend's default device, or an error naming the cargo feature a build lacks.
    pub fn device(self) -> Result<Device> {
        match self {
            Backend::Flex => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Backend::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "wgpu"))]
            Backend::Wgpu => Err(TrainerError::config(
                "backend",
                "flex (this build has no wgpu backend: rebuild with `--features wgpu`)",
                "wgpu",
            )),
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "flex" => Ok(Backend::Flex),
            "wgpu" => Ok(Backend::Wgpu),
            other => Err(format!("expected flex or wgpu, found {other:?}")),
        }
    }
}

/// Named scalar metrics of one step (plain tensors until read).
pub type StepMetrics = Vec<(&'static str, Tensor<1>)>;

/// An agent, its data and its evolving state.
pub struct Trainer {
    /// The agent.
    pub agent: Agent,
    /// Training data.
    pub data: Dataset,
    /// Validation data (`X-val.npz`), if any.
    pub val: Option<Dataset>,
    /// Device.
    pub device: Device,
    /// Parameters, targets, optimizer, RNG, step.
    pub state: TrainState,
}

impl Trainer {
    /// A fresh trainer.
    pub fn new(
        config: Config,
        data: Dataset,
        val: Option<Dataset>,
        device: Device,
    ) -> Result<Trainer> {
        config.validate()?;
        config.goal_dim(data.obs_dim)?;
        let agent = Agent::new(config, data.obs_dim, data.action_dim);
        let mut state = TrainState::new(&agent, &device);
        // The statistics of the training set, kept in the checkpoint for resumption and export.
        state.obs_norm = agent
            .config
            .normalize_obs
            .then(|| ObsNorm::of(&data, agent.config.subgoals == SubgoalSpace::XyDirection));
        Ok(Trainer::with_state(agent, data, val, device, state))
    }

    /// Restores a trainer from a checkpoint. `config` replaces the stored config when given (it
    /// must describe the same networks); otherwise the stored one is used.
    pub fn from_checkpoint(
        path: &Path,
        config: Option<Config>,
        data: Dataset,
        val: Option<Dataset>,
        device: Device,
    ) -> Result<Trainer> {
        let ck = Checkpoint::read(path)?;
        let stored = ck.config(path)?;
        let config = config.unwrap_or(stored);
        config.validate()?;
        let obs_dim = ck.meta_usize(path, lavl_runtime::names::meta::OBS_DIM)?;
        let action_dim = ck.meta_usize(path, lavl_runtime::names::meta::ACTION_DIM)?;
        if obs_dim != data.obs_dim || action_dim != data.action_dim {
            return Err(TrainerError::Checkpoint {
                path: path.to_path_buf(),
                message: format!(
                    "dims (obs {obs_dim}, action {action_dim}) differ from the dataset's (obs {}, action {})",
                    data.obs_dim, data.action_dim
                ),
            });
        }
        config.goal_dim(obs_dim)?;
        let agent = Agent::new(config, obs_dim, action_dim);
        let state = ck.train_state(path, &agent, &device)?;
        Ok(Trainer::with_state(agent, data, val, device, state))
    }

    fn with_state(
        agent: Agent,
        data: Dataset,
        val: Option<Dataset>,
        device: Device,
        state: TrainState,
    ) -> Trainer {
        Trainer {
            agent,
            data,
            val,
            device,
            state,
        }
    }

    /// One gradient step; returns its metrics (not yet read back).
    pub fn step(&mut self) -> StepMetrics {
        let spec = self.agent.batch_spec(self.agent.config.batch_size);
        let idx = BatchIndices::sample(&self.data, &spec, &mut self.state.rng);
        let batch = DeviceBatch::upload(
            &self.data,
            &idx,
            self.agent.goal_dim,
            self.state.obs_norm.as_ref(),
            &self.device,
        );
        let st = &mut self.state;
        let leaves = with_grad(&st.params);
        let out = self
            .agent
            .loss(&leaves, &st.params, &st.target, &st.ema_v, &batch);
        let grads = out.total.backward();
        let g = grads_of(&leaves, &grads);
        drop(leaves);
        let norm = global_norm(&g);
        let scale = self
            .agent
            .config
            .grad_clip
            .map(|max| clip_scale(&norm, max));
        let new_params = st.adam.step(&st.params, g, scale.as_ref());
        // Polyak from the pre-update online parameters (OGBench's one-step lag).
        self.agent.update_targets(&mut st.target, &st.params);
        let tau = self.agent.config.tau;
        st.ema_v = st.ema_v.clone().mul_scalar(1.0 - tau) + out.v_mean.mul_scalar(tau);
        st.params = new_params;
        st.step += 1;
        let mut metrics = out.metrics;
        metrics.push(("grad_norm", norm));
        metrics
    }

    /// Losses on one validation batch (fixed seed per step, so it does not disturb training).
    pub fn validation(&self) -> Option<StepMetrics> {
        let val = self.val.as_ref()?;
        let size = self.agent.config.val_batch_size;
        if size == 0 {
            return None;
        }
        let mut rng = Rng::new(self.agent.config.seed ^ 0x5A17_D00D ^ self.state.step);
        let spec = self.agent.batch_spec(size);
        let idx = BatchIndices::sample(val, &spec, &mut rng);
        let batch = DeviceBatch::upload(
            val,
            &idx,
            self.agent.goal_dim,
            self.state.obs_norm.as_ref(),
            &self.device,
        );
        let st = &self.state;
        let out = self
            .agent
            .loss(&st.params, &st.params, &st.target, &st.ema_v, &batch);
        Some(out.metrics)
    }

    /// Trains to `config.steps` (or until `stop_at`, to simulate an interruption), logging to
    /// and checkpointing into `out_dir`.
    pub fn run(&mut self, out_dir: &Path, progress: bool, stop_at: Option<u64>) -> Result<()> {
        std::fs::create_dir_all(out_dir).map_err(|e| TrainerError::io(out_dir, e))?;
        let config_json =
            serde_json::to_string_pretty(&self.agent.config).expect("config serialises");
        checkpoint::write_atomic(&out_dir.join(CONFIG_FILE), config_json.as_bytes())?;
        let metrics_path = out_dir.join(METRICS_FILE);
        truncate_metrics_after(&metrics_path, self.state.step)?;
        let mut metrics_file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&metrics_path)
            .map_err(|e| TrainerError::io(&metrics_path, e))?;
        let revision = checkpoint::trainer_revision();
        let ck_path = out_dir.join(CHECKPOINT_FILE);
        let total = self.agent.config.steps;
        let end = stop_at.map_or(total, |s| s.min(total));
        let bar = if progress {
            let bar = indicatif::ProgressBar::new(total);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{wide_bar}] {pos}/{len} {per_sec} eta {eta} {msg}",
                )
                .expect("valid template"),
            );
            bar.set_position(self.state.step);
            bar.reset_eta();
            bar
        } else {
            indicatif::ProgressBar::hidden()
        };
        let started = Instant::now();
        let mut window_start = (Instant::now(), self.state.step);
        while self.state.step < end {
            let metrics = self.step();
            let step = self.state.step;
            bar.set_position(step);
            let c = &self.agent.config;
            if step.is_multiple_of(c.log_interval) || step == end {
                let elapsed = window_start.0.elapsed().as_secs_f64();
                let rate = (step - window_start.1) as f64 / elapsed.max(1e-9);
                window_start = (Instant::now(), step);
                let mut line = serde_json::Map::new();
                line.insert("step".into(), step.into());
                line.insert("time_s".into(), started.elapsed().as_secs_f64().into());
                line.insert("steps_per_s".into(), rate.into());
                let mut msg = String::new();
                for (name, t) in metrics {
                    let v = scalar(t);
                    if name == "total_loss" || name == "value/loss" {
                        msg.push_str(&format!("{name} {v:.4} "));
                    }
                    line.insert(name.into(), json_f32(v));
                }
                if let Some(val) = self.validation() {
                    for (name, t) in val {
                        line.insert(format!("val/{name}"), json_f32(scalar(t)));
                    }
                }
                bar.set_message(msg);
                writeln!(metrics_file, "{}", serde_json::Value::Object(line))
                    .map_err(|e| TrainerError::io(&metrics_path, e))?;
                metrics_file
                    .flush()
                    .map_err(|e| TrainerError::io(&metrics_path, e))?;
            }
            if step.is_multiple_of(c.checkpoint_interval) || step == end {
                checkpoint::save(
                    &ck_path,
                    &self.agent,
                    &self.state,
                    &self.data.source,
                    &revision,
                )?;
            }
        }
        bar.finish();
        Ok(())
    }
}

fn json_f32(v: f32) -> serde_json::Value {
    serde_json::Number::from_f64(v as f64)
        .map(serde_json::Value::Number)
        .unwrap_or_else(|| serde_json::Value::String(v.to_string()))
}

/// Drops metric lines past `step` (written by a run that died after its last checkpoint).
fn truncate_metrics_after(path: &Path, step: u64) -> Result<()> {
    let Ok(f) = File::open(path) else {
        return Ok(());
    };
    let keep: Vec<String> = BufReader::new(f)
        .lines()
        .map_while(std::result::Result::ok)
        .filter(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .and_then(|v| v.get("step").and_then(serde_json::Value::as_u64))
                .is_some_and(|s| s <= step)
        })
        .collect();
    let mut text = keep.join("\n");
    if !text.is_empty() {
        text.push('\n');
    }
    checkpoint::write_atomic(path, text.as_bytes())
}

/// The run folder's checkpoint path.
pub fn checkpoint_path(out_dir: &Path) -> PathBuf {
    out_dir.join(CHECKPOINT_FILE)
}
