//! MLPs as flat lists of burn tensors, plus Adam, global-norm clipping and Polyak averaging.
//!
//! Parameters live in one `Vec<Tensor<2>>` per parameter set (biases and LayerNorm vectors as
//! `[1, out]`), described by a [`Layout`]. Keeping them flat makes the optimizer, the EMA targets
//! and checkpointing simple loops, and lets autodiff be switched on per step by wrapping the
//! leaves (`autodiff().require_grad()`) without rebuilding any module.

use burn::tensor::activation::sigmoid;
use burn::tensor::module::{layer_norm, linear};
use burn::tensor::{Device, Gradients, Tensor, TensorData};
use lavl_runtime::names::{Net, Param, TARGET_PREFIX, TRAIN_PREFIX, TensorName};

use crate::fused::AdamStep;
use crate::rng::Rng;

/// LayerNorm epsilon (flax default 1e-6), the runtime's constant.
pub const LN_EPS: f64 = lavl_runtime::kernels::LN_EPS as f64;

/// Which network a [`NetLayout`] describes: one the runtime knows, or a training-only one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NetId {
    /// A network of FORMAT.md section 1.
    Runtime(Net),
    /// A training-only network, stored under `train.{name}` (e.g. `value.0`, `goal_rep`).
    TrainOnly(&'static str),
}

impl NetId {
    /// The tensor-name prefix, e.g. `rep` or `train.value.0`.
    pub fn prefix(self) -> String {
        match self {
            NetId::Runtime(net) => net.prefix().to_string(),
            NetId::TrainOnly(name) => format!("{TRAIN_PREFIX}{name}"),
        }
    }

    /// The prefix of this network's EMA target copy, e.g. `target.rep` or `target.value.0`.
    pub fn target_prefix(self) -> String {
        match self {
            NetId::Runtime(net) => format!("{TARGET_PREFIX}{}", net.prefix()),
            NetId::TrainOnly(name) => format!("{TARGET_PREFIX}{name}"),
        }
    }

    /// The name of parameter `param` of layer `layer`.
    pub fn tensor_name(self, layer: usize, param: Param) -> String {
        match self {
            NetId::Runtime(net) => TensorName { net, layer, param }.to_string(),
            NetId::TrainOnly(_) => format!("{}.layers.{layer}.{}", self.prefix(), param.suffix()),
        }
    }
}

/// Initial value of a [`NetKind::Matrix`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatrixInit {
    /// All zeros (e.g. IQE's alpha logit, so that alpha starts at sigmoid(0) = 0.5).
    Zeros,
    /// Glorot uniform, as a dense kernel of the same shape.
    GlorotUniform,
}

/// What a [`NetLayout`] holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NetKind {
    /// An MLP: hidden layers `Dense -> tanh-GELU -> LN?`, the last layer linear.
    Mlp,
    /// One bare `[dims[0], dims[1]]` parameter matrix without bias (stored as
    /// `{prefix}.layers.0.weight`), e.g. the bilinear value's `W` or IQE's alpha logit.
    Matrix(MatrixInit),
}

/// One network: an MLP with `dims = [in, hidden..., out]`, or a bare matrix (see [`NetKind`]).
#[derive(Clone, Debug, PartialEq)]
pub struct NetLayout {
    /// Which network.
    pub id: NetId,
    /// MLP or bare matrix.
    pub kind: NetKind,
    /// Layer widths including input and output.
    pub dims: Vec<usize>,
    /// Hidden layers have a LayerNorm.
    pub layer_norm: bool,
    /// Variance-scaling factor of the last layer's init (1 = Glorot, 0.01 for actor mean heads).
    pub head_scale: f64,
    /// Index of this network's first tensor in the flat parameter list.
    pub offset: usize,
}

impl NetLayout {
    /// Number of dense layers.
    pub fn num_layers(&self) -> usize {
        self.dims.len() - 1
    }

    /// Number of tensors of this network.
    pub fn num_tensors(&self) -> usize {
        if let NetKind::Matrix(_) = self.kind {
            return 1;
        }
        let layers = self.num_layers();
        let ln = if self.layer_norm { 2 * (layers - 1) } else { 0 };
        2 * layers + ln
    }

    /// `(name suffix param, layer, shape)` of every tensor in flat order.
    pub fn tensors(&self) -> Vec<(usize, Param, [usize; 2])> {
        if let NetKind::Matrix(_) = self.kind {
            return vec![(0, Param::Weight, [self.dims[0], self.dims[1]])];
        }
        let mut out = Vec::with_capacity(self.num_tensors());
        for l in 0..self.num_layers() {
            let (i, o) = (self.dims[l], self.dims[l + 1]);
            out.push((l, Param::Weight, [i, o]));
            out.push((l, Param::Bias, [1, o]));
            if self.layer_norm && l + 1 < self.num_layers() {
                out.push((l, Param::LnGamma, [1, o]));
                out.push((l, Param::LnBeta, [1, o]));
            }
        }
        out
    }

    /// The matrix of a [`NetKind::Matrix`] network in the parameter set `params`.
    pub fn matrix(&self, params: &[Tensor<2>]) -> Tensor<2> {
        debug_assert!(matches!(self.kind, NetKind::Matrix(_)));
        params[self.offset].clone()
    }

    /// Forward pass with the parameters of the whole set `params` (`x W` for a matrix).
    pub fn forward(&self, params: &[Tensor<2>], mut x: Tensor<2>) -> Tensor<2> {
        if let NetKind::Matrix(_) = self.kind {
            return x.matmul(self.matrix(params));
        }
        let p = &params[self.offset..self.offset + self.num_tensors()];
        let mut k = 0;
        let layers = self.num_layers();
        for l in 0..layers {
            let out = self.dims[l + 1];
            let w = p[k].clone();
            let b = p[k + 1].clone().reshape([out]);
            k += 2;
            x = linear(x, w, Some(b));
            if l + 1 < layers {
                if self.layer_norm {
                    let g = p[k].clone().reshape([out]);
                    let beta = p[k + 1].clone().reshape([out]);
                    k += 2;
                    x = gelu_layer_norm(x, g, beta);
                } else {
                    x = gelu_tanh(x);
                }
            }
        }
        x
    }
}

/// The networks of one agent and where their tensors sit in the flat list.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Layout {
    /// Networks in flat order.
    pub nets: Vec<NetLayout>,
}

impl Layout {
    /// Appends a network and returns its index.
    pub fn add(&mut self, id: NetId, dims: Vec<usize>, layer_norm: bool, head_scale: f64) -> usize {
        let offset = self.num_tensors();
        self.nets.push(NetLayout {
            id,
            kind: NetKind::Mlp,
            dims,
            layer_norm,
            head_scale,
            offset,
        });
        self.nets.len() - 1
    }

    /// Appends a bare `[rows, cols]` matrix and returns its index.
    pub fn add_matrix(&mut self, id: NetId, shape: [usize; 2], init: MatrixInit) -> usize {
        let i = self.add(id, shape.to_vec(), false, 1.0);
        self.nets[i].kind = NetKind::Matrix(init);
        i
    }

    /// Appends a copy of `net` (same id, kind, widths and init) and returns its index.
    pub fn add_copy(&mut self, net: &NetLayout) -> usize {
        let i = self.add(net.id, net.dims.clone(), net.layer_norm, net.head_scale);
        self.nets[i].kind = net.kind;
        i
    }

    /// Total number of tensors.
    pub fn num_tensors(&self) -> usize {
        self.nets.iter().map(NetLayout::num_tensors).sum()
    }

    /// Canonical name and shape of every tensor in flat order.
    pub fn names(&self) -> Vec<(String, [usize; 2])> {
        let mut out = Vec::new();
        for net in &self.nets {
            for (layer, param, shape) in net.tensors() {
                out.push((net.id.tensor_name(layer, param), shape));
            }
        }
        out
    }

    /// Names of the EMA target copies, in flat order.
    pub fn target_names(&self) -> Vec<String> {
        let mut out = Vec::new();
        for net in &self.nets {
            for (layer, param, _) in net.tensors() {
                out.push(format!(
                    "{}.layers.{layer}.{}",
                    net.id.target_prefix(),
                    param.suffix()
                ));
            }
        }
        out
    }

    /// Glorot-uniform (variance scaling, fan_avg, uniform) init with zero biases and LN = (1, 0).
    pub fn init(&self, rng: &mut Rng, device: &Device) -> Vec<Tensor<2>> {
        let mut out = Vec::with_capacity(self.num_tensors());
        for net in &self.nets {
            let layers = net.num_layers();
            for (layer, param, shape) in net.tensors() {
                let n = shape[0] * shape[1];
                // `tensors()` yields only weight, bias, ln.gamma and ln.beta; an if-chain rather
                // than a match keeps this independent of blob-only `Param` kinds.
                let values: Vec<f32> = if net.kind == NetKind::Matrix(MatrixInit::Zeros) {
                    vec![0.0; n]
                } else if param == Param::Weight {
                    let scale = if layer + 1 == layers {
                        net.head_scale
                    } else {
                        1.0
                    };
                    let fan_avg = (shape[0] + shape[1]) as f64 / 2.0;
                    let limit = (3.0 * scale / fan_avg).sqrt();
                    (0..n).map(|_| rng.symmetric(limit)).collect()
                } else if param == Param::LnGamma {
                    vec![1.0; n]
                } else {
                    vec![0.0; n]
                };
                out.push(tensor2(values, shape, device));
            }
        }
        out
    }
}

impl Layout {
    /// Random values in every tensor (Glorot-uniform weights, heads included; biases and LN shifts
    /// uniform in `[-0.5, 0.5)`; LN scales in `[0.5, 1.5)`), so that a forward-pass comparison
    /// exercises every parameter. For parity tests only: training starts from [`Layout::init`].
    pub fn init_random(&self, rng: &mut Rng, device: &Device) -> Vec<Tensor<2>> {
        let mut out = Vec::with_capacity(self.num_tensors());
        for net in &self.nets {
            for (_, param, shape) in net.tensors() {
                let n = shape[0] * shape[1];
                let values: Vec<f32> = if param == Param::Weight {
                    let limit = (6.0 / (shape[0] + shape[1]) as f64).sqrt();
                    (0..n).map(|_| rng.symmetric(limit)).collect()
                } else if param == Param::LnGamma {
                    (0..n).map(|_| 1.0 + rng.symmetric(0.5)).collect()
                } else {
                    (0..n).map(|_| rng.symmetric(0.5)).collect()
                };
                out.push(tensor2(values, shape, device));
            }
        }
        out
    }
}

/// tanh-approximate GELU, `0.5 x (1 + tanh(u))` with `u = sqrt(2/pi) (x + 0.044715 x^3)`: one
/// fused op on `flex` ([`crate::fused`]), [`gelu_tanh_composed`] elsewhere.
pub fn gelu_tanh(x: Tensor<2>) -> Tensor<2> {
    if crate::fused::applies(&x) {
        crate::fused::gelu_tanh(x)
    } else {
        gelu_tanh_composed(x)
    }
}

/// [`gelu_tanh`] from burn ops, as the identical `x * sigmoid(2u)`: burn's `gelu_approximate`
/// costs a scalar `powf` and `tanhf` per element on `flex`; this form needs one `exp`.
pub fn gelu_tanh_composed(x: Tensor<2>) -> Tensor<2> {
    // 2 * sqrt(2 / pi)
    const TWO_SQRT_2_OVER_PI: f64 = 1.595_769_121_605_730_7;
    let x2 = x.clone() * x.clone();
    let u = x.clone()
        * x2.mul_scalar(0.044715 * TWO_SQRT_2_OVER_PI)
            .add_scalar(TWO_SQRT_2_OVER_PI);
    x * sigmoid(u)
}

/// `layer_norm(gelu_tanh(x)) * gamma + beta` (epsilon [`LN_EPS`]), the hidden layers of value
/// and representation nets: one fused op on `flex`, [`gelu_layer_norm_composed`] elsewhere.
pub fn gelu_layer_norm(x: Tensor<2>, gamma: Tensor<1>, beta: Tensor<1>) -> Tensor<2> {
    if crate::fused::applies(&x) {
        crate::fused::gelu_layer_norm(x, gamma, beta, LN_EPS)
    } else {
        gelu_layer_norm_composed(x, gamma, beta)
    }
}

/// [`gelu_layer_norm`] from burn ops.
pub fn gelu_layer_norm_composed(x: Tensor<2>, gamma: Tensor<1>, beta: Tensor<1>) -> Tensor<2> {
    layer_norm(gelu_tanh_composed(x), gamma, Some(beta), LN_EPS)
}

/// A `[r, c]` tensor from row-major values.
pub fn tensor2(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Reads a tensor back to the host.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .try_to_vec::<f32>()
        .expect("float tensors read back as f32")
}

/// Reads a one-element tensor.
pub fn scalar(t: Tensor<1>) -> f32 {
    to_vec(t)[0]
}

/// Wraps every leaf for autodiff.
pub fn with_grad(params: &[Tensor<2>]) -> Vec<Tensor<2>> {
    params
        .iter()
        .map(|p| p.clone().autodiff().require_grad())
        .collect()
}

/// Gradients of the leaves made by [`with_grad`] (zeros for leaves that got none).
pub fn grads_of(leaves: &[Tensor<2>], grads: &Gradients) -> Vec<Tensor<2>> {
    leaves
        .iter()
        .map(|p| {
            p.grad(grads)
                .unwrap_or_else(|| p.clone().inner().zeros_like())
        })
        .collect()
}

/// The global-norm clipping factor `min(1, max_norm / norm)` (optax `clip_by_global_norm`),
/// shape `[1, 1]`, without a host read.
pub fn clip_scale(norm: &Tensor<1>, max_norm: f64) -> Tensor<2> {
    norm.clone()
        .clamp_min(max_norm)
        .recip()
        .mul_scalar(max_norm)
        .reshape([1, 1])
}

/// Global L2 norm over all tensors, shape `[1]`.
pub fn global_norm(grads: &[Tensor<2>]) -> Tensor<1> {
    grads
        .iter()
        .map(|g| g.clone().square().sum())
        .reduce(|a, b| a + b)
        .expect("at least one gradient")
        .sqrt()
}

/// Adam (optax defaults b1 0.9, b2 0.999, eps 1e-8) over a flat parameter list.
#[derive(Clone, Debug)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// First moments.
    pub m: Vec<Tensor<2>>,
    /// Second moments.
    pub v: Vec<Tensor<2>>,
    /// Updates applied so far.
    pub count: u64,
}

impl Adam {
    const B1: f64 = 0.9;
    const B2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    /// Zero moments shaped like `params`.
    pub fn new(lr: f64, params: &[Tensor<2>]) -> Self {
        Adam {
            lr,
            m: params.iter().map(|p| p.zeros_like()).collect(),
            v: params.iter().map(|p| p.zeros_like()).collect(),
            count: 0,
        }
    }

    /// Returns the parameters updated with the gradients `grads * scale` (`scale`, `[1, 1]`:
    /// the clipping factor of [`clip_scale`]; none for no clipping). One fused op per tensor on
    /// `flex` ([`crate::fused::adam_update`]).
    pub fn step(
        &mut self,
        params: &[Tensor<2>],
        grads: Vec<Tensor<2>>,
        scale: Option<&Tensor<2>>,
    ) -> Vec<Tensor<2>> {
        self.count += 1;
        let t = self.count as i32;
        let step = AdamStep {
            lr: self.lr,
            b1: Self::B1,
            b2: Self::B2,
            eps: Self::EPS,
            c1: 1.0 / (1.0 - Self::B1.powi(t)),
            c2: 1.0 / (1.0 - Self::B2.powi(t)),
        };
        // Every parameter lives on one device: fused on `flex`, with a factor of 1 when nothing
        // is clipped.
        let fused_scale = params
            .first()
            .filter(|p| crate::fused::applies(*p))
            .map(|p| {
                scale
                    .cloned()
                    .unwrap_or_else(|| Tensor::ones([1, 1], &p.device()))
            });
        let mut out = Vec::with_capacity(params.len());
        for (i, g) in grads.into_iter().enumerate() {
            let (p, m, v) = (params[i].clone(), self.m[i].clone(), self.v[i].clone());
            let [p, m, v] = if let Some(s) = &fused_scale {
                crate::fused::adam_update(p, g, m, v, s.clone(), step)
            } else {
                let g = match scale {
                    Some(s) => g * s.clone(),
                    None => g,
                };
                adam_composed(p, g, m, v, step)
            };
            out.push(p);
            self.m[i] = m;
            self.v[i] = v;
        }
        out
    }
}

/// [`Adam::step`] on one tensor from burn ops: returns the parameter and the two moments.
pub fn adam_composed(
    p: Tensor<2>,
    g: Tensor<2>,
    m: Tensor<2>,
    v: Tensor<2>,
    step: AdamStep,
) -> [Tensor<2>; 3] {
    let m = m.mul_scalar(step.b1) + g.clone().mul_scalar(1.0 - step.b1);
    let v = v.mul_scalar(step.b2) + g.square().mul_scalar(1.0 - step.b2);
    let update =
        m.clone().mul_scalar(step.c1) / (v.clone().mul_scalar(step.c2).sqrt().add_scalar(step.eps));
    [p - update.mul_scalar(step.lr), m, v]
}

/// `target <- tau * online + (1 - tau) * target` for the tensors in `range`.
pub fn polyak(target: &mut [Tensor<2>], online: &[Tensor<2>], tau: f64) {
    for (t, o) in target.iter_mut().zip(online) {
        *t = if crate::fused::applies(t) {
            crate::fused::polyak(t.clone(), o.clone(), tau)
        } else {
            o.clone().mul_scalar(tau) + t.clone().mul_scalar(1.0 - tau)
        };
    }
}

/// `x / ||x|| * sqrt(dim)` row-wise (OGBench's length normalisation, no epsilon).
pub fn length_normalize(x: Tensor<2>) -> Tensor<2> {
    let dim = x.dims()[1] as f64;
    let norm = x.clone().square().sum_dim(1).sqrt();
    x / norm * dim.sqrt()
}

/// Diagonal unit-std Gaussian log-density of `x` under mean `mean`, per row `[B, 1]`.
pub fn unit_gaussian_log_prob(mean: Tensor<2>, x: Tensor<2>) -> Tensor<2> {
    let d = mean.dims()[1] as f64;
    let c = 0.5 * d * (2.0 * std::f64::consts::PI).ln();
    (x - mean)
        .square()
        .sum_dim(1)
        .mul_scalar(-0.5)
        .sub_scalar(c)
}

/// Small conveniences on 2-D tensors.
pub trait Tensor2Ext {
    /// Concatenates along the feature dimension.
    fn cat1(self, other: Tensor<2>) -> Tensor<2>;
}

impl Tensor2Ext for Tensor<2> {
    fn cat1(self, other: Tensor<2>) -> Tensor<2> {
        Tensor::cat(vec![self, other], 1)
    }
}
