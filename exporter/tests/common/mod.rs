//! Test checkpoints built tensor by tensor, and an independent f64 forward pass over them.
#![allow(dead_code)]

use std::collections::{BTreeMap, HashMap};

use lavl_runtime::names::{Net, Param, TensorName, meta};
use lavl_runtime::random::SplitMix64;
use safetensors::{Dtype, tensor::TensorView};

/// Dims and widths of a test policy.
#[derive(Clone, Debug)]
pub struct Arch {
    pub obs: usize,
    pub goal: usize,
    pub action: usize,
    pub subgoal: usize,
    pub latent: usize,
    pub hidden: Vec<usize>,
    pub flat: bool,
}

impl Arch {
    /// antmaze dims, narrower hidden layers (keeps the test quick) of unequal widths.
    pub fn antmaze_like() -> Self {
        Arch {
            obs: 29,
            goal: 29,
            action: 8,
            subgoal: 10,
            latent: 16,
            hidden: vec![96, 64, 80],
            flat: false,
        }
    }

    /// (net, input, output, layer_norm on hidden layers)
    pub fn nets(&self) -> Vec<(Net, usize, usize, bool)> {
        let mut v = if self.flat {
            vec![(Net::Actor, self.obs + self.goal, self.action, false)]
        } else {
            vec![
                (Net::HighActor, self.obs + self.goal, self.subgoal, false),
                (Net::LowActor, self.obs + self.subgoal, self.action, false),
            ]
        };
        v.extend([
            (Net::Rep, self.goal, self.subgoal, true),
            (Net::ValueState, self.obs, self.latent, true),
            (Net::ValueGoal, self.subgoal, self.latent, true),
        ]);
        v
    }
}

/// One tensor: shape and f32 values (or raw bytes of another dtype).
#[derive(Clone, Debug)]
pub struct T {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

impl T {
    pub fn f32(shape: Vec<usize>, values: &[f32]) -> T {
        T {
            dtype: Dtype::F32,
            shape,
            bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    pub fn values(&self) -> Vec<f32> {
        self.bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }
}

/// A checkpoint under construction.
#[derive(Clone, Debug)]
pub struct Ckpt {
    pub arch: Arch,
    pub tensors: BTreeMap<String, T>,
    pub meta: HashMap<String, String>,
    /// The reference rounds each layer's input to 16-bit codes first, as the runtime's int8
    /// layers do (FORMAT.md, "I8").
    pub quantise_inputs: bool,
}

/// FORMAT.md's int8 layer input, in f64: codes of at most `min(32767, (2^31 - 1) / (128 n))`,
/// one scale `max |x| / code_max`, each element rounded to the nearest code.
fn quantised_input(x: &[f64]) -> Vec<f64> {
    let n = x.len().max(1);
    let code_max = (((i32::MAX as usize) / (128 * n)).min(32767)) as f64;
    let amax = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if amax == 0.0 {
        return x.to_vec();
    }
    let step = amax / code_max;
    x.iter()
        .map(|v| (v / step).round_ties_even() * step)
        .collect()
}

pub fn name(net: Net, layer: usize, param: Param) -> String {
    TensorName { net, layer, param }.to_string()
}

impl Ckpt {
    pub fn random(arch: &Arch, seed: u64) -> Ckpt {
        let mut rng = SplitMix64(seed);
        let mut tensors = BTreeMap::new();
        for (net, input, output, ln) in arch.nets() {
            let mut widths = vec![input];
            widths.extend(&arch.hidden);
            widths.push(output);
            let layers = widths.len() - 1;
            for l in 0..layers {
                let (i, o) = (widths[l], widths[l + 1]);
                let lim = (6.0 / (i + o) as f32).sqrt();
                let w: Vec<f32> = (0..i * o).map(|_| rng.uniform(-lim, lim)).collect();
                let b: Vec<f32> = (0..o).map(|_| rng.uniform(-0.1, 0.1)).collect();
                tensors.insert(name(net, l, Param::Weight), T::f32(vec![i, o], &w));
                tensors.insert(name(net, l, Param::Bias), T::f32(vec![o], &b));
                if ln && l + 1 < layers {
                    let g: Vec<f32> = (0..o).map(|_| rng.uniform(0.5, 1.5)).collect();
                    let be: Vec<f32> = (0..o).map(|_| rng.uniform(-0.2, 0.2)).collect();
                    tensors.insert(name(net, l, Param::LnGamma), T::f32(vec![o], &g));
                    tensors.insert(name(net, l, Param::LnBeta), T::f32(vec![o], &be));
                }
            }
        }
        // Training-only tensors the exporter must skip.
        tensors.insert(
            format!("target.{}", name(Net::Rep, 0, Param::Weight)),
            T::f32(vec![2], &[1.0, 2.0]),
        );
        tensors.insert("train.step".into(), T::f32(vec![1], &[7.0]));
        let m = |k: &str, v: String| (k.to_string(), v);
        let meta = HashMap::from([
            m(meta::CHECKPOINT, "1".into()),
            m(meta::AGENT, "lavl".into()),
            m(meta::ENV_ID, "antmaze-medium-navigate-v0".into()),
            m(meta::OBS_DIM, arch.obs.to_string()),
            m(meta::GOAL_DIM, arch.goal.to_string()),
            m(meta::ACTION_DIM, arch.action.to_string()),
            m(meta::SUBGOAL_DIM, arch.subgoal.to_string()),
            m(meta::LATENT_DIM, arch.latent.to_string()),
            m(meta::SUBGOAL_STEPS, "25".into()),
            m(meta::DISCOUNT, "0.99".into()),
            m(meta::ACTION_LOW, "-1".into()),
            m(meta::ACTION_HIGH, "1".into()),
            m(meta::ACTIVATION, "gelu_tanh".into()),
            m(meta::DATASET, "antmaze-medium-navigate-v0.npz".into()),
            m(meta::TRAIN_STEPS, "1000".into()),
            m(meta::TRAINER_REVISION, "test".into()),
            m(meta::CONFIG, "{}".into()),
        ]);
        Ckpt {
            arch: arch.clone(),
            tensors,
            meta,
            quantise_inputs: false,
        }
    }

    pub fn bytes(&self) -> Vec<u8> {
        let views: Vec<(String, TensorView<'_>)> = self
            .tensors
            .iter()
            .map(|(k, t)| {
                (
                    k.clone(),
                    TensorView::new(t.dtype, t.shape.clone(), &t.bytes).unwrap(),
                )
            })
            .collect();
        safetensors::serialize(views, Some(self.meta.clone())).unwrap()
    }

    pub fn t(&self, net: Net, layer: usize, param: Param) -> Option<Vec<f64>> {
        self.tensors
            .get(&name(net, layer, param))
            .map(|t| t.values().iter().map(|&v| v as f64).collect())
    }

    /// f64 forward pass of one network straight from the checkpoint's `[in, out]` tensors.
    pub fn forward(&self, net: Net, x: &[f64]) -> Vec<f64> {
        let mut x = x.to_vec();
        let mut l = 0;
        while let Some(w) = self.t(net, l, Param::Weight) {
            let b = self.t(net, l, Param::Bias).unwrap();
            let (i, o) = (x.len(), b.len());
            assert_eq!(w.len(), i * o);
            if self.quantise_inputs {
                x = quantised_input(&x);
            }
            let mut y: Vec<f64> = (0..o)
                .map(|c| b[c] + (0..i).map(|r| x[r] * w[r * o + c]).sum::<f64>())
                .collect();
            let last = self.t(net, l + 1, Param::Weight).is_none();
            if !last {
                for v in &mut y {
                    // tanh-approximate GELU (jax.nn.gelu(approximate=True)).
                    let c = (2.0 / std::f64::consts::PI).sqrt();
                    *v = 0.5 * *v * (1.0 + (c * (*v + 0.044715 * *v * *v * *v)).tanh());
                }
                if let (Some(g), Some(be)) = (
                    self.t(net, l, Param::LnGamma),
                    self.t(net, l, Param::LnBeta),
                ) {
                    let mean = y.iter().sum::<f64>() / o as f64;
                    let var = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / o as f64;
                    let inv = 1.0 / (var + 1e-6).sqrt();
                    for c in 0..o {
                        y[c] = (y[c] - mean) * inv * g[c] + be[c];
                    }
                }
            }
            x = y;
            l += 1;
        }
        x
    }

    fn normalised(v: Vec<f64>) -> Vec<f64> {
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let s = (v.len() as f64).sqrt() / n;
        v.into_iter().map(|x| x * s).collect()
    }

    pub fn subgoal(&self, obs: &[f64], goal: &[f64]) -> Vec<f64> {
        Self::normalised(self.forward(Net::HighActor, &[obs, goal].concat()))
    }

    pub fn action(&self, obs: &[f64], subgoal: &[f64]) -> Vec<f64> {
        let net = if self.arch.flat {
            Net::Actor
        } else {
            Net::LowActor
        };
        let bound = |key: &str, i: usize| -> f64 {
            let v: Vec<f64> = self.meta[key]
                .split(',')
                .map(|x| x.parse().unwrap())
                .collect();
            v[if v.len() == 1 { 0 } else { i }]
        };
        self.forward(net, &[obs, subgoal].concat())
            .into_iter()
            .enumerate()
            .map(|(i, a)| a.clamp(bound(meta::ACTION_LOW, i), bound(meta::ACTION_HIGH, i)))
            .collect()
    }

    pub fn encode_goal(&self, goal: &[f64]) -> Vec<f64> {
        Self::normalised(self.forward(Net::Rep, goal))
    }

    /// -||phi_S(s) - phi_G(phi(g))||, with the runtime's documented epsilon inside the root.
    pub fn value(&self, obs: &[f64], goal: &[f64]) -> f64 {
        let zs = self.forward(Net::ValueState, obs);
        let zg = self.forward(Net::ValueGoal, &self.encode_goal(goal));
        let d2: f64 = zs.iter().zip(&zg).map(|(a, b)| (a - b).powi(2)).sum();
        -(d2 + lavl_runtime::LAN_EPS as f64).sqrt()
    }
}

/// A copy of `bytes` in 4-byte-aligned storage (what `Model::from_bytes` reads in place).
pub fn aligned(bytes: &[u8]) -> Vec<u32> {
    let mut v = vec![0u32; bytes.len().div_ceil(4)];
    for (i, b) in bytes.iter().enumerate() {
        v[i / 4] |= (*b as u32) << (8 * (i % 4));
    }
    v
}
