//! Export a random checkpoint, load it with the runtime and compare every output with an
//! independent f64 forward pass over the checkpoint's own tensors.

mod common;

use common::{Arch, Ckpt, aligned};
use lavl_exporter::{ExportError, ExportOptions, convert, export};
use lavl_runtime::blob::DType;
use lavl_runtime::names::{Net, Param};
use lavl_runtime::random::SplitMix64;
use lavl_runtime::{Model, Policy};

/// The required bound on |runtime - f64 reference| for every output (the exporter's acceptance
/// criterion).
const TOLERANCE: f64 = 1e-5;

fn inputs(rng: &mut SplitMix64, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect()
}

fn max_err(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y).abs())
        .fold(0.0, f64::max)
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn check_outputs(ckpt: &Ckpt, model: &Model<'_>, with_value: bool) {
    check_outputs_within(ckpt, model, with_value, TOLERANCE);
}

/// Int8 layers against a reference that quantises their inputs too: an input within float
/// rounding of a code boundary lands one code apart in the f32 runtime and the f64 reference,
/// which moves a layer's output by `|w| * step`, and LayerNorm amplifies it. Worst seen here
/// 3.4e-4 (the value; subgoals 2.3e-4); a reference that did not quantise the inputs would be
/// 8.5e-4 off, so this bound also checks that the reference models what the runtime does.
const I8_TOLERANCE: f64 = 5e-4;

fn check_outputs_within(ckpt: &Ckpt, model: &Model<'_>, with_value: bool, tolerance: f64) {
    let arch = &ckpt.arch;
    let mut policy = Policy::new(model);
    let mut rng = SplitMix64(99);
    let mut worst = 0.0f64;
    let mut clipped = 0;
    for _ in 0..200 {
        let obs = inputs(&mut rng, arch.obs);
        let goal = inputs(&mut rng, arch.goal);
        let (o64, g64) = (f64s(&obs), f64s(&goal));
        let mut action = vec![0.0f32; arch.action];
        if arch.flat {
            policy.step(&obs, &goal, &mut action).unwrap();
            let want = ckpt.action(&o64, &g64);
            worst = worst.max(max_err(&action, &want));
        } else {
            let mut sub = vec![0.0f32; arch.subgoal];
            policy.subgoal(&obs, &goal, &mut sub).unwrap();
            let want_sub = ckpt.subgoal(&o64, &g64);
            worst = worst.max(max_err(&sub, &want_sub));
            // The low actor gets the reference's subgoal, so each net is checked on its own.
            let sub_ref: Vec<f32> = want_sub.iter().map(|&v| v as f32).collect();
            policy.action(&obs, &sub_ref, &mut action).unwrap();
            let want = ckpt.action(&o64, &f64s(&sub_ref));
            worst = worst.max(max_err(&action, &want));
            // step = subgoal then action.
            let mut stepped = vec![0.0f32; arch.action];
            policy.step(&obs, &goal, &mut stepped).unwrap();
            let mut chained = vec![0.0f32; arch.action];
            policy.action(&obs, &sub, &mut chained).unwrap();
            assert_eq!(stepped, chained);
        }
        let high = model.header().action_high[0];
        clipped += action.iter().filter(|a| a.abs() == high).count();
        if with_value {
            let mut phi = vec![0.0f32; arch.subgoal];
            policy.encode_goal(&goal, &mut phi).unwrap();
            worst = worst.max(max_err(&phi, &ckpt.encode_goal(&g64)));
            let v = policy.value(&obs, &goal).unwrap();
            worst = worst.max((v as f64 - ckpt.value(&o64, &g64)).abs());
        } else {
            assert!(policy.value(&obs, &goal).is_err());
        }
    }
    assert!(
        worst <= tolerance,
        "max abs error {worst:e} > {tolerance:e}"
    );
    // The random weights must exercise the clipping, or the bound check proves nothing.
    assert!(clipped > 0, "no action hit the bounds");
}

#[test]
fn hierarchical_with_value_matches_f64_reference() {
    let ckpt = Ckpt::random(&Arch::antmaze_like(), 1);
    let export = export(
        &ckpt.bytes(),
        &ExportOptions {
            with_value: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(export.training_only, 2);
    assert!(export.left_out.is_empty());
    // Zero-copy from aligned bytes.
    let words = aligned(&export.blob);
    let bytes = &bytemuck::cast_slice::<u32, u8>(&words)[..export.blob.len()];
    let model = Model::from_bytes(bytes).unwrap();
    assert_eq!(model.header().provenance.train_steps, 1000);
    check_outputs(&ckpt, &model, true);
}

#[test]
fn hierarchical_policy_only_matches_f64_reference() {
    let ckpt = Ckpt::random(&Arch::antmaze_like(), 2);
    let export = export(&ckpt.bytes(), &ExportOptions::default()).unwrap();
    assert_eq!(export.left_out.len(), 3);
    // Copied into caller storage (any alignment of the source bytes).
    let mut storage = vec![0.0f32; Model::weights_len(&export.blob).unwrap()];
    let model = Model::load_into(&export.blob, &mut storage).unwrap();
    check_outputs(&ckpt, &model, false);
}

/// Exports `ckpt` with its value networks, loads the blob into caller storage and checks every
/// output against the f64 reference.
fn exported_matches_reference_with_value(ckpt: &Ckpt) {
    let opts = ExportOptions {
        with_value: true,
        ..Default::default()
    };
    let export = export(&ckpt.bytes(), &opts).unwrap();
    let mut storage = vec![0.0f32; Model::weights_len(&export.blob).unwrap()];
    let model = Model::load_into(&export.blob, &mut storage).unwrap();
    check_outputs(ckpt, &model, true);
}

#[test]
fn flat_actor_matches_f64_reference() {
    let arch = Arch {
        flat: true,
        hidden: vec![64, 64],
        ..Arch::antmaze_like()
    };
    let ckpt = Ckpt::random(&arch, 3);
    exported_matches_reference_with_value(&ckpt);
}

#[test]
fn paper_sized_antmaze_matches_f64_reference() {
    let arch = Arch {
        hidden: vec![512, 512, 512],
        latent: 64,
        ..Arch::antmaze_like()
    };
    let mut ckpt = Ckpt::random(&arch, 4);
    // 512-wide Glorot actors give small means: narrow bounds so that clipping is exercised.
    ckpt.meta.insert("action_low".into(), "-0.05".into());
    ckpt.meta.insert("action_high".into(), "0.05".into());
    exported_matches_reference_with_value(&ckpt);
}

#[test]
fn per_dimension_action_bounds_are_applied() {
    let mut ckpt = Ckpt::random(&Arch::antmaze_like(), 5);
    let lows = "-0.1,-0.2,-0.3,-0.4,-0.5,-0.6,-0.7,-0.8";
    let highs = "0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8";
    ckpt.meta.insert("action_low".into(), lows.into());
    ckpt.meta.insert("action_high".into(), highs.into());
    let export = export(&ckpt.bytes(), &ExportOptions::default()).unwrap();
    let mut storage = vec![0.0f32; Model::weights_len(&export.blob).unwrap()];
    let model = Model::load_into(&export.blob, &mut storage).unwrap();
    assert_eq!(model.header().action_high[7], 0.8);
    let mut policy = Policy::new(&model);
    let mut rng = SplitMix64(7);
    let mut action = [0.0f32; 8];
    for _ in 0..50 {
        let (obs, goal) = (inputs(&mut rng, 29), inputs(&mut rng, 29));
        policy.step(&obs, &goal, &mut action).unwrap();
        for (i, a) in action.iter().enumerate() {
            let hi = 0.1 * (i + 1) as f32;
            assert!((-hi..=hi).contains(a), "dim {i}: {a} outside +-{hi}");
        }
    }
}

/// The checkpoint with every weight matrix replaced by the values `dtype` stores, computed here
/// independently of the writer: `half`'s rounding for f16/bf16, and symmetric int8 per output
/// row (a column of the `[in, out]` checkpoint tensor) for i8, whose layers also quantise their
/// inputs to 16 bits.
fn as_stored(ckpt: &Ckpt, dtype: DType) -> Ckpt {
    let mut c = ckpt.clone();
    c.quantise_inputs = dtype == DType::I8;
    for (name, t) in c.tensors.iter_mut() {
        if !name.ends_with(".weight") || name.starts_with("target.") {
            continue;
        }
        let v = t.values();
        let (rows, cols) = (t.shape[0], t.shape[1]);
        let stored: Vec<f32> = match dtype {
            DType::F16 => v.iter().map(|&x| half::f16::from_f32(x).to_f32()).collect(),
            DType::BF16 => v
                .iter()
                .map(|&x| half::bf16::from_f32(x).to_f32())
                .collect(),
            DType::I8 => {
                let mut out = v.clone();
                for col in 0..cols {
                    let max = (0..rows)
                        .map(|r| v[r * cols + col].abs())
                        .fold(0.0f32, f32::max);
                    let scale = if max > 0.0 { max / 127.0 } else { 1.0 };
                    for r in 0..rows {
                        out[r * cols + col] = (v[r * cols + col] / scale).round() * scale;
                    }
                }
                out
            }
            DType::F32 => v,
        };
        *t = common::T::f32(t.shape.clone(), &stored);
    }
    c
}

#[test]
fn reduced_precision_exports_match_f64_reference_on_stored_values() {
    let ckpt = Ckpt::random(&Arch::antmaze_like(), 6);
    for dtype in [DType::F16, DType::BF16, DType::I8] {
        let opts = ExportOptions {
            with_value: true,
            dtype,
        };
        let export = export(&ckpt.bytes(), &opts).unwrap();
        let f32_len = export_len(&ckpt, DType::F32);
        assert!(
            export.blob.len() < f32_len * 3 / 4,
            "{dtype}: {} bytes",
            export.blob.len()
        );
        let mut storage = vec![0.0f32; Model::weights_len(&export.blob).unwrap()];
        let model = Model::load_into(&export.blob, &mut storage).unwrap();
        let tolerance = if dtype == DType::I8 {
            I8_TOLERANCE
        } else {
            TOLERANCE
        };
        check_outputs_within(&as_stored(&ckpt, dtype), &model, true, tolerance);
    }
}

fn export_len(ckpt: &Ckpt, dtype: DType) -> usize {
    let opts = ExportOptions {
        with_value: true,
        dtype,
    };
    export(&ckpt.bytes(), &opts).unwrap().blob.len()
}

#[test]
fn f16_export_refuses_weights_beyond_its_range() {
    let mut ckpt = Ckpt::random(&Arch::antmaze_like(), 7);
    let key = common::name(Net::LowActor, 1, Param::Weight);
    let mut v = ckpt.tensors[&key].values();
    v[3] = 70000.0;
    let shape = ckpt.tensors[&key].shape.clone();
    ckpt.tensors.insert(key, common::T::f32(shape, &v));
    let opts = ExportOptions {
        with_value: false,
        dtype: DType::F16,
    };
    let msg = export(&ckpt.bytes(), &opts).unwrap_err().to_string();
    assert!(
        msg.contains("low_actor layer 1") && msg.contains("70000"),
        "{msg}"
    );
}

#[test]
fn converting_the_f32_blob_equals_exporting_the_checkpoint() {
    let ckpt = Ckpt::random(&Arch::antmaze_like(), 8);
    let opts = |dtype| ExportOptions {
        with_value: true,
        dtype,
    };
    let f32_blob = export(&ckpt.bytes(), &opts(DType::F32)).unwrap().blob;
    for dtype in DType::ALL {
        let direct = export(&ckpt.bytes(), &opts(dtype)).unwrap().blob;
        assert_eq!(convert(&f32_blob, dtype).unwrap(), direct, "{dtype}");
    }
}

#[test]
fn converting_rejects_reduced_precision_and_broken_sources() {
    let ckpt = Ckpt::random(&Arch::antmaze_like(), 9);
    let opts = ExportOptions {
        with_value: false,
        dtype: DType::I8,
    };
    let i8_blob = export(&ckpt.bytes(), &opts).unwrap().blob;
    let err = convert(&i8_blob, DType::F16).unwrap_err();
    assert!(
        matches!(
            err,
            ExportError::SourceDtype {
                layer: 0,
                found: DType::I8,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("expected F32"), "{err}");
    let err = convert(&i8_blob[..i8_blob.len() - 3], DType::F16).unwrap_err();
    assert!(matches!(err, ExportError::Source(_)), "{err}");
}

/// `obs_norm.mean` / `obs_norm.std` of `dim` coordinates away from the identity.
fn obs_norm(rng: &mut SplitMix64, dim: usize) -> (Vec<f32>, Vec<f32>) {
    let mean = (0..dim).map(|_| rng.uniform(-2.0, 2.0)).collect();
    let std = (0..dim).map(|_| rng.uniform(0.5, 2.0)).collect();
    (mean, std)
}

fn standardised(x: &[f32], mean: &[f32], std: &[f32]) -> Vec<f64> {
    x.iter()
        .zip(mean)
        .zip(std)
        .map(|((&x, &m), &s)| (x as f64 - m as f64) / s as f64)
        .collect()
}

#[test]
fn observation_standardisation_is_folded_into_the_first_layers() {
    use common::T;
    use lavl_runtime::names::obs_norm as names;
    // Goals of xy only (goal_dims = 2): goal coordinates take the observation's first scales.
    for flat in [false, true] {
        let arch = Arch {
            goal: 2,
            flat,
            ..Arch::antmaze_like()
        };
        let mut ckpt = Ckpt::random(&arch, 8);
        let mut rng = SplitMix64(81);
        let (mean, std) = obs_norm(&mut rng, arch.obs);
        ckpt.tensors
            .insert(names::MEAN.into(), T::f32(vec![arch.obs], &mean));
        ckpt.tensors
            .insert(names::STD.into(), T::f32(vec![arch.obs], &std));
        let blob = export(
            &ckpt.bytes(),
            &ExportOptions {
                with_value: true,
                ..Default::default()
            },
        )
        .unwrap()
        .blob;
        let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
        let model = Model::load_into(&blob, &mut storage).unwrap();
        let mut policy = Policy::new(&model);
        let mut worst = 0.0f64;
        for _ in 0..100 {
            let obs = inputs(&mut rng, arch.obs);
            let goal = inputs(&mut rng, arch.goal);
            // The reference reads the checkpoint's layers on standardised inputs.
            let o = standardised(&obs, &mean, &std);
            let g = standardised(&goal, &mean, &std);
            let mut action = vec![0.0f32; arch.action];
            if flat {
                policy.step(&obs, &goal, &mut action).unwrap();
                worst = worst.max(max_err(&action, &ckpt.action(&o, &g)));
            } else {
                let mut sub = vec![0.0f32; arch.subgoal];
                policy.subgoal(&obs, &goal, &mut sub).unwrap();
                worst = worst.max(max_err(&sub, &ckpt.subgoal(&o, &g)));
                // The subgoal is the network's own output: not standardised.
                policy.action(&obs, &sub, &mut action).unwrap();
                worst = worst.max(max_err(&action, &ckpt.action(&o, &f64s(&sub))));
            }
            let mut phi = vec![0.0f32; arch.subgoal];
            policy.encode_goal(&goal, &mut phi).unwrap();
            worst = worst.max(max_err(&phi, &ckpt.encode_goal(&g)));
            let v = policy.value(&obs, &goal).unwrap();
            worst = worst.max((v as f64 - ckpt.value(&o, &g)).abs());
        }
        assert!(worst <= TOLERANCE, "flat {flat}: max abs error {worst:e}");
    }
}
