//! The fused MLP ops of `lavl_trainer::fused` (tanh-GELU, GELU + LayerNorm, their backward
//! passes and the vectorised `exp`) against f64 references written from the formulas, and
//! against the same functions composed from burn ops and differentiated by burn's autodiff.

mod common;

use burn::tensor::Tensor;
use common::gelu;
use lavl_trainer::fused::{self, kernels};
use lavl_trainer::nn::{
    LN_EPS, gelu_layer_norm, gelu_layer_norm_composed, gelu_tanh, gelu_tanh_composed, tensor2,
    to_vec,
};
use lavl_trainer::rng::Rng;
use lavl_trainer::train::default_device;

/// Largest error allowed, relative to `max(1, max |reference|)` over the compared values: f32
/// rounding of sums over at most a few hundred terms.
const TOL: f64 = 1e-5;

fn assert_all_close(name: &str, got: &[f32], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{name}: length");
    let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g as f64 - w).abs() <= tol * scale,
            "{name}[{i}]: got {g}, want {w} (tol {tol} x {scale})"
        );
    }
}

fn random(rng: &mut Rng, n: usize, limit: f64) -> Vec<f32> {
    (0..n).map(|_| rng.symmetric(limit)).collect()
}

/// d/dx of the tanh-GELU, in f64.
fn gelu_slope(x: f64) -> f64 {
    let c = (2.0 / std::f64::consts::PI).sqrt();
    let t = (c * (x + 0.044715 * x * x * x)).tanh();
    0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * c * (1.0 + 3.0 * 0.044715 * x * x)
}

/// `layer_norm(gelu(x)) * g + b` of one row and, for upstream `dy`, the gradients of
/// `sum(dy * y)` with respect to `x`, `g` and `b`, in f64 straight from the definitions.
#[allow(clippy::type_complexity)]
fn ref_gelu_ln(
    x: &[f64],
    g: &[f64],
    b: &[f64],
    dy: &[f64],
) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = x.len() as f64;
    let h: Vec<f64> = x.iter().map(|&v| gelu(v)).collect();
    let mean = h.iter().sum::<f64>() / n;
    let var = h.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let rstd = 1.0 / (var + LN_EPS).sqrt();
    let xhat: Vec<f64> = h.iter().map(|v| (v - mean) * rstd).collect();
    let y = (0..x.len()).map(|i| xhat[i] * g[i] + b[i]).collect();
    // dL/dxhat_i = dy_i g_i; xhat_j depends on every h_i through the mean and variance.
    let d: Vec<f64> = (0..x.len()).map(|i| dy[i] * g[i]).collect();
    let mean_d = d.iter().sum::<f64>() / n;
    let mean_dx = d.iter().zip(&xhat).map(|(a, b)| a * b).sum::<f64>() / n;
    let dx = (0..x.len())
        .map(|i| rstd * (d[i] - mean_d - xhat[i] * mean_dx) * gelu_slope(x[i]))
        .collect();
    let dg = (0..x.len()).map(|i| dy[i] * xhat[i]).collect();
    (y, dx, dg, dy.to_vec())
}

#[test]
fn exp_is_within_two_ulp_of_f64() {
    let mut worst = 0.0f64;
    for i in 0..=1_000_000 {
        let x = -87.0 + 175.0 * i as f64 / 1e6;
        let got = kernels::exp(x as f32) as f64;
        let want = (x as f32 as f64).exp();
        worst = worst.max((got - want).abs() / want);
    }
    // f32 epsilon is 1.19e-7; the polynomial and the rounding of `r` add up to about 1 ulp.
    assert!(
        worst < 2.0 * f32::EPSILON as f64,
        "max relative error {worst}"
    );
    assert!(kernels::exp(f32::NAN).is_nan());
    // Out of range: clamped to the finite extremes, not infinity or zero-by-NaN.
    assert!(kernels::exp(200.0).is_finite() && kernels::exp(200.0) > 1e38);
    assert!(kernels::exp(-200.0) >= 0.0 && kernels::exp(-200.0) < 1e-37);
}

#[test]
fn gelu_forward_and_gradient_match_f64() {
    let device = default_device();
    let mut rng = Rng::new(1);
    // 3 x 37: lengths that are not multiples of the vector width; values out to the tails.
    let mut xs = random(&mut rng, 3 * 37, 9.0);
    xs[..6].copy_from_slice(&[0.0, -0.0, 30.0, -30.0, 1e-8, -1e-8]);
    let up = random(&mut rng, xs.len(), 2.0);
    let x = tensor2(xs.clone(), [3, 37], &device)
        .autodiff()
        .require_grad();
    assert!(fused::applies(&x), "flex tensors take the fused op");
    let y = gelu_tanh(x.clone());
    let want: Vec<f64> = xs.iter().map(|&v| gelu(v as f64)).collect();
    assert_all_close("gelu", &to_vec(y.clone()), &want, TOL);

    let grads = (y * tensor2(up.clone(), [3, 37], &device)).sum().backward();
    let got = to_vec(x.grad(&grads).expect("grad of x"));
    let want: Vec<f64> = xs
        .iter()
        .zip(&up)
        .map(|(&v, &u)| u as f64 * gelu_slope(v as f64))
        .collect();
    assert_all_close("d gelu / dx", &got, &want, TOL);
}

#[test]
fn gelu_matches_the_composed_burn_ops_and_their_autodiff() {
    let device = default_device();
    let mut rng = Rng::new(2);
    let xs = random(&mut rng, 64 * 40, 5.0);
    let up = tensor2(random(&mut rng, xs.len(), 1.0), [64, 40], &device);
    let run = |f: fn(Tensor<2>) -> Tensor<2>| {
        let x = tensor2(xs.clone(), [64, 40], &device)
            .autodiff()
            .require_grad();
        let y = f(x.clone());
        let grads = (y.clone() * up.clone().autodiff()).sum().backward();
        (to_vec(y), to_vec(x.grad(&grads).expect("grad of x")))
    };
    let (y, dx) = run(gelu_tanh);
    let (y_ref, dx_ref) = run(gelu_tanh_composed);
    let f64s = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<_>>();
    assert_all_close("gelu vs composed", &y, &f64s(y_ref), TOL);
    assert_all_close("d gelu vs composed", &dx, &f64s(dx_ref), TOL);
}

/// Forward and the three gradients of the fused GELU + LayerNorm on a `[rows, cols]` input, with
/// the gradient of `sum(up * y)`.
#[allow(clippy::type_complexity)]
fn gelu_ln_run(
    f: fn(Tensor<2>, Tensor<1>, Tensor<1>) -> Tensor<2>,
    xs: &[f32],
    g: &[f32],
    b: &[f32],
    up: &[f32],
    rows: usize,
) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let device = default_device();
    let cols = g.len();
    let x = tensor2(xs.to_vec(), [rows, cols], &device)
        .autodiff()
        .require_grad();
    let gamma = tensor2(g.to_vec(), [1, cols], &device)
        .autodiff()
        .require_grad();
    let beta = tensor2(b.to_vec(), [1, cols], &device)
        .autodiff()
        .require_grad();
    let y = f(
        x.clone(),
        gamma.clone().reshape([cols]),
        beta.clone().reshape([cols]),
    );
    let grads = (y.clone() * tensor2(up.to_vec(), [rows, cols], &device).autodiff())
        .sum()
        .backward();
    (
        to_vec(y),
        to_vec(x.grad(&grads).expect("grad of x")),
        to_vec(gamma.grad(&grads).expect("grad of gamma")),
        to_vec(beta.grad(&grads).expect("grad of beta")),
    )
}

#[test]
fn gelu_layer_norm_forward_and_gradients_match_f64() {
    let mut rng = Rng::new(3);
    for (rows, cols) in [(5, 37), (2, 256), (1, 1), (3, 17)] {
        let xs = random(&mut rng, rows * cols, 4.0);
        let g: Vec<f32> = (0..cols).map(|_| 1.0 + rng.symmetric(0.5)).collect();
        let b = random(&mut rng, cols, 0.5);
        let up = random(&mut rng, rows * cols, 1.0);
        let (y, dx, dg, db) = gelu_ln_run(gelu_layer_norm, &xs, &g, &b, &up, rows);
        let f = |v: &[f32]| v.iter().map(|&a| a as f64).collect::<Vec<_>>();
        let (gf, bf) = (f(&g), f(&b));
        let (mut y_ref, mut dx_ref) = (vec![], vec![]);
        let (mut dg_ref, mut db_ref) = (vec![0.0; cols], vec![0.0; cols]);
        for r in 0..rows {
            let s = r * cols..(r + 1) * cols;
            let (y, dx, dg, db) = ref_gelu_ln(&f(&xs[s.clone()]), &gf, &bf, &f(&up[s]));
            y_ref.extend(y);
            dx_ref.extend(dx);
            for c in 0..cols {
                dg_ref[c] += dg[c];
                db_ref[c] += db[c];
            }
        }
        let tag = format!("{rows}x{cols}");
        assert_all_close(&format!("y {tag}"), &y, &y_ref, TOL);
        assert_all_close(&format!("dx {tag}"), &dx, &dx_ref, TOL);
        assert_all_close(&format!("dgamma {tag}"), &dg, &dg_ref, TOL);
        assert_all_close(&format!("dbeta {tag}"), &db, &db_ref, TOL);
    }
}

/// The fused GELU + LayerNorm against the composed burn ops on random `[rows, cols]` inputs:
/// output and the three gradients. Returns the input and upstream gradient it used.
fn gelu_layer_norm_matches_composed(seed: u64, rows: usize, cols: usize) -> (Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(seed);
    let xs = random(&mut rng, rows * cols, 3.0);
    let g: Vec<f32> = (0..cols).map(|_| 1.0 + rng.symmetric(0.5)).collect();
    let b = random(&mut rng, cols, 0.5);
    let up = random(&mut rng, rows * cols, 1.0);
    let got = gelu_ln_run(gelu_layer_norm, &xs, &g, &b, &up, rows);
    let want = gelu_ln_run(gelu_layer_norm_composed, &xs, &g, &b, &up, rows);
    let f = |v: &[f32]| v.iter().map(|&a| a as f64).collect::<Vec<_>>();
    assert_all_close("y", &got.0, &f(&want.0), TOL);
    assert_all_close("dx", &got.1, &f(&want.1), TOL);
    assert_all_close("dgamma", &got.2, &f(&want.2), TOL);
    assert_all_close("dbeta", &got.3, &f(&want.3), TOL);
    (xs, up)
}

#[test]
fn gelu_layer_norm_matches_the_composed_burn_ops_and_their_autodiff() {
    gelu_layer_norm_matches_composed(4, 64, 96);
}

#[test]
fn fused_ops_take_untracked_and_non_contiguous_inputs() {
    let device = default_device();
    let mut rng = Rng::new(5);
    let (rows, cols) = (6, 10);
    let xs = random(&mut rng, rows * cols, 3.0);
    let g = tensor2(random(&mut rng, cols, 1.0), [1, cols], &device).reshape([cols]);
    let b = tensor2(random(&mut rng, cols, 1.0), [1, cols], &device).reshape([cols]);
    // A transposed view: not contiguous in memory.
    let xt = tensor2(xs.clone(), [cols, rows], &device).transpose();
    let dense = tensor2(to_vec(xt.clone()), [rows, cols], &device);
    let f = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<_>>();
    assert_all_close(
        "gelu of a view",
        &to_vec(gelu_tanh(xt.clone())),
        &f(to_vec(gelu_tanh_composed(dense.clone()))),
        TOL,
    );
    assert_all_close(
        "gelu + ln of a view",
        &to_vec(gelu_layer_norm(xt, g.clone(), b.clone())),
        &f(to_vec(gelu_layer_norm_composed(
            dense.clone(),
            g.clone(),
            b.clone(),
        ))),
        TOL,
    );

    // Autodiff input whose gamma and beta are constants: only x gets a gradient, the one the
    // composed ops give.
    let grad_x = |f: fn(Tensor<2>, Tensor<1>, Tensor<1>) -> Tensor<2>| {
        let x = dense.clone().autodiff().require_grad();
        let y = f(x.clone(), g.clone().autodiff(), b.clone().autodiff());
        let grads = y.square().sum().backward();
        to_vec(x.grad(&grads).expect("grad of x"))
    };
    assert_all_close(
        "dx with constant gamma, beta",
        &grad_x(gelu_layer_norm),
        &f(grad_x(gelu_layer_norm_composed)),
        TOL,
    );
}

#[test]
fn inputs_split_over_two_workers_match_the_composed_ops() {
    // 300 x 160 = 48,000 values: above the size from which the fused ops split rows over
    // rayon's workers, run in a pool of exactly two so that the split happens on any machine.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a two-thread pool");
    pool.install(|| {
        let (rows, cols) = (300, 160);
        let (xs, up) = gelu_layer_norm_matches_composed(6, rows, cols);

        let device = default_device();
        let x = tensor2(xs.clone(), [rows, cols], &device)
            .autodiff()
            .require_grad();
        let y = gelu_tanh(x.clone());
        let grads = (y.clone() * tensor2(up.clone(), [rows, cols], &device).autodiff())
            .sum()
            .backward();
        let want_y: Vec<f64> = xs.iter().map(|&v| gelu(v as f64)).collect();
        let want_dx: Vec<f64> = xs
            .iter()
            .zip(&up)
            .map(|(&v, &u)| u as f64 * gelu_slope(v as f64))
            .collect();
        assert_all_close("gelu", &to_vec(y), &want_y, TOL);
        assert_all_close("d gelu", &to_vec(x.grad(&grads).unwrap()), &want_dx, TOL);
    });
}

/// optax's Adam (b1 0.9, b2 0.999, eps 1e-8) in f64 on one tensor: returns `(p, m, v)` after the
/// updates with gradients `grads[t] * scales[t]`.
fn ref_adam(
    p: &[f32],
    grads: &[Vec<f32>],
    scales: &[f64],
    lr: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut p: Vec<f64> = p.iter().map(|&v| v as f64).collect();
    let (mut m, mut v) = (vec![0.0; p.len()], vec![0.0; p.len()]);
    for (t, (g, &s)) in grads.iter().zip(scales).enumerate() {
        let t = t as i32 + 1;
        for i in 0..p.len() {
            let g = g[i] as f64 * s;
            m[i] = 0.9 * m[i] + 0.1 * g;
            v[i] = 0.999 * v[i] + 0.001 * g * g;
            let mhat = m[i] / (1.0 - 0.9f64.powi(t));
            let vhat = v[i] / (1.0 - 0.999f64.powi(t));
            p[i] -= lr * mhat / (vhat.sqrt() + 1e-8);
        }
    }
    (p, m, v)
}

#[test]
fn adam_fused_and_composed_match_f64_optax() {
    // 200 x 200 is above the size from which the fused update splits over rayon's workers; a
    // two-thread pool makes the split happen on any machine.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a two-thread pool");
    for shape in [[7, 9], [200, 200]] {
        pool.install(|| adam_matches_f64_optax(shape));
    }
}

fn adam_matches_f64_optax(shape: [usize; 2]) {
    use lavl_trainer::fused::AdamStep;
    use lavl_trainer::nn::{Adam, adam_composed};
    let device = default_device();
    let mut rng = Rng::new(7);
    let n = shape[0] * shape[1];
    let p0 = random(&mut rng, n, 1.0);
    let grads: Vec<Vec<f32>> = (0..4).map(|_| random(&mut rng, n, 2.0)).collect();
    // Steps 2 and 4 are clipped (scale < 1); None on the others.
    let scales = [None, Some(0.25), None, Some(0.5)];
    let lr = 3e-3;
    let (want_p, want_m, want_v) = ref_adam(
        &p0,
        &grads,
        &scales.map(|s: Option<f64>| s.unwrap_or(1.0)),
        lr,
    );

    let params = vec![tensor2(p0.clone(), shape, &device)];
    let mut adam = Adam::new(lr, &params);
    let mut fused_p = params.clone();
    // The composed path on the same values, step by step.
    let (mut cp, mut cm, mut cv) = (
        params[0].clone(),
        params[0].zeros_like(),
        params[0].zeros_like(),
    );
    for (t, (g, s)) in grads.iter().zip(scales).enumerate() {
        let g = tensor2(g.clone(), shape, &device);
        let scale = s.map(|s| tensor2(vec![s as f32], [1, 1], &device));
        assert!(fused::applies(&g), "flex parameters take the fused update");
        fused_p = adam.step(&fused_p, vec![g.clone()], scale.as_ref());
        let t = t as i32 + 1;
        let step = AdamStep {
            lr,
            b1: 0.9,
            b2: 0.999,
            eps: 1e-8,
            c1: 1.0 / (1.0 - 0.9f64.powi(t)),
            c2: 1.0 / (1.0 - 0.999f64.powi(t)),
        };
        let g = match scale {
            Some(s) => g * s,
            None => g,
        };
        [cp, cm, cv] = adam_composed(cp, g, cm, cv, step);
    }
    // Adam's update is lr-sized per step: errors relative to the parameter scale.
    let tol = 1e-6;
    assert_all_close("fused p", &to_vec(fused_p[0].clone()), &want_p, tol);
    assert_all_close("fused m", &to_vec(adam.m[0].clone()), &want_m, tol);
    assert_all_close("fused v", &to_vec(adam.v[0].clone()), &want_v, tol);
    assert_all_close("composed p", &to_vec(cp), &want_p, tol);
    assert_all_close("composed m", &to_vec(cm), &want_m, tol);
    assert_all_close("composed v", &to_vec(cv), &want_v, tol);
    assert_eq!(adam.count, 4);
}

#[test]
fn polyak_matches_f64_on_both_paths() {
    let device = default_device();
    let mut rng = Rng::new(8);
    // 200 x 200: also above the size from which the fused op splits over rayon's workers.
    for (rows, cols) in [(3, 5), (200, 200)] {
        let t0 = random(&mut rng, rows * cols, 1.0);
        let o = random(&mut rng, rows * cols, 1.0);
        let tau = 0.005;
        let want: Vec<f64> = t0
            .iter()
            .zip(&o)
            .map(|(&t, &o)| tau * o as f64 + (1.0 - tau) * t as f64)
            .collect();
        let mut target = vec![tensor2(t0.clone(), [rows, cols], &device)];
        let online = vec![tensor2(o.clone(), [rows, cols], &device)];
        lavl_trainer::nn::polyak(&mut target, &online, tau);
        assert_all_close("polyak", &to_vec(target[0].clone()), &want, 1e-6);
    }
}
