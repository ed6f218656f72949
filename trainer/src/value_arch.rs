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
/// Computed as OGBench's sort-based version is differentiated, without a sort: the length is
/// `sum_p p (c_left(p) - c_right(p))` over the end points `p` of the non-empty intervals, where
/// `c_left(p)` / `c_right(p)` say whether the union covers the points just left / right of `p`
/// (piecewise constant, no gradient), so the gradient reaches exactly the end points that bound
/// the union. End points of equal value share their coefficient (divided by their number), so
/// ties count once.
pub fn iqe_components(x: Tensor<2>, y: Tensor<2>, comp_dim: usize) -> Tensor<2> {
    let [b, n] = x.dims();
    let (k, l) = (n / comp_dim, comp_dim);
    let starts = x.reshape([b, k, l]);
    let ends = y.reshape([b, k, l]).max_pair(starts.clone());
    let valid = starts.clone().lower(ends.clone()).float();
    let valid_points = Tensor::cat(vec![valid.clone(), valid], 2);
    let points = Tensor::cat(vec![starts.clone(), ends.clone()], 2);
    let shape = [b, k, 2 * l, l];
    let p = points.clone().unsqueeze_dim::<4>(3).expand(shape);
    let s = starts.unsqueeze_dim::<4>(2).expand(shape);
    let e = ends.unsqueeze_dim::<4>(2).expand(shape);
    // Interval j covers the point just right of p iff s_j <= p < e_j, just left iff s_j < p <= e_j
    // (never for an empty interval, s_j = e_j).
    let right = s.clone().lower_equal(p.clone()).float() * p.clone().lower(e.clone()).float();
    let left = s.lower(p.clone()).float() * p.lower_equal(e).float();
    let coef = (left.max_dim(3) - right.max_dim(3)).reshape([b, k, 2 * l]);
    // How many valid end points share each point's value (>= 1 for a valid point itself).
    let square = [b, k, 2 * l, 2 * l];
    let same = points
        .clone()
        .unsqueeze_dim::<4>(3)
        .expand(square)
        .equal(points.clone().unsqueeze_dim::<4>(2).expand(square))
        .float()
        * valid_points.clone().unsqueeze_dim::<4>(2).expand(square);
    let ties = same.sum_dim(3).reshape([b, k, 2 * l]).clamp_min(1.0);
    (points * coef * valid_points / ties)
        .sum_dim(2)
        .reshape([b, k])
}

/// IQE with the maxmean reduction: `-(alpha max_i d_i + (1 - alpha) mean_i d_i)`,
/// `alpha = sigmoid(alpha_logit)` (`alpha_logit` `[1, 1]`, learnable, initialised at 0).
pub fn iqe_value(x: Tensor<2>, y: Tensor<2>, alpha_logit: Tensor<2>, comp_dim: usize) -> Tensor<2> {
    let d = iqe_components(x, y, comp_dim);
    let alpha = sigmoid(alpha_logit);
    let one_minus = alpha.clone().neg().add_scalar(1.0);
    (d.clone().max_dim(1) * alpha + d.mean_dim(1) * one_minus).neg()
}
