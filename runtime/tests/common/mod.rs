//! Shared test helpers: an independent f64 forward pass and model builders.
#![allow(dead_code)]

use lavl_runtime::blob::write::BlobWriter;
use lavl_runtime::blob::{self, Activation, DType, Header, Provenance};
use lavl_runtime::names::Net;
use lavl_runtime::random::{RandomArch, RandomLayer, SplitMix64, layer_views, random_mlp};
use nalgebra::{DMatrix, DVector};

/// Naive f64 MLP in nalgebra (an implementation that shares nothing with the kernels): Dense ->
/// exact tanh-GELU -> LayerNorm(1e-6) on hidden layers, linear output.
pub fn mlp_f64(layers: &[RandomLayer], x: &[f64]) -> Vec<f64> {
    let mut h = DVector::from_column_slice(x);
    for (i, (w, b, ln)) in layers.iter().enumerate() {
        let (out, inp) = (b.len(), h.len());
        assert_eq!(w.len(), out * inp);
        let w = DMatrix::from_row_iterator(out, inp, w.iter().map(|&v| v as f64));
        let mut y = w * &h + DVector::from_iterator(out, b.iter().map(|&v| v as f64));
        if i + 1 < layers.len() {
            let c = (2.0 / std::f64::consts::PI).sqrt();
            y.apply(|v| *v = 0.5 * *v * (1.0 + (c * (*v + 0.044715 * v.powi(3))).tanh()));
            if let Some((g, beta)) = ln {
                let mean = y.mean();
                let var = y.map(|v| (v - mean).powi(2)).mean();
                for (k, v) in y.iter_mut().enumerate() {
                    *v = (*v - mean) / (var + 1e-6).sqrt() * g[k] as f64 + beta[k] as f64;
                }
            }
        }
        h = y;
    }
    h.as_slice().to_vec()
}

pub fn normalise_f64(x: &mut [f64]) {
    let n = x.iter().map(|v| v * v).sum::<f64>().sqrt();
    let s = (x.len() as f64).sqrt() / n;
    for v in x.iter_mut() {
        *v *= s;
    }
}

/// A hierarchical LAVL-shaped model with its parameters kept for the reference.
pub struct TestModel {
    pub blob: Vec<u8>,
    pub obs: usize,
    pub act: usize,
    pub sub: usize,
    pub nets: Vec<(Net, Vec<RandomLayer>)>,
}

impl TestModel {
    pub fn params(&self, net: Net) -> &[RandomLayer] {
        &self.nets.iter().find(|(n, _)| *n == net).unwrap().1
    }

    /// The same model with its weight matrices stored as `dtype`: the same header and
    /// networks, written again.
    pub fn blob_as(&self, dtype: DType) -> Vec<u8> {
        let header = blob::parse(&self.blob).unwrap().header;
        let mut w = BlobWriter::new(header.clone()).with_dtype(dtype);
        for ((net, layers), spec) in self.nets.iter().zip(&header.nets) {
            w.add_net(*net, spec.input_dim as usize, &layer_views(layers))
                .unwrap();
        }
        w.finish().unwrap()
    }
}

pub fn header(obs: usize, act: usize, sub: usize, lat: usize) -> Header {
    Header {
        env_id: "pointmaze-medium-navigate-v0".try_into().unwrap(),
        obs_dim: obs as u16,
        goal_dim: obs as u16,
        action_dim: act as u16,
        subgoal_dim: sub as u16,
        latent_dim: lat as u16,
        subgoal_steps: 25,
        discount: 0.999,
        activation: Activation::GeluTanh,
        action_low: (0..act).map(|_| -1.0).collect(),
        action_high: (0..act).map(|_| 1.0).collect(),
        provenance: Provenance::default(),
        nets: heapless::Vec::new(),
    }
}

/// A model of `random_mlp` networks (f32 weights; [`TestModel::blob_as`] for other dtypes),
/// with subgoal dimension 10 and latent dimension 16.
pub fn build(
    seed: u64,
    obs: usize,
    act: usize,
    hidden: &[usize],
    flat: bool,
    value: bool,
) -> TestModel {
    let arch = RandomArch {
        obs_dim: obs,
        action_dim: act,
        subgoal_dim: 10,
        latent_dim: 16,
        hidden: hidden.to_vec(),
        value,
        flat,
        ..RandomArch::pointmaze_small()
    };
    let (sub, lat) = (arch.subgoal_dim, arch.latent_dim);
    let mut rng = SplitMix64(seed);
    let mut nets = vec![];
    let mut w = BlobWriter::new(header(
        obs,
        act,
        if flat && !value { 0 } else { sub },
        if value { lat } else { 0 },
    ));
    for (net, input, output, ln) in arch.nets() {
        // Scale the output layer up so that action clipping is exercised.
        let mut layers = random_mlp(&mut rng, input, hidden, output, ln);
        if matches!(net, Net::LowActor | Net::Actor) {
            for v in layers.last_mut().unwrap().0.iter_mut() {
                *v *= 4.0;
            }
        }
        w.add_net(net, input, &layer_views(&layers)).unwrap();
        nets.push((net, layers));
    }
    TestModel {
        blob: w.finish().unwrap(),
        obs,
        act,
        sub,
        nets,
    }
}

/// Copies a blob into u32-aligned memory so that zero-copy loading works.
pub fn aligned(blob: &[u8]) -> Vec<u32> {
    let mut v = vec![0u32; blob.len().div_ceil(4)];
    bytemuck::cast_slice_mut::<u32, u8>(&mut v)[..blob.len()].copy_from_slice(blob);
    v
}

pub fn as_bytes(words: &[u32], len: usize) -> &[u8] {
    &bytemuck::cast_slice::<u32, u8>(words)[..len]
}
