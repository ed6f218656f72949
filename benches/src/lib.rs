//! Latency measurement of `lavl-runtime`'s control step.
//!
//! The `latency` binary is the documented bench command; `benches/step.rs` is the criterion
//! bench. Both use [`Subject`] so that they time the same thing.

use anyhow::{Context, Result};
use lavl_runtime::blob::DType;
use lavl_runtime::random::{RandomArch, SplitMix64};
use lavl_runtime::{Kernels, Model, Policy};

/// The blob behind [`Subject::random`]: the paper-sized `name` policy, or with every hidden
/// layer `hidden` wide (how latency grows with the weights' size against the caches).
pub fn random_blob(name: &str, dtype: DType, hidden: Option<usize>) -> Result<Vec<u8>> {
    let arch = match name {
        "antmaze" => RandomArch::antmaze(),
        "humanoid" => RandomArch::humanoid(),
        other => anyhow::bail!("--random: expected antmaze or humanoid, found {other:?}"),
    };
    let hidden = match hidden {
        Some(w) => vec![w; arch.hidden.len()],
        None => arch.hidden.clone(),
    };
    RandomArch {
        dtype,
        hidden,
        ..arch
    }
    .blob(0x1a71)
    .context("building the random blob")
}

/// A model's weights in 4-byte aligned memory plus inputs to feed it.
pub struct Subject {
    storage: Vec<f32>,
    blob: Vec<u8>,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
}

impl Subject {
    /// A paper-sized random model (`antmaze` or `humanoid`; with every hidden layer `hidden`
    /// wide if given), weights from a fixed seed, weight matrices stored as `dtype` (the same
    /// weights for every dtype, before rounding).
    pub fn random(name: &str, dtype: DType, hidden: Option<usize>) -> Result<Subject> {
        Self::from_blob(random_blob(name, dtype, hidden)?)
    }

    /// A model from a blob file.
    pub fn from_file(path: &std::path::Path) -> Result<Subject> {
        let blob = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_blob(blob)
    }

    fn from_blob(blob: Vec<u8>) -> Result<Subject> {
        let n = Model::weights_len(&blob)?;
        let mut s = Subject {
            storage: vec![0.0; n],
            blob,
            obs_dim: 0,
            action_dim: 0,
        };
        let (obs_dim, action_dim) = {
            let model = s.model()?;
            (model.meta().obs_dim, model.meta().action_dim)
        };
        (s.obs_dim, s.action_dim) = (obs_dim, action_dim);
        Ok(s)
    }

    /// Loads (validates, copies) the model. Call once, outside the timed loop.
    pub fn model(&mut self) -> Result<Model<'_>> {
        Ok(Model::load_into(&self.blob, &mut self.storage)?)
    }

    /// [`Subject::model`] with the weight layouts of the kernel set `layouts` (its grouped
    /// matrices), or row-major throughout for `Kernels::Generic`.
    pub fn model_with_layouts(&mut self, layouts: Kernels) -> Result<Model<'_>> {
        Ok(Model::load_into_for(
            &self.blob,
            &mut self.storage,
            layouts,
        )?)
    }
}

/// `n` observation/goal pairs with entries uniform in [-2, 2] from a fixed seed.
pub fn inputs(dim: usize, n: usize) -> Vec<(Vec<f32>, Vec<f32>)> {
    let mut rng = SplitMix64(42);
    (0..n)
        .map(|_| {
            let o = (0..dim).map(|_| rng.uniform(-2.0, 2.0)).collect();
            let g = (0..dim).map(|_| rng.uniform(-2.0, 2.0)).collect();
            (o, g)
        })
        .collect()
}

/// Pins the calling thread to `cpu`.
pub fn pin_current(cpu: usize) -> Result<()> {
    let ids = core_affinity::get_core_ids().context("listing CPUs")?;
    let available: Vec<usize> = ids.iter().map(|c| c.id).collect();
    let id = ids
        .into_iter()
        .find(|c| c.id == cpu)
        .with_context(|| format!("--pin: expected one of CPUs {available:?}, found {cpu}"))?;
    if !core_affinity::set_for_current(id) {
        anyhow::bail!("--pin: could not pin to CPU {cpu}");
    }
    Ok(())
}

/// Runs one step (helper for the criterion bench).
pub fn step(policy: &mut Policy<'_, '_>, obs: &[f32], goal: &[f32], action: &mut [f32]) {
    policy.step(obs, goal, action).expect("finite inputs");
}

/// Median, tail percentiles and max of a set of durations in nanoseconds.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Summary {
    /// Steps timed.
    pub steps: usize,
    /// Median, microseconds.
    pub median_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Maximum.
    pub max_us: f64,
    /// Mean.
    pub mean_us: f64,
}

impl Summary {
    /// Summarises `ns` (sorted in place). Nearest-rank percentiles.
    pub fn of(ns: &mut [u64]) -> Summary {
        assert!(!ns.is_empty());
        ns.sort_unstable();
        let rank = |q: f64| ns[((q * ns.len() as f64).ceil() as usize).clamp(1, ns.len()) - 1];
        let us = |v: u64| v as f64 / 1000.0;
        Summary {
            steps: ns.len(),
            median_us: us(rank(0.5)),
            p99_us: us(rank(0.99)),
            p999_us: us(rank(0.999)),
            max_us: us(*ns.last().unwrap()),
            mean_us: ns.iter().sum::<u64>() as f64 / ns.len() as f64 / 1000.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let mut v: Vec<u64> = (1..=1000).map(|i| i * 1000).collect();
        v.reverse();
        let s = Summary::of(&mut v);
        assert_eq!(s.median_us, 500.0);
        assert_eq!(s.p99_us, 990.0);
        assert_eq!(s.p999_us, 999.0);
        assert_eq!(s.max_us, 1000.0);
        assert_eq!(s.mean_us, 500.5);
    }
}
