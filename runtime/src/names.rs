//! Checkpoint tensor names and metadata keys (see `FORMAT.md`, section 1).
//!
//! The trainer writes exactly these names and the exporter reads exactly these names.

use core::fmt;

/// Version of the checkpoint naming convention, stored under [`meta::CHECKPOINT`].
pub const CHECKPOINT_VERSION: &str = "1";

/// Prefix of training-only tensors (EMA targets) that the exporter ignores.
pub const TARGET_PREFIX: &str = "target.";
/// Prefix of other training-only tensors (optimizer state, baseline values) that the exporter ignores.
pub const TRAIN_PREFIX: &str = "train.";

/// The networks a checkpoint (and a blob) can hold.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub enum Net {
    /// `concat(obs, goal) -> subgoal mean`.
    HighActor,
    /// `concat(obs, subgoal) -> action mean`.
    LowActor,
    /// Flat policy `concat(obs, goal) -> action mean` (GCIVL).
    Actor,
    /// Goal representation phi: `goal -> subgoal_dim`, length-normalised.
    Rep,
    /// LAN state encoder phi_S: `obs -> latent_dim`.
    ValueState,
    /// LAN goal encoder phi_G: `phi(goal) -> latent_dim`.
    ValueGoal,
}

impl Net {
    /// Every network, in blob order.
    pub const ALL: [Net; 6] = [
        Net::HighActor,
        Net::LowActor,
        Net::Actor,
        Net::Rep,
        Net::ValueState,
        Net::ValueGoal,
    ];

    /// The tensor-name prefix of this network.
    pub const fn prefix(self) -> &'static str {
        match self {
            Net::HighActor => "high_actor",
            Net::LowActor => "low_actor",
            Net::Actor => "actor",
            Net::Rep => "rep",
            Net::ValueState => "value_state",
            Net::ValueGoal => "value_goal",
        }
    }

    /// Parses a prefix written by [`Net::prefix`].
    pub fn from_prefix(s: &str) -> Option<Net> {
        Net::ALL.into_iter().find(|n| n.prefix() == s)
    }
}

impl fmt::Display for Net {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.prefix())
    }
}

/// The parameter kinds of one dense layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Param {
    /// `[in, out]` kernel.
    Weight,
    /// `[out]` bias.
    Bias,
    /// `[out]` LayerNorm scale.
    LnGamma,
    /// `[out]` LayerNorm shift.
    LnBeta,
    /// `[out]` per-row scales of an `I8` weight. Blob only: never a checkpoint name, so it is
    /// not in [`Param::ALL`] and [`TensorName::parse`] refuses it.
    WeightScale,
}

impl Param {
    /// Every checkpoint parameter kind, in name order.
    pub const ALL: [Param; 4] = [Param::Weight, Param::Bias, Param::LnGamma, Param::LnBeta];

    /// The name suffix after `{net}.layers.{i}.`.
    pub const fn suffix(self) -> &'static str {
        match self {
            Param::Weight => "weight",
            Param::Bias => "bias",
            Param::LnGamma => "ln.gamma",
            Param::LnBeta => "ln.beta",
            Param::WeightScale => "weight_scale",
        }
    }
}

impl fmt::Display for Param {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.suffix())
    }
}

/// A parsed tensor name `{net}.layers.{layer}.{param}`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TensorName {
    /// The network.
    pub net: Net,
    /// Dense layer index, from 0.
    pub layer: usize,
    /// Which parameter of the layer.
    pub param: Param,
}

impl TensorName {
    /// Parses a checkpoint tensor name; `None` when it does not follow the convention.
    pub fn parse(name: &str) -> Option<TensorName> {
        let (net, rest) = name.split_once(".layers.")?;
        let net = Net::from_prefix(net)?;
        let (layer, suffix) = rest.split_once('.')?;
        if layer.is_empty() || !layer.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        if layer.len() > 1 && layer.starts_with('0') {
            return None;
        }
        let layer = layer.parse().ok()?;
        let param = Param::ALL.into_iter().find(|p| p.suffix() == suffix)?;
        Some(TensorName { net, layer, param })
    }
}

impl fmt::Display for TensorName {
    /// Writes the canonical name, e.g. `rep.layers.2.ln.gamma`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.layers.{}.{}",
            self.net.prefix(),
            self.layer,
            self.param.suffix()
        )
    }
}

/// The optional observation standardisation of a checkpoint (FORMAT.md section 1): its networks
/// read each observation coordinate `j` as `(x[j] - mean[j]) / std[j]`, and each goal
/// coordinate `j` the same way (goals are an observation's first `goal_dim` coordinates). The
/// exporter folds both into the first layer of every network that reads observations or goals,
/// so a blob never holds them.
pub mod obs_norm {
    /// `[obs_dim]` F32 means.
    pub const MEAN: &str = "obs_norm.mean";
    /// `[obs_dim]` F32 scales, finite and positive.
    pub const STD: &str = "obs_norm.std";
}

/// The `goal_dim` of a maze model whose goals are xy positions: a goal observation's first two
/// coordinates (FORMAT.md section 1, `goal_dim`; OGBench's oracle goal representation).
pub const XY_GOAL_DIM: usize = 2;

/// Checkpoint metadata keys (safetensors `__metadata__`).
pub mod meta {
    /// Naming convention version ([`super::CHECKPOINT_VERSION`]).
    pub const CHECKPOINT: &str = "lavl.checkpoint";
    /// `lavl`, `hiql` or `gcivl`.
    pub const AGENT: &str = "agent";
    /// Environment id, e.g. `antmaze-medium-navigate-v0`.
    pub const ENV_ID: &str = "env_id";
    /// Observation dimension.
    pub const OBS_DIM: &str = "obs_dim";
    /// Goal dimension.
    pub const GOAL_DIM: &str = "goal_dim";
    /// Action dimension.
    pub const ACTION_DIM: &str = "action_dim";
    /// Subgoal (phi) dimension.
    pub const SUBGOAL_DIM: &str = "subgoal_dim";
    /// LAN latent dimension.
    pub const LATENT_DIM: &str = "latent_dim";
    /// Subgoal steps k.
    pub const SUBGOAL_STEPS: &str = "subgoal_steps";
    /// Discount gamma.
    pub const DISCOUNT: &str = "discount";
    /// Action lower bound(s): one number or a comma-separated list.
    pub const ACTION_LOW: &str = "action_low";
    /// Action upper bound(s).
    pub const ACTION_HIGH: &str = "action_high";

    /// Why an [`ACTION_LOW`] / [`ACTION_HIGH`] value does not parse.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum BoundsError {
        /// An item is not a number.
        NotANumber,
        /// Neither one number nor `dim` numbers (`found` items).
        Count {
            /// How many numbers the value holds.
            found: usize,
        },
    }

    /// Parses an action-bounds value: one number for every dimension, or a comma-separated
    /// list of exactly `dim` numbers (at most [`crate::blob::MAX_ACTION_DIM`]).
    pub fn parse_bounds(
        raw: &str,
        dim: usize,
    ) -> Result<heapless::Vec<f32, { crate::blob::MAX_ACTION_DIM }>, BoundsError> {
        let mut values = heapless::Vec::<f32, { crate::blob::MAX_ACTION_DIM }>::new();
        let mut found = 0;
        for item in raw.split(',') {
            let v: f32 = item.trim().parse().map_err(|_| BoundsError::NotANumber)?;
            found += 1;
            // Past capacity only the count matters (it is then wrong anyway).
            let _ = values.push(v);
        }
        if found == 1 && dim <= values.capacity() {
            let v = values[0];
            values.clear();
            for _ in 0..dim {
                let _ = values.push(v);
            }
            return Ok(values);
        }
        if found != dim || found > values.capacity() {
            return Err(BoundsError::Count { found });
        }
        Ok(values)
    }
    /// Hidden activation; only [`ACTIVATION_GELU_TANH`] in version 1.
    pub const ACTIVATION: &str = "activation";
    /// The one activation version 1 knows.
    pub const ACTIVATION_GELU_TANH: &str = "gelu_tanh";
    /// Dataset name (provenance).
    pub const DATASET: &str = "dataset";
    /// Gradient steps trained (provenance).
    pub const TRAIN_STEPS: &str = "train_steps";
    /// Trainer revision (provenance).
    pub const TRAINER_REVISION: &str = "trainer_revision";
    /// Effective training config as JSON.
    pub const CONFIG: &str = "config";
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::string::ToString;

    #[test]
    fn names_round_trip() {
        for net in Net::ALL {
            for param in Param::ALL {
                for layer in [0, 3, 12] {
                    let t = TensorName { net, layer, param };
                    assert_eq!(TensorName::parse(&t.to_string()), Some(t));
                }
            }
        }
    }

    #[test]
    fn rejects_malformed_names() {
        for bad in [
            "rep.layers..weight",
            "rep.layers.01.weight",
            "rep.layers.1.kernel",
            "reps.layers.1.weight",
            "target.rep.layers.0.weight",
            "rep.layers.x.bias",
        ] {
            assert_eq!(TensorName::parse(bad), None, "{bad}");
        }
    }
}

#[cfg(test)]
mod bounds_tests {
    extern crate std;
    use super::meta::{BoundsError, parse_bounds};

    #[test]
    fn bounds_are_one_number_or_one_per_dimension() {
        assert_eq!(
            parse_bounds("-1", 3).unwrap().as_slice(),
            &[-1.0, -1.0, -1.0]
        );
        assert_eq!(
            parse_bounds(" 0.5, -2 ", 2).unwrap().as_slice(),
            &[0.5, -2.0]
        );
        assert_eq!(
            parse_bounds("1,2,3", 2),
            Err(BoundsError::Count { found: 3 })
        );
        assert_eq!(parse_bounds("1,x", 2), Err(BoundsError::NotANumber));
        assert_eq!(parse_bounds("", 2), Err(BoundsError::NotANumber));
        let many = ["1"; 65].join(",");
        assert_eq!(
            parse_bounds(&many, 65),
            Err(BoundsError::Count { found: 65 })
        );
    }
}
