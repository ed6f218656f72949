//! `forward_checkpoint` on random checkpoints against an f64 re-computation from the stored
//! tensors (names and `[in, out]` layout of FORMAT.md section 1).

mod common;

use std::path::{Path, PathBuf};

use common::{RefLayer, normalize, ref_mlp};
use lavl_runtime::names::{Net, Param, TensorName};
use lavl_trainer::checkpoint::Checkpoint;
use lavl_trainer::config::AgentKind;
use lavl_trainer::{forward_checkpoint, write_random_checkpoint};

const OD: usize = 3;
const AD: usize = 2;

fn tmp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lavl-forward-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The layers of `net` read by canonical name from the checkpoint.
fn ref_net(ck: &Checkpoint, net: Net) -> Vec<RefLayer> {
    let get = |layer: usize, param: Param| {
        ck.f32s
            .get(&TensorName { net, layer, param }.to_string())
            .map(|(shape, v)| {
                (
                    shape.clone(),
                    v.iter().map(|&x| x as f64).collect::<Vec<_>>(),
                )
            })
    };
    let mut out = Vec::new();
    let mut layer = 0;
    while let Some((shape, w)) = get(layer, Param::Weight) {
        let (i, o) = (shape[0], shape[1]);
        let (_, b) = get(layer, Param::Bias).expect("bias");
        assert_eq!(b.len(), o);
        let ln = get(layer, Param::LnGamma)
            .map(|(_, g)| (g, get(layer, Param::LnBeta).expect("beta").1));
        out.push(RefLayer {
            w: (0..i).map(|r| w[r * o..(r + 1) * o].to_vec()).collect(),
            b,
            ln,
        });
        layer += 1;
    }
    assert!(!out.is_empty(), "net {net} missing");
    out
}

fn cat(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().chain(b).copied().collect()
}

fn inputs() -> Vec<([f32; OD], [f32; OD])> {
    vec![
        ([0.0, 0.0, 0.0], [1.0, 2.0, 3.0]),
        ([3.0, -2.0, 0.5], [-1.5, 0.25, 4.0]),
        ([-9.0, 12.0, 6.0], [5.0, -6.0, 1.0]),
        ([15.0, 10.0, -12.0], [0.5, 0.5, 0.5]),
    ]
}

fn check_close(what: &str, got: &[f32], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what} length");
    for (g, w) in got.iter().zip(want) {
        assert!(
            (*g as f64 - w).abs() <= 1e-5 * w.abs().max(1.0),
            "{what}: got {got:?}, want {want:?}"
        );
    }
}

fn clip(a: &[f64]) -> Vec<f64> {
    a.iter().map(|x| x.clamp(-1.0, 1.0)).collect()
}

fn check_hierarchical(agent: AgentKind) {
    let dir = tmp(agent.as_str());
    let path = dir.join("random.safetensors");
    write_random_checkpoint(&path, agent, OD, AD, &[8, 6], 11).unwrap();
    let ck = Checkpoint::read(&path).unwrap();
    let high = ref_net(&ck, Net::HighActor);
    let low = ref_net(&ck, Net::LowActor);
    let mut clipped = false;
    for (s, g) in inputs() {
        let out = forward_checkpoint(&path, &s, &g).unwrap();
        let (s64, g64): (Vec<f64>, Vec<f64>) = (
            s.iter().map(|&x| x as f64).collect(),
            g.iter().map(|&x| x as f64).collect(),
        );
        let w = normalize(&ref_mlp(&high, &cat(&s64, &g64)));
        let raw = ref_mlp(&low, &cat(&s64, &w));
        clipped |= raw.iter().any(|a| a.abs() > 1.0);
        check_close("subgoal", &out.subgoal, &w);
        check_close("action", &out.action, &clip(&raw));
        if agent == AgentKind::Lavl {
            let phi_s = ref_mlp(&ref_net(&ck, Net::ValueState), &s64);
            let phi_g = ref_mlp(
                &ref_net(&ck, Net::ValueGoal),
                &normalize(&ref_mlp(&ref_net(&ck, Net::Rep), &g64)),
            );
            let v = -(phi_s
                .iter()
                .zip(&phi_g)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                + 1e-6)
                .sqrt();
            check_close("value", &[out.value.unwrap()], &[v]);
        } else {
            assert!(out.value.is_none());
        }
    }
    assert!(clipped, "no input exercised the action clip");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lavl_forward_matches_reference_on_a_random_checkpoint() {
    check_hierarchical(AgentKind::Lavl);
}

#[test]
fn hiql_forward_matches_reference_on_a_random_checkpoint() {
    check_hierarchical(AgentKind::Hiql);
}

#[test]
fn gcivl_forward_matches_reference_on_a_random_checkpoint() {
    let dir = tmp("gcivl");
    let path = dir.join("random.safetensors");
    write_random_checkpoint(&path, AgentKind::Gcivl, OD, AD, &[8, 6], 12).unwrap();
    let ck = Checkpoint::read(&path).unwrap();
    let actor = ref_net(&ck, Net::Actor);
    for (s, g) in inputs() {
        let out = forward_checkpoint(&path, &s, &g).unwrap();
        let x: Vec<f64> = s.iter().chain(&g).map(|&v| v as f64).collect();
        check_close("action", &out.action, &clip(&ref_mlp(&actor, &x)));
        assert!(out.subgoal.is_empty() && out.value.is_none());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn random_checkpoint_has_every_model_parameter_randomised() {
    let dir = tmp("resumable");
    let path = dir.join("random.safetensors");
    let config = write_random_checkpoint(&path, AgentKind::Lavl, OD, AD, &[8, 6], 13).unwrap();
    let ck = Checkpoint::read(&path).unwrap();
    for (name, (_, v)) in &ck.f32s {
        if TensorName::parse(name).is_some() {
            // No tensor is left at a constant init (zero bias, unit LN scale).
            assert!(v.iter().any(|&x| x != v[0]), "{name} is constant");
        }
    }
    assert_eq!(ck.config(Path::new("x")).unwrap(), config);
    assert_eq!(ck.u64s["train.step"], vec![0]);
    let _ = std::fs::remove_dir_all(&dir);
}
