//! Blobs with random weights from a fixed seed, for tests, benches and harness smoke runs.

extern crate std;
use std::vec::Vec;

use crate::blob::write::{BlobWriter, LayerF32, WriteError};
use crate::blob::{Activation, DType, Header, Provenance};
use crate::names::Net;

/// SplitMix64: tiny, seedable, good enough for test weights.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
}

/// The shape of a random model.
#[derive(Clone, Debug)]
pub struct RandomArch {
    /// Environment id written into the header.
    pub env_id: &'static str,
    /// Observation dimension (= goal dimension).
    pub obs_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Subgoal dimension.
    pub subgoal_dim: usize,
    /// LAN latent dimension.
    pub latent_dim: usize,
    /// Hidden widths of every network.
    pub hidden: Vec<usize>,
    /// Include `rep`, `value_state`, `value_goal`.
    pub value: bool,
    /// A flat `actor` instead of `high_actor` + `low_actor`.
    pub flat: bool,
    /// How the weight matrices are stored.
    pub dtype: DType,
}

impl RandomArch {
    /// The paper-sized antmaze policy: obs 29, action 8, subgoal 10, 3 x 512.
    pub fn antmaze() -> Self {
        RandomArch {
            env_id: "antmaze-medium-navigate-v0",
            obs_dim: 29,
            action_dim: 8,
            subgoal_dim: 10,
            latent_dim: 64,
            hidden: std::vec![512, 512, 512],
            value: true,
            flat: false,
            dtype: DType::F32,
        }
    }

    /// The paper-sized humanoidmaze policy: obs 69, action 21.
    pub fn humanoid() -> Self {
        RandomArch {
            env_id: "humanoidmaze-medium-navigate-v0",
            obs_dim: 69,
            action_dim: 21,
            ..Self::antmaze()
        }
    }

    /// A small pointmaze policy (obs 2, action 2, 2 x 64) for quick tests.
    pub fn pointmaze_small() -> Self {
        RandomArch {
            env_id: "pointmaze-medium-navigate-v0",
            obs_dim: 2,
            action_dim: 2,
            subgoal_dim: 10,
            latent_dim: 16,
            hidden: std::vec![64, 64],
            ..Self::antmaze()
        }
    }

    /// A blob with Glorot-uniform weights, small random biases and LayerNorm parameters.
    pub fn blob(&self, seed: u64) -> Result<Vec<u8>, WriteError> {
        let mut rng = SplitMix64(seed);
        let header = Header {
            env_id: self
                .env_id
                .try_into()
                .map_err(|_| WriteError::Capacity("env_id"))?,
            obs_dim: self.obs_dim as u16,
            goal_dim: self.obs_dim as u16,
            action_dim: self.action_dim as u16,
            subgoal_dim: if self.flat && !self.value {
                0
            } else {
                self.subgoal_dim as u16
            },
            latent_dim: if self.value {
                self.latent_dim as u16
            } else {
                0
            },
            subgoal_steps: 25,
            discount: 0.999,
            activation: Activation::GeluTanh,
            action_low: (0..self.action_dim).map(|_| -1.0).collect(),
            action_high: (0..self.action_dim).map(|_| 1.0).collect(),
            provenance: Provenance {
                agent: "random".try_into().unwrap_or_default(),
                dataset: "none".try_into().unwrap_or_default(),
                train_steps: 0,
                trainer_revision: "random".try_into().unwrap_or_default(),
            },
            nets: heapless::Vec::new(),
        };
        let mut w = BlobWriter::new(header).with_dtype(self.dtype);
        for (net, input, output, ln) in self.nets() {
            let params = random_mlp(&mut rng, input, &self.hidden, output, ln);
            w.add_net(net, input, &layer_views(&params))?;
        }
        w.finish()
    }

    /// `(network, input width, output width, LayerNorm on its hidden layers)` of every network
    /// the blob holds, in the order it writes them (and draws their weights).
    pub fn nets(&self) -> Vec<(Net, usize, usize, bool)> {
        let (o, a, s, l) = (
            self.obs_dim,
            self.action_dim,
            self.subgoal_dim,
            self.latent_dim,
        );
        let mut nets = std::vec![];
        if self.flat {
            nets.push((Net::Actor, 2 * o, a, false));
        } else {
            nets.push((Net::HighActor, 2 * o, s, false));
            nets.push((Net::LowActor, o + s, a, false));
        }
        if self.value {
            nets.push((Net::Rep, o, s, true));
            nets.push((Net::ValueState, o, l, true));
            nets.push((Net::ValueGoal, s, l, true));
        }
        nets
    }
}

/// The layers as the [`BlobWriter`] takes them (borrowed, no copy).
pub fn layer_views(layers: &[RandomLayer]) -> Vec<LayerF32<'_>> {
    layers
        .iter()
        .map(|p| LayerF32 {
            weight: &p.0,
            bias: &p.1,
            layer_norm: p.2.as_ref().map(|(g, b)| (g.as_slice(), b.as_slice())),
        })
        .collect()
}

/// `(weight [out][in], bias, layer norm)` per layer.
pub type RandomLayer = (Vec<f32>, Vec<f32>, Option<(Vec<f32>, Vec<f32>)>);

/// Random MLP parameters: hidden layers with LayerNorm when `ln`, linear output.
pub fn random_mlp(
    rng: &mut SplitMix64,
    input: usize,
    hidden: &[usize],
    output: usize,
    ln: bool,
) -> Vec<RandomLayer> {
    let mut dims = std::vec![input];
    dims.extend_from_slice(hidden);
    dims.push(output);
    let mut layers = Vec::new();
    for i in 0..dims.len() - 1 {
        let (fan_in, fan_out) = (dims[i], dims[i + 1]);
        let limit = libm::sqrtf(6.0 / (fan_in + fan_out) as f32);
        let weight = (0..fan_in * fan_out)
            .map(|_| rng.uniform(-limit, limit))
            .collect();
        let bias = (0..fan_out).map(|_| rng.uniform(-0.1, 0.1)).collect();
        let hidden_layer = i + 2 < dims.len();
        let norm = (ln && hidden_layer).then(|| {
            (
                (0..fan_out).map(|_| rng.uniform(0.8, 1.2)).collect(),
                (0..fan_out).map(|_| rng.uniform(-0.1, 0.1)).collect(),
            )
        });
        layers.push((weight, bias, norm));
    }
    layers
}
