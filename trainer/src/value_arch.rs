//! The value heads of LAVL's architecture ablations (docs/lavl.md 9, from the paper's appendices
//! "Quasimetric Value Architectures" and "More Ablation Experiments"; docs/ogbench.md 4.5).
//!
//! Each function maps row-aligned encodings `[B, n]` of states and goals to `V(s, g)` `[B, 1]`.
//! Which encoders produce the encodings is [`crate::agent::Agent`]'s business: LAN, `dot` and
//! `bilinear` use the asymmetric pair `phi_S(s)`, `phi_G(phi(g))`; the (quasi)metric variants
//! (`hilbert`, `mrn`, `iqe`) one shared encoder `psi` on the goal-only representation,
//! `psi(phi(s))` and `psi(phi(g))`. LAN and Hilbert share the distance
//! [`crate::agent::lan_value`], `-sqrt(sum (a - b)^2 + 1e-6)`.

use burn::tensor::Tensor;
use burn::tensor::activation::{relu, sigmoid};

use crate::nn::{tensor2, to_vec};

pub use lavl_train_config::IQE_COMPONENT_DIM;

/// Floor under MRN's squared distance before the square root (OGBench's `GCMRNValue`).
pub const MRN_EPS: f64 = 1e-12;

/// Dot product: `a . b` per row.
pub fn dot_value(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    (a * b).sum_dim(1)
}

/// Bilinear: `a^T W b` per row, `W` of shape `[n_a, n_b]`.
pub fn bilinear_value(a: Tensor<2>, w: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    (a.matmul(w) * b).sum_dim(1)
}

/// MRN: `-(sqrt(max(||x_:h - y_:h||^2, 1e-12)) + relu(max_j (x_{h+j} - y_{h+j})))` with
/// `h = n / 2` (the first half of the latent is the symmetric part, the rest the asymmetric one).
pub fn mrn_value(x: Tensor<2>, y: Tensor<2>) -> Tensor<2> {
    let n = x.dims()[1];
    let h = n / 2;
    let sym = (x.clone().narrow(1, 0, h) - y.clone().narrow(1, 0, h))
        .square()
        .sum_dim(1)
        .clamp_min(MRN_EPS)
        .sqrt();
    let asym = relu((x.narrow(1, h, n - h) - y.narrow(1, h, n - h)).max_dim(1));
    (sym + asym).neg()
}

/// IQE's components `[B, K]`: for component `i`, the total length of the union of the intervals
/// `[x_ij, max(x_ij, y_ij)]` over its `comp_dim` coordinates `j`.
///
/// The value OGBench's sort-based `GCIQEValue` computes, found as a union is measured: the
/// non-empty intervals in order of their starts merge into runs, and the length is the sum of
/// each run's end minus its start. Which points bound a run is piecewise constant, so it is found
/// on the host without gradient and the result is `sum x c_x + y c_y` with coefficients -1 (a
/// run's start), +1 (its end) and 0: the gradient reaches exactly the end points that bound the
/// union (of tied points, the first interval's in the order of coordinates).
pub fn iqe_components(x: Tensor<2>, y: Tensor<2>, comp_dim: usize) -> Tensor<2> {
    let [b, n] = x.dims();
    let (k, l) = (n / comp_dim, comp_dim);
    let device = x.device();
    let (xs, ys) = (to_vec(x.clone().inner()), to_vec(y.clone().inner()));
    let (mut cx, mut cy) = (vec![0f32; b * n], vec![0f32; b * n]);
    // Keys that sort as (start, coordinate): the start's bits in total order, then its index.
    let key = |v: f32, i: usize| {
        let bits = v.to_bits();
        let ordered = if bits >> 31 == 1 {
            !bits
        } else {
            bits | 1 << 31
        };
        (u64::from(ordered) << 32) | i as u64
    };
    let mut starts: Vec<u64> = Vec::with_capacity(l);
    for base in (0..b * k).map(|c| c * l) {
        starts.clear();
        starts.extend(
            (base..base + l)
                .filter(|&i| xs[i] < ys[i])
                .map(|i| key(xs[i], i)),
        );
        starts.sort_unstable();
        // The open run: the index bounding its end.
        let mut run_end: Option<usize> = None;
        for &kv in &starts {
            let i = (kv & u64::from(u32::MAX)) as usize;
            match run_end {
                Some(e) if xs[i] <= ys[e] => {
                    if ys[i] > ys[e] {
                        run_end = Some(i);
                    }
                }
                _ => {
                    if let Some(e) = run_end {
                        cy[e] = 1.0;
                    }
                    cx[i] = -1.0;
                    run_end = Some(i);
                }
            }
        }
        if let Some(e) = run_end {
            cy[e] = 1.0;
        }
    }
    let (cx, cy) = (tensor2(cx, [b, n], &device), tensor2(cy, [b, n], &device));
    (x * cx + y * cy)
        .reshape([b, k, l])
        .sum_dim(2)
        .reshape([b, k])
}

/// IQE with the maxmean reduction as OGBench writes it (`GCIQEValue`):
/// `-(alpha mean_i d_i + (1 - alpha) max_i d_i)`, `alpha = sigmoid(alpha_logit)`
/// (`alpha_logit` `[1, 1]`, learnable, initialised at 0).
pub fn iqe_value(x: Tensor<2>, y: Tensor<2>, alpha_logit: Tensor<2>, comp_dim: usize) -> Tensor<2> {
    let d = iqe_components(x, y, comp_dim);
    let alpha = sigmoid(alpha_logit);
    let one_minus = alpha.clone().neg().add_scalar(1.0);
    (d.clone().mean_dim(1) * alpha + d.max_dim(1) * one_minus).neg()
}
