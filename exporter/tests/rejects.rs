//! One test per way a checkpoint can be unfit for export; each checks the error names the culprit.

mod common;

use common::{Arch, Ckpt, T, name};
use lavl_exporter::{ExportError, ExportOptions, export};
use lavl_runtime::names::{Net, Param, meta};
use safetensors::Dtype;

fn ckpt() -> Ckpt {
    Ckpt::random(
        &Arch {
            hidden: vec![16, 12],
            ..Arch::antmaze_like()
        },
        11,
    )
}

fn err(c: &Ckpt, with_value: bool) -> (ExportError, String) {
    let e = export(
        &c.bytes(),
        &ExportOptions {
            with_value,
            ..Default::default()
        },
    )
    .unwrap_err();
    let msg = e.to_string();
    (e, msg)
}

#[test]
fn accepts_the_unmodified_checkpoint() {
    export(
        &ckpt().bytes(),
        &ExportOptions {
            with_value: true,
            ..Default::default()
        },
    )
    .unwrap();
}

#[test]
fn rejects_bytes_that_are_not_safetensors() {
    for bytes in [&b""[..], b"\x10\0\0\0\0\0\0\0{not json", b"LAVLBLOB"] {
        let e = export(bytes, &ExportOptions::default()).unwrap_err();
        assert!(matches!(e, ExportError::Safetensors(_)), "{e}");
    }
    let mut b = ckpt().bytes();
    b.truncate(b.len() - 3);
    let e = export(&b, &ExportOptions::default()).unwrap_err();
    assert!(matches!(e, ExportError::Safetensors(_)), "{e}");
}

#[test]
fn rejects_missing_metadata() {
    let mut c = ckpt();
    c.meta.remove(meta::ENV_ID);
    let (e, msg) = err(&c, false);
    assert!(
        matches!(e, ExportError::MissingMetadata { key: "env_id", .. }),
        "{msg}"
    );
    assert!(msg.contains("env_id"));
}

#[test]
fn rejects_wrong_naming_version() {
    let mut c = ckpt();
    c.meta.insert(meta::CHECKPOINT.into(), "9".into());
    let (_, msg) = err(&c, false);
    assert!(
        msg.contains("lavl.checkpoint") && msg.contains('9'),
        "{msg}"
    );
}

#[test]
fn rejects_unparsable_dimension() {
    let mut c = ckpt();
    c.meta.insert(meta::OBS_DIM.into(), "twenty-nine".into());
    let (e, msg) = err(&c, false);
    assert!(
        matches!(e, ExportError::BadMetadata { key: "obs_dim", .. }),
        "{msg}"
    );
    assert!(msg.contains("twenty-nine"));
}

#[test]
fn rejects_metadata_dims_that_disagree_with_tensors() {
    let mut c = ckpt();
    c.meta.insert(meta::OBS_DIM.into(), "30".into());
    let (e, msg) = err(&c, false);
    // high_actor.layers.0.weight is [58, 16] but obs 30 + goal 29 = 59 inputs.
    assert!(matches!(e, ExportError::Shape { .. }), "{msg}");
    assert!(
        msg.contains("high_actor.layers.0.weight") && msg.contains("[59, width]"),
        "{msg}"
    );
}

#[test]
fn rejects_bad_action_bounds() {
    let mut c = ckpt();
    c.meta.insert(meta::ACTION_LOW.into(), "-1,-1,-1".into());
    let (_, msg) = err(&c, false);
    assert!(
        msg.contains("action_low") && msg.contains("1 or 8"),
        "{msg}"
    );
    let mut c = ckpt();
    c.meta.insert(meta::ACTION_LOW.into(), "2".into());
    let (e, msg) = err(&c, false);
    assert!(matches!(e, ExportError::Rejected(_)), "{msg}");
    assert!(msg.contains("action"), "{msg}");
}

#[test]
fn rejects_bad_discount_and_activation() {
    let mut c = ckpt();
    c.meta.insert(meta::DISCOUNT.into(), "1.5".into());
    assert!(err(&c, false).1.contains("discount"));
    let mut c = ckpt();
    c.meta.insert(meta::ACTIVATION.into(), "relu".into());
    let (_, msg) = err(&c, false);
    assert!(msg.contains("activation") && msg.contains("relu"), "{msg}");
}

#[test]
fn rejects_overlong_env_id() {
    let mut c = ckpt();
    c.meta.insert(meta::ENV_ID.into(), "x".repeat(65));
    let (_, msg) = err(&c, false);
    assert!(
        msg.contains("env_id") && msg.contains("at most 64 bytes"),
        "{msg}"
    );
}

#[test]
fn rejects_unknown_tensor_name() {
    let mut c = ckpt();
    let t = c
        .tensors
        .remove(&name(Net::LowActor, 0, Param::Bias))
        .unwrap();
    c.tensors.insert("low_actor.layers.0.bais".into(), t);
    let (e, msg) = err(&c, false);
    assert!(matches!(e, ExportError::UnknownTensor { .. }), "{msg}");
    assert!(msg.contains("low_actor.layers.0.bais"));
}

#[test]
fn rejects_non_f32_dtype() {
    let mut c = ckpt();
    let key = name(Net::HighActor, 1, Param::Bias);
    let t = &c.tensors[&key];
    let f64_bytes: Vec<u8> = t
        .values()
        .iter()
        .flat_map(|&v| (v as f64).to_le_bytes())
        .collect();
    c.tensors.insert(
        key.clone(),
        T {
            dtype: Dtype::F64,
            shape: t.shape.clone(),
            bytes: f64_bytes,
        },
    );
    let (e, msg) = err(&c, false);
    assert!(matches!(e, ExportError::Dtype { .. }), "{msg}");
    assert!(msg.contains(&key) && msg.contains("F64"), "{msg}");
}

#[test]
fn rejects_wrong_bias_shape() {
    let mut c = ckpt();
    let key = name(Net::LowActor, 1, Param::Bias);
    c.tensors.insert(key.clone(), T::f32(vec![13], &[0.0; 13]));
    let (_, msg) = err(&c, false);
    assert!(
        msg.contains(&key) && msg.contains("[12]") && msg.contains("[13]"),
        "{msg}"
    );
}

#[test]
fn rejects_transposed_weight() {
    let mut c = ckpt();
    let key = name(Net::LowActor, 0, Param::Weight);
    let v = c.tensors[&key].values();
    c.tensors.insert(key.clone(), T::f32(vec![16, 39], &v));
    let (_, msg) = err(&c, false);
    assert!(
        msg.contains(&key) && msg.contains("[39, width]") && msg.contains("[16, 39]"),
        "{msg}"
    );
}

#[test]
fn rejects_missing_bias() {
    let mut c = ckpt();
    c.tensors.remove(&name(Net::HighActor, 2, Param::Bias));
    let (e, msg) = err(&c, false);
    assert!(matches!(e, ExportError::MissingTensor { .. }), "{msg}");
    assert!(msg.contains("high_actor.layers.2.bias"), "{msg}");
}

#[test]
fn rejects_gap_in_layer_indices() {
    let mut c = ckpt();
    c.tensors.remove(&name(Net::LowActor, 1, Param::Weight));
    c.tensors.remove(&name(Net::LowActor, 1, Param::Bias));
    let (_, msg) = err(&c, false);
    assert!(
        msg.contains("low_actor.layers.1.weight") && msg.contains("contiguous"),
        "{msg}"
    );
}

#[test]
fn rejects_unpaired_layer_norm() {
    let mut c = ckpt();
    c.tensors.remove(&name(Net::ValueState, 0, Param::LnBeta));
    let (_, msg) = err(&c, true);
    assert!(
        msg.contains("value_state.layers.0.ln.beta") && msg.contains("pairs"),
        "{msg}"
    );
}

#[test]
fn rejects_layer_norm_on_some_hidden_layers_only() {
    let mut c = ckpt();
    c.tensors.remove(&name(Net::Rep, 1, Param::LnGamma));
    c.tensors.remove(&name(Net::Rep, 1, Param::LnBeta));
    let (e, msg) = err(&c, true);
    assert!(
        matches!(e, ExportError::Network { net: Net::Rep, .. }),
        "{msg}"
    );
}

#[test]
fn rejects_layer_norm_on_output_layer() {
    let mut c = ckpt();
    c.tensors.insert(
        name(Net::HighActor, 2, Param::LnGamma),
        T::f32(vec![10], &[1.0; 10]),
    );
    c.tensors.insert(
        name(Net::HighActor, 2, Param::LnBeta),
        T::f32(vec![10], &[0.0; 10]),
    );
    let (_, msg) = err(&c, false);
    assert!(
        msg.contains("high_actor") && msg.contains("output layer 2"),
        "{msg}"
    );
}

#[test]
fn rejects_non_finite_weight() {
    let mut c = ckpt();
    let key = name(Net::LowActor, 1, Param::Weight);
    let mut v = c.tensors[&key].values();
    v[5] = f32::NAN;
    let shape = c.tensors[&key].shape.clone();
    c.tensors.insert(key.clone(), T::f32(shape, &v));
    let (e, msg) = err(&c, false);
    assert!(
        matches!(e, ExportError::NonFinite { index: 5, .. }),
        "{msg}"
    );
    assert!(msg.contains(&key));
}

#[test]
fn rejects_with_value_when_value_nets_are_absent() {
    let mut c = ckpt();
    c.tensors.retain(|k, _| !k.starts_with("value_goal."));
    let (_, msg) = err(&c, true);
    assert!(
        msg.contains("value_goal.layers.0.weight") && msg.contains("--with-value"),
        "{msg}"
    );
    // Without the flag the policy still exports.
    export(&c.bytes(), &ExportOptions::default()).unwrap();
}

#[test]
fn rejects_checkpoint_without_a_policy() {
    let mut c = ckpt();
    c.tensors
        .retain(|k, _| !k.starts_with("high_actor.") && !k.starts_with("low_actor."));
    let (e, msg) = err(&c, true);
    assert!(matches!(e, ExportError::Rejected(_)), "{msg}");
    assert!(msg.contains("actor"), "{msg}");
}

fn with_obs_norm(mean: &[f32], std: &[f32]) -> Ckpt {
    use lavl_runtime::names::obs_norm;
    let mut c = ckpt();
    c.tensors
        .insert(obs_norm::MEAN.into(), T::f32(vec![mean.len()], mean));
    c.tensors
        .insert(obs_norm::STD.into(), T::f32(vec![std.len()], std));
    c
}

#[test]
fn accepts_a_checkpoint_with_observation_standardisation() {
    let c = with_obs_norm(&[0.5; 29], &[2.0; 29]);
    export(&c.bytes(), &ExportOptions::default()).unwrap();
}

#[test]
fn rejects_obs_norm_mean_without_std() {
    let mut c = with_obs_norm(&[0.5; 29], &[2.0; 29]);
    c.tensors.remove("obs_norm.std");
    let (e, msg) = err(&c, false);
    assert!(matches!(e, ExportError::ObsNorm { .. }), "{msg}");
    assert!(
        msg.contains("obs_norm.std") && msg.contains("missing") && msg.contains("obs_norm.mean"),
        "{msg}"
    );
}

#[test]
fn rejects_obs_norm_of_another_width_than_the_observation() {
    let c = with_obs_norm(&[0.5; 28], &[2.0; 28]);
    let (e, msg) = err(&c, false);
    assert!(matches!(e, ExportError::Shape { .. }), "{msg}");
    assert!(
        msg.contains("obs_norm.mean") && msg.contains("[29]") && msg.contains("[28]"),
        "{msg}"
    );
}

#[test]
fn rejects_a_non_positive_obs_norm_scale() {
    let mut std = [2.0f32; 29];
    std[4] = 0.0;
    let (e, msg) = err(&with_obs_norm(&[0.5; 29], &std), false);
    assert!(matches!(e, ExportError::ObsNorm { .. }), "{msg}");
    assert!(
        msg.contains("obs_norm.std") && msg.contains("element 4") && msg.contains("positive"),
        "{msg}"
    );
}

#[test]
fn rejects_a_non_finite_obs_norm_mean() {
    let mut mean = [0.5f32; 29];
    mean[2] = f32::NAN;
    let (e, msg) = err(&with_obs_norm(&mean, &[2.0; 29]), false);
    assert!(matches!(e, ExportError::NonFinite { .. }), "{msg}");
    assert!(
        msg.contains("obs_norm.mean") && msg.contains("element 2"),
        "{msg}"
    );
}
