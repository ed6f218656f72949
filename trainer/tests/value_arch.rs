//! LAVL's value-architecture variants: each formula against hand-computed values on tiny fixed
//! inputs, each variant's wiring on random checkpoints against an f64 re-computation from the
//! stored tensors, the checkpoint names the exporter relies on, and a short training run per
//! variant that moves every value parameter.

mod common;

use std::path::PathBuf;

use burn::tensor::Tensor;
use common::{assert_close, normalize, ref_mlp, ref_net_named, union_length};
use lavl_trainer::agent::{Agent, lan_value};
use lavl_trainer::checkpoint::Checkpoint;
use lavl_trainer::config::{AgentKind, Config, ValueArch};
use lavl_trainer::nn::{tensor2, to_vec};
use lavl_trainer::rng::Rng;
use lavl_trainer::synthetic::point_line;
use lavl_trainer::train::{Trainer, default_device};
use lavl_trainer::value_arch::{
    IQE_COMPONENT_DIM, bilinear_value, dot_value, iqe_components, iqe_value, mrn_value,
};
use lavl_trainer::{ForwardModel, write_random_checkpoint_with_config};

const ALL: [ValueArch; 8] = [
    ValueArch::Lan,
    ValueArch::Mlp,
    ValueArch::Iqe,
    ValueArch::Mrn,
    ValueArch::Hilbert,
    ValueArch::Dot,
    ValueArch::Bilinear,
    ValueArch::Similarity,
];

fn t2(rows: &[&[f32]]) -> Tensor<2> {
    let c = rows[0].len();
    let v: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    tensor2(v, [rows.len(), c], &default_device())
}

fn check(what: &str, got: Tensor<2>, want: &[f64]) {
    let got = to_vec(got);
    assert_eq!(got.len(), want.len(), "{what}: {got:?}");
    for (g, w) in got.iter().zip(want) {
        assert_close(what, *g as f64, *w, 1e-6);
    }
}

#[test]
fn dot_and_bilinear_by_hand() {
    let a = t2(&[&[1.0, 2.0], &[-0.5, 4.0]]);
    let b = t2(&[&[3.0, -1.0], &[2.0, 0.25]]);
    // 1*3 + 2*(-1) = 1; -0.5*2 + 4*0.25 = 0.
    check("dot", dot_value(a.clone(), b.clone()), &[1.0, 0.0]);
    // W = [[1, 0.5], [-1, 2]]: row 1 a W = [-1, 4.5], . [3, -1] = -7.5;
    // row 2 a W = [-4.5, 7.75], . [2, 0.25] = -9 + 1.9375 = -7.0625.
    let w = t2(&[&[1.0, 0.5], &[-1.0, 2.0]]);
    check("bilinear", bilinear_value(a, w, b), &[-7.5, -7.0625]);
}

#[test]
fn metric_and_mrn_by_hand() {
    // Hilbert and LAN share the distance: -sqrt(3^2 + 4^2 + 1e-6).
    let a = t2(&[&[0.0, 0.0]]);
    let b = t2(&[&[3.0, 4.0]]);
    check("metric", lan_value(a, b), &[-(25.0f64 + 1e-6).sqrt()]);
    // Row 1: symmetric half sqrt(3^2 + 4^2) = 5, asymmetric relu(max(1 - 2, 3 - 1)) = 2 -> -7.
    // Row 2: identical first halves (floor 1e-12 -> 1e-6), x - y = (-5, -6) -> relu 0.
    let x = t2(&[&[0.0, 0.0, 1.0, 3.0], &[1.0, 1.0, 0.0, 0.0]]);
    let y = t2(&[&[3.0, 4.0, 2.0, 1.0], &[1.0, 1.0, 5.0, 6.0]]);
    check("mrn", mrn_value(x, y), &[-7.0, -1e-6]);
}

#[test]
fn iqe_components_and_maxmean_by_hand() {
    // Components of 3 coordinates; intervals [x, max(x, y)].
    // Row 1, comp 1: [0,2] u [1,3] u [5,5] = [0,3] -> 3; comp 2: [2,2] u [2,3] u [0,0.5] -> 1.5.
    // Row 2, comp 1: [0,5] u [1,2] u [4,6] = [0,6] -> 6; comp 2: [0,1] u [10,11] u [3,3.5] -> 2.5.
    let x = t2(&[
        &[0.0, 1.0, 5.0, 2.0, 2.0, 0.0],
        &[0.0, 1.0, 4.0, 0.0, 10.0, 3.0],
    ]);
    let y = t2(&[
        &[2.0, 3.0, 4.0, 1.0, 3.0, 0.5],
        &[5.0, 2.0, 6.0, 1.0, 11.0, 3.5],
    ]);
    check(
        "iqe components",
        iqe_components(x.clone(), y.clone(), 3),
        &[3.0, 1.5, 6.0, 2.5],
    );
    // Ties: [1,2] u [1,3] u [3,4] u [2,2] = [1,4] -> 3 (two starts at 1, an end and a start at
    // 3, an empty interval on an end point); [0,0.5] u [0.5,1] u [0,0] -> 1.
    let xt = t2(&[&[1.0, 1.0, 3.0, 2.0]]);
    let yt = t2(&[&[2.0, 3.0, 4.0, 1.0]]);
    check("iqe ties", iqe_components(xt, yt, 4), &[3.0]);
    let xt = t2(&[&[0.0, 0.5, 0.0]]);
    let yt = t2(&[&[0.5, 1.0, 0.0]]);
    check("iqe ties 2", iqe_components(xt, yt, 3), &[1.0]);
    // alpha = sigmoid(0) = 0.5: row 1 0.5 * 3 + 0.5 * 2.25 = 2.625; row 2 0.5 * 6 + 0.5 * 4.25.
    check(
        "iqe alpha 0.5",
        iqe_value(x.clone(), y.clone(), t2(&[&[0.0]]), 3),
        &[-2.625, -5.125],
    );
    // alpha = sigmoid(ln 3) = 0.75 weighs the mean: 0.75 * 2.25 + 0.25 * 3 = 2.4375;
    // 0.75 * 4.25 + 0.25 * 6 = 4.6875.
    check(
        "iqe alpha 0.75",
        iqe_value(x, y, t2(&[&[3.0f32.ln()]]), 3),
        &[-2.4375, -4.6875],
    );
}

#[test]
fn iqe_gradient_reaches_the_union_end_points() {
    // One component [0,2] u [1,3] u [5,5]: union [0,3], so d/dx = (-1, 0, 0), d/dy = (0, 1, 0)
    // (the empty interval's points and the covered end points get nothing).
    let x = t2(&[&[0.0, 1.0, 5.0]]).autodiff().require_grad();
    let y = t2(&[&[2.0, 3.0, 4.0]]).autodiff().require_grad();
    let d = iqe_components(x.clone(), y.clone(), 3).sum();
    let grads = d.backward();
    let gx = to_vec(x.grad(&grads).expect("grad of x"));
    let gy = to_vec(y.grad(&grads).expect("grad of y"));
    assert_eq!(gx, vec![-1.0, 0.0, 0.0]);
    assert_eq!(gy, vec![0.0, 1.0, 0.0]);
}

fn tmp(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("lavl-varch-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

fn config(arch: ValueArch) -> Config {
    let mut c = Config::defaults(AgentKind::Lavl);
    c.value_arch = arch;
    c.value_hidden = vec![8];
    c.actor_hidden = vec![8];
    c.latent_dim = 2 * IQE_COMPONENT_DIM;
    c.subgoal_dim = 4;
    c.seed = 5;
    c
}

/// V(s, g) from the stored tensors in f64, per the variant's definition.
fn reference_value(ck: &Checkpoint, arch: ValueArch, s: &[f64], g: &[f64]) -> f64 {
    let rep = |x: &[f64]| normalize(&ref_mlp(&ref_net_named(ck, "rep"), x));
    let mlp = |name: &str, x: &[f64]| ref_mlp(&ref_net_named(ck, name), x);
    let matrix = |name: &str| {
        ck.f32s[name]
            .1
            .iter()
            .map(|&v| v as f64)
            .collect::<Vec<_>>()
    };
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>();
    match arch {
        ValueArch::Lan => {
            let a = mlp("value_state", s);
            let b = mlp("value_goal", &rep(g));
            -(dist(&a, &b) + 1e-6).sqrt()
        }
        ValueArch::Dot | ValueArch::Bilinear | ValueArch::Similarity => {
            let a = mlp("train.value.state", s);
            let b = mlp("train.value.goal", &rep(g));
            if arch == ValueArch::Dot {
                a.iter().zip(&b).map(|(p, q)| p * q).sum()
            } else if arch == ValueArch::Similarity {
                let x: Vec<f64> = a.iter().chain(&b).copied().collect();
                mlp("train.value.similarity", &x)[0]
            } else {
                let w = matrix("train.value.w.layers.0.weight");
                let n = b.len();
                (0..a.len())
                    .map(|i| (0..n).map(|j| a[i] * w[i * n + j] * b[j]).sum::<f64>())
                    .sum()
            }
        }
        ValueArch::Hilbert | ValueArch::Mrn | ValueArch::Iqe => {
            let u = mlp("train.value.psi", &rep(s));
            let v = mlp("train.value.psi", &rep(g));
            match arch {
                ValueArch::Hilbert => -(dist(&u, &v) + 1e-6).sqrt(),
                ValueArch::Mrn => {
                    let h = u.len() / 2;
                    let sym = dist(&u[..h], &v[..h]).max(1e-12).sqrt();
                    let asym = u[h..]
                        .iter()
                        .zip(&v[h..])
                        .map(|(p, q)| p - q)
                        .fold(f64::NEG_INFINITY, f64::max)
                        .max(0.0);
                    -(sym + asym)
                }
                _ => {
                    let comps: Vec<f64> = u
                        .chunks(IQE_COMPONENT_DIM)
                        .zip(v.chunks(IQE_COMPONENT_DIM))
                        .map(|(a, b)| union_length(a, b))
                        .collect();
                    let logit = matrix("train.value.alpha_logit.layers.0.weight")[0];
                    let alpha = 1.0 / (1.0 + (-logit).exp());
                    let max = comps.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let mean = comps.iter().sum::<f64>() / comps.len() as f64;
                    -(alpha * mean + (1.0 - alpha) * max)
                }
            }
        }
        ValueArch::Mlp => {
            let x: Vec<f64> = s.iter().copied().chain(rep(g)).collect();
            mlp("train.value.mlp", &x)[0]
        }
    }
}

#[test]
fn every_variant_matches_its_reference_and_keeps_runtime_names_for_the_policy_only() {
    let dir = tmp("ref");
    let mut rng = Rng::new(3);
    let inputs: Vec<(Vec<f32>, Vec<f32>)> = (0..6)
        .map(|_| {
            let s = (0..3).map(|_| rng.symmetric(4.0)).collect();
            let g = (0..3).map(|_| rng.symmetric(4.0)).collect();
            (s, g)
        })
        .collect();
    for arch in ALL {
        let path = dir.join(format!("{}.safetensors", arch.as_str()));
        write_random_checkpoint_with_config(&path, &config(arch), 3, 2).unwrap();
        let ck = Checkpoint::read(&path).unwrap();
        // The exporter takes every tensor outside `train.`/`target.`: for LAN the policy and the
        // LAN value, for the other variants the policy (and rep) only.
        let runtime: Vec<&String> = ck
            .f32s
            .keys()
            .filter(|n| !n.starts_with("train.") && !n.starts_with("target."))
            .collect();
        let has_lan = runtime.iter().any(|n| n.starts_with("value_state."))
            && runtime.iter().any(|n| n.starts_with("value_goal."));
        assert_eq!(has_lan, arch == ValueArch::Lan, "{arch:?}: {runtime:?}");
        for n in &runtime {
            let net = n.split('.').next().unwrap();
            assert!(
                [
                    "high_actor",
                    "low_actor",
                    "rep",
                    "value_state",
                    "value_goal"
                ]
                .contains(&net),
                "{arch:?}: unexpected runtime tensor {n}"
            );
        }
        let model = ForwardModel::load(&path).unwrap();
        for (s, g) in &inputs {
            let got = model
                .forward(s, g)
                .unwrap()
                .value
                .expect("lavl has a value");
            let s64: Vec<f64> = s.iter().map(|&x| x as f64).collect();
            let g64: Vec<f64> = g.iter().map(|&x| x as f64).collect();
            let want = reference_value(&ck, arch, &s64, &g64);
            assert_close(&format!("{arch:?} value"), got as f64, want, 1e-5);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn initial_iqe_alpha_is_one_half_and_other_agents_refuse_variants() {
    let agent = Agent::new(config(ValueArch::Iqe), 3, 2);
    let params = agent.layout.init(&mut Rng::new(1), &default_device());
    let names = agent.layout.names();
    let i = names
        .iter()
        .position(|(n, _)| n == "train.value.alpha_logit.layers.0.weight")
        .unwrap();
    assert_eq!(to_vec(params[i].clone()), vec![0.0]);

    let mut c = Config::defaults(AgentKind::Hiql);
    c.value_arch = ValueArch::Iqe;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("value_arch") && e.contains("iqe"), "{e}");
    let mut c = config(ValueArch::Iqe);
    c.latent_dim = 12;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("latent_dim") && e.contains("12"), "{e}");
}

#[test]
fn every_variant_trains_and_moves_all_its_value_parameters() {
    for arch in ALL {
        let mut c = config(arch);
        c.batch_size = 32;
        c.steps = 5;
        c.lr = 1e-2;
        c.smoothness_weight = 10.0;
        c.log_interval = 5;
        c.checkpoint_interval = 5;
        c.val_batch_size = 0;
        let dir = tmp(&format!("train-{}", arch.as_str()));
        let data = point_line(6, 21, 5.0, 1);
        let mut t = Trainer::new(c, data, None, default_device()).unwrap();
        let before: Vec<Vec<f32>> = t.state.params.iter().map(|p| to_vec(p.clone())).collect();
        t.run(&dir, false, None).unwrap();
        let line = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
        let m: serde_json::Value = serde_json::from_str(line.lines().last().unwrap()).unwrap();
        for key in [
            "value/ivl_loss",
            "value/continuity_loss",
            "high_actor/loss",
            "low_actor/loss",
        ] {
            let v = m[key].as_f64().unwrap_or(f64::NAN);
            assert!(v.is_finite(), "{arch:?}: {key} = {v}");
        }
        // MRN and Hilbert depend on psi(phi(s)) - psi(phi(g)) only, so a shift of psi's output
        // (its last bias and, with one hidden layer, the LayerNorm shift before it) cancels:
        // those get no gradient and must stay put (up to rounding); every other value tensor must move. (IQE is
        // not invariant to a per-coordinate shift: it moves the intervals against each other.)
        let shared_psi = matches!(arch, ValueArch::Mrn | ValueArch::Hilbert);
        let names = t.agent.layout.names();
        for ((name, _), (b, a)) in names.iter().zip(before.iter().zip(&t.state.params)) {
            let a = to_vec(a.clone());
            let shift = name == "train.value.psi.layers.1.bias"
                || name == "train.value.psi.layers.0.ln.beta";
            if shared_psi && shift {
                // (the two sides' gradients cancel up to rounding)
                let moved = b
                    .iter()
                    .zip(&a)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0.0, f32::max);
                assert!(
                    moved < 1e-6,
                    "{arch:?}: {name} moved by {moved} without a gradient"
                );
            } else if name.starts_with("train.value") || name.starts_with("value_") {
                assert_ne!(b, &a, "{arch:?}: {name} did not change");
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
