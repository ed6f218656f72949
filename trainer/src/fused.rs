//! The MLPs' element-wise layers as single burn operations: tanh-GELU, and tanh-GELU followed by
//! LayerNorm, each one pass forward and one pass backward on `flex`; likewise Adam's update and
//! Polyak averaging, one pass per parameter tensor instead of about a dozen.
//!
//! Why: on `flex` every tensor op is its own pass over memory, allocation and autodiff node, and
//! runs on the calling thread. Composed from burn ops, the GELU is 6 ops (one scalar `expf` per
//! element) and LayerNorm 10, each with its backward: about half of a small-size training step.
//! Here each is one [`backend_extension`] op with a hand-written backward (`Autodiff<Flex>`) whose
//! loops vectorise, `exp` included. Other backends (wgpu) keep the composed forms of
//! [`crate::nn`]; [`applies`] says which one a tensor gets.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    Autodiff, Backend, Dispatch, DispatchDevice, Flex, TensorMetadata, backend_extension,
};
use burn::tensor::{DType, Tensor, TensorData};

/// The fused MLP ops, on `flex` with and without autodiff.
#[backend_extension(Flex, Autodiff)]
pub trait MlpOps: Backend {
    /// `gelu_tanh(x)` element-wise.
    fn gelu_tanh(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// `layer_norm(gelu_tanh(x)) * gamma + beta` over the last dimension; `gamma` and `beta` hold
    /// one value per column of `x`.
    fn gelu_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self>;
}

/// Adam's hyper-parameters for one update, with the bias corrections `c1 = 1 / (1 - b1^t)` and
/// `c2 = 1 / (1 - b2^t)` of its step `t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamStep {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub b1: f64,
    /// Second-moment decay.
    pub b2: f64,
    /// Added to the square root of the second moment.
    pub eps: f64,
    /// First-moment bias correction.
    pub c1: f64,
    /// Second-moment bias correction.
    pub c2: f64,
}

/// The optimizer's per-tensor updates, on `flex` without autodiff (parameters are stored plain).
#[backend_extension(Flex)]
pub trait OptimOps: Backend {
    /// One Adam update of `param` with gradient `grad * scale` (`scale`: one value, the
    /// global-norm clipping factor): returns the new parameter, first and second moments.
    fn adam_update(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        m: FloatTensor<Self>,
        v: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        step: AdamStep,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
    /// `tau * online + (1 - tau) * target`.
    fn polyak(target: FloatTensor<Self>, online: FloatTensor<Self>, tau: f64) -> FloatTensor<Self>;
}

/// [`OptimOps::adam_update`] on tensors for which [`applies`] holds.
pub fn adam_update(
    param: Tensor<2>,
    grad: Tensor<2>,
    m: Tensor<2>,
    v: Tensor<2>,
    scale: Tensor<2>,
    step: AdamStep,
) -> [Tensor<2>; 3] {
    let (p, m, v) = <Dispatch as OptimOps>::adam_update(
        param.into_dispatch(),
        grad.into_dispatch(),
        m.into_dispatch(),
        v.into_dispatch(),
        scale.into_dispatch(),
        step,
    );
    [p, m, v].map(Tensor::from_dispatch)
}

/// [`OptimOps::polyak`] on tensors for which [`applies`] holds.
pub fn polyak(target: Tensor<2>, online: Tensor<2>, tau: f64) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as OptimOps>::polyak(
        target.into_dispatch(),
        online.into_dispatch(),
        tau,
    ))
}

/// Whether `x` takes the fused ops: an f32 tensor on `flex` (with or without autodiff).
pub fn applies<const D: usize>(x: &Tensor<D>) -> bool {
    matches!(x.device().inner().as_dispatch(), DispatchDevice::Flex(_)) && x.dtype() == DType::F32
}

/// [`MlpOps::gelu_tanh`] on a tensor for which [`applies`] holds.
pub fn gelu_tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as MlpOps>::gelu_tanh(x.into_dispatch()))
}

/// [`MlpOps::gelu_layer_norm`] on tensors for which [`applies`] holds.
pub fn gelu_layer_norm(x: Tensor<2>, gamma: Tensor<1>, beta: Tensor<1>, epsilon: f64) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as MlpOps>::gelu_layer_norm(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        epsilon,
    ))
}

impl MlpOps for Flex {
    fn gelu_tanh(x: FlexTensor) -> FlexTensor {
        let xs = f32s(&x);
        let mut y = vec![0.0f32; xs.len()];
        // Rows of one column: any split of the values.
        in_row_blocks(&mut y, 1, |at, y| kernels::gelu(&xs[at..][..y.len()], y));
        with_shape(y, &x)
    }

    fn gelu_layer_norm(x: FlexTensor, gamma: FlexTensor, beta: FlexTensor, eps: f64) -> FlexTensor {
        let (xs, gamma, beta) = (f32s(&x), f32s(&gamma), f32s(&beta));
        let mut y = vec![0.0f32; xs.len()];
        in_row_blocks(&mut y, gamma.len(), |at, y| {
            let x = &xs[at..][..y.len()];
            kernels::gelu_layer_norm_rows(x, &gamma, &beta, eps as f32, y);
        });
        with_shape(y, &x)
    }
}

impl OptimOps for Flex {
    fn adam_update(
        param: FlexTensor,
        grad: FlexTensor,
        m: FlexTensor,
        v: FlexTensor,
        scale: FlexTensor,
        step: AdamStep,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let scale = f32s(&scale)[0];
        let (p0, g) = (f32s(&param), f32s(&grad));
        let (mut p, mut m_out, mut v_out) = (p0.to_vec(), f32s(&m).to_vec(), f32s(&v).to_vec());
        // Three outputs, so not `in_row_blocks`; the same split (rows of one value).
        if let Some(block) = row_block_len(p.len(), 1) {
            use rayon::prelude::*;
            p.par_chunks_mut(block)
                .zip(m_out.par_chunks_mut(block))
                .zip(v_out.par_chunks_mut(block))
                .enumerate()
                .for_each(|(i, ((p, m), v))| {
                    let g = &g[i * block..][..p.len()];
                    kernels::adam(p, g, m, v, scale, step);
                });
        } else {
            kernels::adam(&mut p, &g, &mut m_out, &mut v_out, scale, step);
        }
        (
            with_shape(p, &param),
            with_shape(m_out, &m),
            with_shape(v_out, &v),
        )
    }

    fn polyak(target: FlexTensor, online: FlexTensor, tau: f64) -> FlexTensor {
        let mut t = f32s(&target).to_vec();
        let online = f32s(&online);
        in_row_blocks(&mut t, 1, |at, t| {
            kernels::polyak(t, &online[at..][..t.len()], tau as f32);
        });
        with_shape(t, &target)
    }
}

impl<C: CheckpointStrategy> MlpOps for Autodiff<Flex, C> {
    fn gelu_tanh(x: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct GeluTanh;

        impl Backward<Flex, 1> for GeluTanh {
            // The input: the backward pass recomputes the sigmoid, cheaper than storing it.
            type State = FlexTensor;

            fn backward(
                self,
                ops: Ops<FlexTensor, 1>,
                grads: &mut Gradients,
                _: &mut Checkpointer,
            ) {
                let x = ops.state;
                unary::<Flex, _>(ops.parents, ops.node, grads, |grad| {
                    let (xs, dy) = (f32s(&x), f32s(&grad));
                    let mut dx = vec![0.0f32; xs.len()];
                    in_row_blocks(&mut dx, 1, |at, dx| {
                        let n = dx.len();
                        kernels::gelu_backward(&xs[at..][..n], &dy[at..][..n], dx);
                    });
                    with_shape(dx, &x)
                });
            }
        }

        let node = x.node();
        let input = x.into_primitive();
        let output = <Flex as MlpOps>::gelu_tanh(input.clone());
        match GeluTanh.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(input, output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        }
    }

    fn gelu_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct GeluLayerNorm;

        impl Backward<Flex, 3> for GeluLayerNorm {
            // Input, gamma, beta (for its shape) and epsilon: the row statistics are recomputed.
            type State = (FlexTensor, FlexTensor, FlexTensor, f32);

            fn backward(
                self,
                ops: Ops<Self::State, 3>,
                grads: &mut Gradients,
                _: &mut Checkpointer,
            ) {
                let (x, gamma, beta, eps) = ops.state;
                let [x_node, gamma_node, beta_node] = ops.parents;
                let grad = grads.consume::<Flex>(&ops.node);
                let (xs, g, dy) = (f32s(&x), f32s(&gamma), f32s(&grad));
                let cols = g.len();
                let mut dx = vec![0.0f32; xs.len()];
                // Each block of rows sums its own gamma and beta gradients; the blocks' sums are
                // then added in block order, so the result does not depend on scheduling.
                let blocks = in_row_blocks(&mut dx, cols, |at, dx| {
                    let n = dx.len();
                    let mut dgamma = vec![0.0f32; cols];
                    let mut dbeta = vec![0.0f32; cols];
                    kernels::gelu_layer_norm_backward_rows(
                        &xs[at..][..n],
                        &g,
                        eps,
                        &dy[at..][..n],
                        dx,
                        &mut dgamma,
                        &mut dbeta,
                    );
                    (dgamma, dbeta)
                });
                let mut dgamma = vec![0.0f32; cols];
                let mut dbeta = vec![0.0f32; cols];
                for (g, b) in blocks {
                    dgamma.iter_mut().zip(g).for_each(|(a, v)| *a += v);
                    dbeta.iter_mut().zip(b).for_each(|(a, v)| *a += v);
                }
                if let Some(node) = x_node {
                    grads.register::<Flex>(node.id, with_shape(dx, &x));
                }
                if let Some(node) = gamma_node {
                    grads.register::<Flex>(node.id, with_shape(dgamma, &gamma));
                }
                if let Some(node) = beta_node {
                    grads.register::<Flex>(node.id, with_shape(dbeta, &beta));
                }
            }
        }

        let nodes = [x.node(), gamma.node(), beta.node()];
        let (x, gamma, beta) = (
            x.into_primitive(),
            gamma.into_primitive(),
            beta.into_primitive(),
        );
        let output = <Flex as MlpOps>::gelu_layer_norm(x.clone(), gamma.clone(), beta.clone(), eps);
        match GeluLayerNorm.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((x, gamma, beta, eps as f32), output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        }
    }
}

/// The values of an f32 tensor in row-major order (borrowed when contiguous).
fn f32s(t: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(
            t.to_contiguous()
                .as_slice::<f32>()
                .expect("fused ops take f32 tensors (`applies`)")
                .to_vec(),
        ),
    }
}

/// Below this many values a fused op runs on the calling thread: handing work to rayon's workers
/// costs more than it saves.
const PARALLEL_MIN_VALUES: usize = 32 * 1024;

/// `f(start, out_block)` over blocks of whole rows (`cols` values each) of `out`, `start` being
/// the block's first index, with the results in block order: one block per rayon worker when
/// there are several and enough values, else one block on the calling thread. (`flex` runs only
/// its matrix products on the workers; this lets the fused element-wise layers use them too.)
fn in_row_blocks<R: Send>(
    out: &mut [f32],
    cols: usize,
    f: impl Fn(usize, &mut [f32]) -> R + Sync,
) -> Vec<R> {
    use rayon::prelude::*;
    match row_block_len(out.len(), cols) {
        None => vec![f(0, out)],
        Some(block) => out
            .par_chunks_mut(block)
            .enumerate()
            .map(|(i, out)| f(i * block, out))
            .collect(),
    }
}

/// Values per block when `len` values in rows of `cols` are worth splitting over rayon's
/// workers (whole rows, one block per worker), `None` when they stay on the calling thread.
fn row_block_len(len: usize, cols: usize) -> Option<usize> {
    let threads = rayon::current_num_threads();
    let rows = len.checked_div(cols).unwrap_or(0);
    (threads > 1 && len >= PARALLEL_MIN_VALUES && rows >= 2).then(|| rows.div_ceil(threads) * cols)
}

/// A contiguous f32 tensor of `like`'s shape holding `values`.
fn with_shape(values: Vec<f32>, like: &FlexTensor) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, like.shape()))
}

/// The loops on f32 slices, written so that they vectorise (no branches, independent lanes).
pub mod kernels {
    /// `2 sqrt(2 / pi)`: `gelu_tanh(x) = x sigmoid(K (x + A x^3))`.
    const K: f32 = 1.595_769_121_605_730_7_f64 as f32;
    /// The cubic coefficient of the tanh approximation.
    const A: f32 = 0.044_715;

    /// `exp(x)` to about 1 ulp (Cephes' `expf`: `x = k ln 2 + r`, degree-7 polynomial in `r`),
    /// branch-free so that a loop of it vectorises; inputs clamped to the finite range, NaN
    /// passes through.
    #[inline(always)]
    pub fn exp(x: f32) -> f32 {
        const LOG2E: f32 = std::f32::consts::LOG2_E;
        // ln 2 split so that k * LN2_HI is exact.
        const LN2_HI: f32 = 0.693_359_4;
        const LN2_LO: f32 = -2.121_944_4e-4;
        // 1.5 * 2^23: adding and subtracting it rounds to the nearest integer.
        const ROUND: f32 = 12_582_912.0;
        let x = x.clamp(-87.0, 88.0);
        let shifted = x * LOG2E + ROUND;
        let k = shifted - ROUND;
        let r = x - k * LN2_HI - k * LN2_LO;
        let p = 1.987_569_1e-4_f32;
        let p = p * r + 1.398_199_9e-3;
        let p = p * r + 8.333_452e-3;
        let p = p * r + 4.166_579_6e-2;
        let p = p * r + 0.166_666_65;
        let p = p * r + 0.5;
        let y = p * r * r + r + 1.0;
        // 2^k from the exponent bits: the low mantissa bits of `shifted` hold k (in [-126, 127]
        // after the clamp) as a two's-complement integer. Integer lanes, unlike a saturating
        // `k as i32`, keep the loop vectorised.
        y * f32::from_bits(shifted.to_bits().wrapping_add(127) << 23)
    }

    /// `sigmoid(K (x + A x^3))`, the GELU's gate.
    #[inline(always)]
    fn gate(x: f32) -> f32 {
        1.0 / (1.0 + exp(-K * x * (1.0 + A * x * x)))
    }

    /// `gelu_tanh(x)` and its derivative.
    #[inline(always)]
    fn gelu_and_slope(x: f32) -> (f32, f32) {
        let s = gate(x);
        let dt = K * (1.0 + 3.0 * A * x * x);
        (x * s, s + x * s * (1.0 - s) * dt)
    }

    /// `y = gelu_tanh(x)`.
    pub fn gelu(x: &[f32], y: &mut [f32]) {
        for (y, &x) in y.iter_mut().zip(x) {
            *y = x * gate(x);
        }
    }

    /// `dx = dy * gelu_tanh'(x)`.
    pub fn gelu_backward(x: &[f32], dy: &[f32], dx: &mut [f32]) {
        for ((dx, &x), &dy) in dx.iter_mut().zip(x).zip(dy) {
            *dx = dy * gelu_and_slope(x).1;
        }
    }

    /// Lanes of the partial sums: independent accumulators, so that the sums vectorise.
    const LANES: usize = 16;

    /// `sum_i f(a_i, b_i)` over equal-length slices, in [`LANES`] partial sums added pairwise.
    #[inline(always)]
    fn sum_map(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
        let mut acc = [0.0f32; LANES];
        let (a_blocks, b_blocks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
        let (a_tail, b_tail) = (a_blocks.remainder(), b_blocks.remainder());
        for (a, b) in a_blocks.zip(b_blocks) {
            for i in 0..LANES {
                acc[i] += f(a[i], b[i]);
            }
        }
        for (i, (&a, &b)) in a_tail.iter().zip(b_tail).enumerate() {
            acc[i] += f(a, b);
        }
        let mut width = LANES;
        while width > 1 {
            width /= 2;
            for i in 0..width {
                acc[i] += acc[i + width];
            }
        }
        acc[0]
    }

    /// Mean and `1 / sqrt(var + eps)` of a row (biased variance, two passes as burn's
    /// LayerNorm).
    #[inline(always)]
    fn moments(h: &[f32], eps: f32) -> (f32, f32) {
        let n = h.len() as f32;
        let mean = sum_map(h, h, |v, _| v) / n;
        let var = sum_map(h, h, |v, _| (v - mean) * (v - mean)) / n;
        (mean, 1.0 / (var + eps).sqrt())
    }

    /// `layer_norm(gelu_tanh(x)) * gamma + beta` over consecutive rows of `gamma.len()` values.
    pub fn gelu_layer_norm_rows(x: &[f32], gamma: &[f32], beta: &[f32], eps: f32, y: &mut [f32]) {
        let cols = gamma.len();
        for (x, y) in x.chunks_exact(cols).zip(y.chunks_exact_mut(cols)) {
            gelu(x, y);
            let (mean, rstd) = moments(y, eps);
            for ((y, &g), &b) in y.iter_mut().zip(gamma).zip(beta) {
                *y = (*y - mean) * rstd * g + b;
            }
        }
    }

    /// The backward pass of [`gelu_layer_norm_rows`]: writes `dx` and adds every row's
    /// contributions to `dgamma` and `dbeta`. Per row, with `h = gelu(x)`,
    /// `xhat = (h - mean) rstd` and `d = dy gamma`: `dh = rstd (d - mean(d) - xhat mean(d xhat))`,
    /// `dx = dh gelu'(x)`, `dgamma += dy xhat`, `dbeta += dy`.
    pub fn gelu_layer_norm_backward_rows(
        x: &[f32],
        gamma: &[f32],
        eps: f32,
        dy: &[f32],
        dx: &mut [f32],
        dgamma: &mut [f32],
        dbeta: &mut [f32],
    ) {
        let cols = gamma.len();
        let n = cols as f32;
        // One row's h (then xhat), gelu'(x) and d, reused row after row.
        let (mut h, mut slope, mut d) = (vec![0.0; cols], vec![0.0; cols], vec![0.0; cols]);
        for ((x, dy), dx) in x
            .chunks_exact(cols)
            .zip(dy.chunks_exact(cols))
            .zip(dx.chunks_exact_mut(cols))
        {
            for ((h, slope), &x) in h.iter_mut().zip(slope.iter_mut()).zip(x) {
                (*h, *slope) = gelu_and_slope(x);
            }
            let (mean, rstd) = moments(&h, eps);
            for (((h, d), &dy), &g) in h.iter_mut().zip(d.iter_mut()).zip(dy).zip(gamma) {
                *h = (*h - mean) * rstd;
                *d = dy * g;
            }
            let mean_d = sum_map(&d, &d, |d, _| d) / n;
            let mean_dxhat = sum_map(&d, &h, |d, xh| d * xh) / n;
            for ((((dx, &d), &xh), &slope), (&dy, (dg, db))) in dx
                .iter_mut()
                .zip(&d)
                .zip(&h)
                .zip(&slope)
                .zip(dy.iter().zip(dgamma.iter_mut().zip(dbeta.iter_mut())))
            {
                *dx = rstd * (d - mean_d - xh * mean_dxhat) * slope;
                *dg += dy * xh;
                *db += dy;
            }
        }
    }

    /// Adam (optax's formulas) on one tensor, in place: `g = grad * scale`,
    /// `m = b1 m + (1 - b1) g`, `v = b2 v + (1 - b2) g^2`,
    /// `p -= lr (c1 m) / (sqrt(c2 v) + eps)`.
    pub fn adam(
        p: &mut [f32],
        grad: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        scale: f32,
        step: super::AdamStep,
    ) {
        let f = |x: f64| x as f32;
        let (b1, b2, eps) = (f(step.b1), f(step.b2), f(step.eps));
        let (c1, c2, lr) = (f(step.c1), f(step.c2), f(step.lr));
        for (((p, &g), m), v) in p.iter_mut().zip(grad).zip(m.iter_mut()).zip(v.iter_mut()) {
            let g = g * scale;
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * (g * g);
            *p -= lr * ((*m * c1) / ((*v * c2).sqrt() + eps));
        }
    }

    /// `target = tau * online + (1 - tau) * target`, in place.
    pub fn polyak(target: &mut [f32], online: &[f32], tau: f32) {
        for (t, &o) in target.iter_mut().zip(online) {
            *t = o * tau + *t * (1.0 - tau);
        }
    }
}
