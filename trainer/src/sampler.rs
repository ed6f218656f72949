//! Goal samplers and batch index sampling (docs/ogbench.md 4.2, docs/lavl.md 5).
//!
//! Everything here works on row indices; [`gather_obs`] and [`gather_actions`] turn them into
//! row-major buffers (see [`crate::agent::DeviceBatch::upload`]).

use crate::data::Dataset;
use crate::rng::Rng;

pub use lavl_train_config::GoalMix;

/// Samples goal rows for a dataset.
#[derive(Clone, Copy, Debug)]
pub struct GoalSampler<'a> {
    /// The dataset.
    pub data: &'a Dataset,
    /// Discount, for the geometric future goal.
    pub discount: f64,
}

impl<'a> GoalSampler<'a> {
    /// A uniformly random valid row.
    pub fn random(&self, rng: &mut Rng) -> usize {
        self.data.valid_rows[rng.below(self.data.valid_rows.len())] as usize
    }

    /// A uniform batch index (valid row).
    pub fn batch_index(&self, rng: &mut Rng) -> usize {
        self.random(rng)
    }

    /// Geometric future goal: `min(idx + Geom(1 - discount), F(idx))`.
    pub fn geometric_future(&self, idx: usize, rng: &mut Rng) -> usize {
        let last = self.data.final_valid_row[idx] as usize;
        let offset = rng.geometric(1.0 - self.discount);
        idx.saturating_add(offset).min(last)
    }

    /// Uniform future goal on `[min(idx + 1, F), F]`, rounded as OGBench does.
    pub fn uniform_future(&self, idx: usize, rng: &mut Rng) -> usize {
        let last = self.data.final_valid_row[idx] as f64;
        let lo = (idx as f64 + 1.0).min(last);
        let u = rng.uniform();
        (lo * u + last * (1.0 - u)).round_ties_even() as usize
    }

    /// A future goal of the kind the mixture asks for.
    pub fn future(&self, idx: usize, geom: bool, rng: &mut Rng) -> usize {
        if geom {
            self.geometric_future(idx, rng)
        } else {
            self.uniform_future(idx, rng)
        }
    }

    /// A goal from the mixture, with OGBench's decision order: the future-vs-random choice is made
    /// with probability `p_traj / (1 - p_cur)`, then the current state overrides with `p_cur`.
    pub fn mixture(&self, idx: usize, mix: &GoalMix, rng: &mut Rng) -> usize {
        let random = self.random(rng);
        let future = self.future(idx, mix.geom, rng);
        if mix.p_cur >= 1.0 {
            return idx;
        }
        let goal = if rng.uniform() < mix.p_traj / (1.0 - mix.p_cur) {
            future
        } else {
            random
        };
        if rng.uniform() < mix.p_cur { idx } else { goal }
    }
}

/// Row indices of one training batch, plus the value rewards and masks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BatchIndices {
    /// `s_t` rows.
    pub obs: Vec<usize>,
    /// `s_{t+1}` rows (`obs + 1`).
    pub next_obs: Vec<usize>,
    /// Value goals (value mixture).
    pub value_goals: Vec<usize>,
    /// `success - 1` (or `success` without `gc_negative`).
    pub rewards: Vec<f32>,
    /// `1 - success`.
    pub masks: Vec<f32>,
    /// Flat-actor goals (GCIVL).
    pub actor_goals: Vec<usize>,
    /// Low-actor goals `min(idx + k, F)`.
    pub low_goals: Vec<usize>,
    /// High-actor goals.
    pub high_goals: Vec<usize>,
    /// High-actor targets `min(idx + k, goal)` (or `min(idx + k, F)` for random goals).
    pub high_targets: Vec<usize>,
    /// An extra uniformly random goal per row (LAVL's continuity term).
    pub random_goals: Vec<usize>,
}

/// What a batch must contain.
#[derive(Clone, Copy, Debug)]
pub struct BatchSpec {
    /// Batch size.
    pub batch_size: usize,
    /// Value goal mixture.
    pub value_mix: GoalMix,
    /// Actor goal mixture (`p_cur` ignored by the hierarchical sampler, as in OGBench).
    pub actor_mix: GoalMix,
    /// Discount.
    pub discount: f64,
    /// Subgoal steps k (hierarchical agents).
    pub subgoal_steps: usize,
    /// Rewards `success - 1` instead of `success`.
    pub gc_negative: bool,
    /// Sample the hierarchical (low/high) actor goals.
    pub hierarchical: bool,
    /// Sample LAVL's extra random goals.
    pub random_goals: bool,
}

impl BatchIndices {
    /// Samples one batch.
    pub fn sample(data: &Dataset, spec: &BatchSpec, rng: &mut Rng) -> BatchIndices {
        let sampler = GoalSampler {
            data,
            discount: spec.discount,
        };
        let n = spec.batch_size;
        let mut b = BatchIndices::default();
        for _ in 0..n {
            let idx = sampler.batch_index(rng);
            b.obs.push(idx);
            b.next_obs.push(idx + 1);
            let g = sampler.mixture(idx, &spec.value_mix, rng);
            b.value_goals.push(g);
            let success = if g == idx { 1.0 } else { 0.0 };
            b.rewards.push(if spec.gc_negative {
                success - 1.0
            } else {
                success
            });
            b.masks.push(1.0 - success);
            let last = data.final_valid_row[idx] as usize;
            if spec.hierarchical {
                b.low_goals.push((idx + spec.subgoal_steps).min(last));
                let traj_goal = sampler.future(idx, spec.actor_mix.geom, rng);
                let random_goal = sampler.random(rng);
                if rng.uniform() < spec.actor_mix.p_rand {
                    b.high_goals.push(random_goal);
                    b.high_targets.push((idx + spec.subgoal_steps).min(last));
                } else {
                    b.high_goals.push(traj_goal);
                    b.high_targets
                        .push((idx + spec.subgoal_steps).min(traj_goal));
                }
            } else {
                b.actor_goals
                    .push(sampler.mixture(idx, &spec.actor_mix, rng));
            }
            if spec.random_goals {
                b.random_goals.push(sampler.random(rng));
            }
        }
        b
    }
}

/// Gathers the first `dim` coordinates of the observation rows `rows` into one row-major buffer.
pub fn gather_obs(data: &Dataset, rows: &[usize], dim: usize, out: &mut Vec<f32>) {
    out.clear();
    out.reserve(rows.len() * dim);
    for &r in rows {
        out.extend_from_slice(&data.obs(r)[..dim]);
    }
}

/// Gathers the action rows of `rows`.
pub fn gather_actions(data: &Dataset, rows: &[usize], out: &mut Vec<f32>) {
    out.clear();
    out.reserve(rows.len() * data.action_dim);
    for &r in rows {
        out.extend_from_slice(data.action(r));
    }
}
