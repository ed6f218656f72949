//! The runtime against an independent f64 forward pass.

mod common;

use common::{aligned, as_bytes, build, mlp_f64, normalise_f64};
use lavl_runtime::names::Net;
use lavl_runtime::random::SplitMix64;
use lavl_runtime::{Input, Kernels, Model, Policy, StepError};

/// Max abs error allowed between the f32 runtime and the f64 reference.
const TOL: f64 = 1e-5;

fn random_vec(rng: &mut SplitMix64, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| rng.uniform(-scale, scale)).collect()
}

fn concat(a: &[f32], b: &[f32]) -> Vec<f64> {
    a.iter().chain(b).map(|&v| v as f64).collect()
}

fn assert_close(what: &str, got: &[f32], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (*g as f64 - w).abs() <= TOL,
            "{what}[{i}]: runtime {g}, reference {w}"
        );
    }
}

#[test]
fn hierarchical_step_matches_reference() {
    let m = build(7, 29, 8, &[64, 48, 32], false, true);
    let words = aligned(&m.blob);
    let mut model = Model::from_bytes(as_bytes(&words, m.blob.len())).unwrap();
    assert_eq!(
        model.kernels(),
        Kernels::best(),
        "a model starts on the best kernels"
    );
    for kernels in Kernels::ALL {
        let before = model.kernels();
        if model.use_kernels(kernels) {
            assert_eq!(model.kernels(), kernels);
            hierarchical_matches(&m, &model);
        } else {
            assert_eq!(model.kernels(), before, "a refused switch changes nothing");
        }
    }
}

fn hierarchical_matches(m: &common::TestModel, model: &Model) {
    let mut policy = Policy::new(model);
    let mut rng = SplitMix64(99);
    for _ in 0..50 {
        let obs = random_vec(&mut rng, m.obs, 3.0);
        let goal = random_vec(&mut rng, m.obs, 3.0);
        let mut sub_ref = mlp_f64(m.params(Net::HighActor), &concat(&obs, &goal));
        normalise_f64(&mut sub_ref);
        let mut sub = vec![0.0; m.sub];
        policy.subgoal(&obs, &goal, &mut sub).unwrap();
        assert_close("subgoal", &sub, &sub_ref);

        let sub_f32: Vec<f32> = sub_ref.iter().map(|&v| v as f32).collect();
        let act_ref: Vec<f64> = mlp_f64(m.params(Net::LowActor), &concat(&obs, &sub_f32))
            .into_iter()
            .map(|v| v.clamp(-1.0, 1.0))
            .collect();
        let mut act = vec![0.0; m.act];
        policy.action(&obs, &sub_f32, &mut act).unwrap();
        assert_close("action", &act, &act_ref);

        let mut stepped = vec![0.0; m.act];
        policy.step(&obs, &goal, &mut stepped).unwrap();
        assert_close("step", &stepped, &act_ref);
        assert!(act_ref.iter().any(|v| v.abs() == 1.0), "clipping exercised");

        let mut w_ref = mlp_f64(m.params(Net::Rep), &concat(&goal, &[]));
        normalise_f64(&mut w_ref);
        let mut w = vec![0.0; m.sub];
        policy.encode_goal(&goal, &mut w).unwrap();
        assert_close("encode_goal", &w, &w_ref);

        let zs = mlp_f64(m.params(Net::ValueState), &concat(&obs, &[]));
        let zg = mlp_f64(m.params(Net::ValueGoal), &w_ref);
        let v_ref = -(zs
            .iter()
            .zip(&zg)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            + 1e-6)
            .sqrt();
        let v = policy.value(&obs, &goal).unwrap();
        assert!(
            (v as f64 - v_ref).abs() <= 1e-4 * v_ref.abs().max(1.0),
            "value {v} vs {v_ref}"
        );
    }
}

#[test]
fn flat_policy_matches_reference() {
    let m = build(3, 5, 3, &[32, 32], true, false);
    let mut storage = vec![0.0f32; Model::weights_len(&m.blob).unwrap()];
    let model = Model::load_into(&m.blob, &mut storage).unwrap();
    let mut policy = Policy::new(&model);
    let mut rng = SplitMix64(1);
    for _ in 0..20 {
        let obs = random_vec(&mut rng, 5, 2.0);
        let goal = random_vec(&mut rng, 5, 2.0);
        let want: Vec<f64> = mlp_f64(m.params(Net::Actor), &concat(&obs, &goal))
            .into_iter()
            .map(|v| v.clamp(-1.0, 1.0))
            .collect();
        let mut act = vec![0.0; 3];
        policy.step(&obs, &goal, &mut act).unwrap();
        assert_close("flat action", &act, &want);
    }
    let mut sub = vec![0.0; 0];
    assert_eq!(
        policy.subgoal(&[0.0; 5], &[0.0; 5], &mut sub),
        Err(StepError::MissingNetwork {
            net: Net::HighActor
        })
    );
}

#[test]
fn value_without_value_nets_is_an_error() {
    let m = build(5, 4, 2, &[16], false, false);
    let words = aligned(&m.blob);
    let model = Model::from_bytes(as_bytes(&words, m.blob.len())).unwrap();
    assert!(!model.meta().has_value);
    let mut policy = Policy::new(&model);
    assert_eq!(
        policy.value(&[0.0; 4], &[0.0; 4]),
        Err(StepError::MissingNetwork {
            net: Net::ValueState
        })
    );
    let mut w = [0.0; 10];
    assert_eq!(
        policy.encode_goal(&[0.0; 4], &mut w),
        Err(StepError::MissingNetwork { net: Net::Rep })
    );
}

#[test]
fn non_finite_inputs_never_reach_the_action() {
    let m = build(11, 4, 2, &[16, 16], false, true);
    let words = aligned(&m.blob);
    let model = Model::from_bytes(as_bytes(&words, m.blob.len())).unwrap();
    let mut policy = Policy::new(&model);
    let sentinel = [7.0f32, 7.0];
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut act = sentinel;
        let obs = [0.1, bad, 0.3, 0.4];
        assert_eq!(
            policy.step(&obs, &[0.0; 4], &mut act),
            Err(StepError::NonFinite {
                input: Input::Observation,
                index: 1
            })
        );
        assert_eq!(act, sentinel, "action untouched on error");
        let goal = [0.0, 0.0, 0.0, bad];
        assert_eq!(
            policy.step(&[0.0; 4], &goal, &mut act),
            Err(StepError::NonFinite {
                input: Input::Goal,
                index: 3
            })
        );
        assert_eq!(
            policy.value(&obs, &[0.0; 4]).unwrap_err(),
            StepError::NonFinite {
                input: Input::Observation,
                index: 1
            }
        );
    }
    // Huge but finite inputs: the output is finite (LayerNorm-free actors saturate the clip)
    // or refused, never NaN.
    let mut act = sentinel;
    match policy.step(&[3e38; 4], &[-3e38; 4], &mut act) {
        Ok(()) => assert!(act.iter().all(|v| v.is_finite() && v.abs() <= 1.0)),
        Err(e) => {
            assert!(matches!(e, StepError::NonFiniteOutput { .. }), "{e}");
            assert_eq!(act, sentinel);
        }
    }
}

#[test]
fn wrong_lengths_are_named() {
    let m = build(12, 4, 2, &[8], false, false);
    let words = aligned(&m.blob);
    let model = Model::from_bytes(as_bytes(&words, m.blob.len())).unwrap();
    let mut policy = Policy::new(&model);
    let mut act = [0.0; 2];
    let e = policy.step(&[0.0; 3], &[0.0; 4], &mut act).unwrap_err();
    assert_eq!(
        e,
        StepError::WrongLength {
            input: Input::Observation,
            expected: 4,
            found: 3
        }
    );
    assert_eq!(e.to_string(), "observation: expected length 4, found 3");
    let e = policy
        .step(&[0.0; 4], &[0.0; 4], &mut [0.0; 3])
        .unwrap_err();
    assert_eq!(
        e,
        StepError::WrongLength {
            input: Input::Output,
            expected: 2,
            found: 3
        }
    );
}

#[test]
fn replanning_every_k_steps_holds_the_subgoal() {
    let m = build(13, 4, 2, &[16], false, false);
    let words = aligned(&m.blob);
    let model = Model::from_bytes(as_bytes(&words, m.blob.len())).unwrap();
    let mut every = Policy::new(&model);
    let mut held = Policy::new(&model).with_replan_every(3);
    let mut rng = SplitMix64(5);
    let goal = random_vec(&mut rng, 4, 1.0);
    let mut planned = vec![];
    for t in 0..7 {
        let obs = random_vec(&mut rng, 4, 1.0);
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        every.step(&obs, &goal, &mut a).unwrap();
        held.step(&obs, &goal, &mut b).unwrap();
        if t % 3 == 0 {
            assert_eq!(a, b, "planning step {t} equals re-planning every step");
            planned = held.current_subgoal().to_vec();
        } else {
            assert_eq!(
                held.current_subgoal(),
                planned.as_slice(),
                "subgoal held at step {t}"
            );
            let mut want = [0.0; 2];
            let mut fresh = Policy::new(&model);
            fresh.action(&obs, &planned, &mut want).unwrap();
            assert_eq!(b, want);
        }
    }
    held.reset();
    let obs = random_vec(&mut rng, 4, 1.0);
    let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
    every.step(&obs, &goal, &mut a).unwrap();
    held.step(&obs, &goal, &mut b).unwrap();
    assert_eq!(a, b, "reset plans afresh");
}

#[test]
fn paper_sized_random_models_load() {
    for arch in [
        lavl_runtime::random::RandomArch::antmaze(),
        lavl_runtime::random::RandomArch::humanoid(),
    ] {
        let blob = arch.blob(1).unwrap();
        let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
        let model = Model::load_into(&blob, &mut storage).unwrap();
        assert_eq!(
            model.layer_widths(Net::HighActor).unwrap().as_slice(),
            &[512, 512, 512, arch.subgoal_dim]
        );
        let mut policy = Policy::new(&model);
        let mut act = vec![0.0; arch.action_dim];
        policy
            .step(&vec![0.1; arch.obs_dim], &vec![0.2; arch.obs_dim], &mut act)
            .unwrap();
        assert!(act.iter().all(|v| v.abs() <= 1.0));
    }
}

/// The antmaze policy's per-step parameters and bytes, counted by hand from its layers:
/// high actor 58 -> 512 -> 512 -> 512 -> 10, low actor 39 -> 512 -> 512 -> 512 -> 8 (obs 29,
/// goal 29, subgoal 10), no LayerNorm in the actors.
#[test]
fn step_params_and_bytes_count_the_actors() {
    use lavl_runtime::blob::DType;
    let layers = |dims: &[usize]| dims.windows(2).map(|w| (w[0], w[1])).collect::<Vec<_>>();
    let all = [
        layers(&[58, 512, 512, 512, 10]),
        layers(&[39, 512, 512, 512, 8]),
    ]
    .concat();
    let weights: usize = all.iter().map(|(i, o)| i * o).sum();
    let rows: usize = all.iter().map(|(_, o)| o).sum();
    assert_eq!((weights, rows), (1_107_456, 3_090));
    for (dtype, bytes) in [
        (DType::F32, 4 * (weights + rows)),
        (DType::F16, 2 * weights + 4 * rows),
        (DType::BF16, 2 * weights + 4 * rows),
        // Codes, one f32 scale per row, f32 biases.
        (DType::I8, weights + 4 * rows + 4 * rows),
    ] {
        let arch = lavl_runtime::random::RandomArch {
            dtype,
            ..lavl_runtime::random::RandomArch::antmaze()
        };
        let blob = arch.blob(1).unwrap();
        let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
        let model = Model::load_into(&blob, &mut storage).unwrap();
        assert_eq!(model.step_params(), weights + rows, "{dtype:?}");
        assert_eq!(model.step_bytes(), bytes, "{dtype:?}");
    }
}

/// `load_into` stores the matrices that fit the best kernel set's grouped layouts grouped
/// (`Model::grouped_matrices`); read in place, the same blob stays row-major. Every layout
/// (forced, so that each runs on any CPU), every dtype: the same actions, subgoals and values
/// bit for bit on every kernel set this CPU runs, sets switched to after loading (which read a
/// foreign layout row by row) included.
#[test]
fn grouped_storage_acts_like_the_blob_read_in_place() {
    use lavl_runtime::blob::DType;
    for dtype in [DType::F32, DType::F16, DType::BF16, DType::I8] {
        let blob = grouping_arch(dtype).blob(3).unwrap();
        let words = aligned(&blob);
        let mut in_place = Model::from_bytes(as_bytes(&words, blob.len())).unwrap();
        assert_eq!(in_place.grouped_matrices(), 0);
        for layouts in [Kernels::Avx512, Kernels::Avx2, Kernels::Generic] {
            let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
            let mut copied = Model::load_into_for(&blob, &mut storage, layouts).unwrap();
            assert_eq!(
                copied.grouped_matrices(),
                grouped_in_arch(layouts, dtype),
                "{layouts:?} {dtype:?}"
            );
            assert_same_policies(&mut in_place, &mut copied, 9, 8);
        }
        let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
        let best = Model::load_into(&blob, &mut storage).unwrap();
        assert_eq!(
            best.grouped_matrices(),
            grouped_in_arch(Kernels::best(), dtype)
        );
    }
}

/// The architecture of the grouping tests. Widths 96 and 64 take every layout (multiples of 8
/// rows and 32 inputs), and so do the 16-row latent outputs of the value networks; the first
/// layers (14, 17, 7 and 10 inputs) and the 10-row outputs (subgoal, rep) group only where the
/// layout takes row tails and a row-major rest (AVX2), the 3-row action output nowhere.
fn grouping_arch(dtype: lavl_runtime::blob::DType) -> lavl_runtime::random::RandomArch {
    lavl_runtime::random::RandomArch {
        obs_dim: 7,
        action_dim: 3,
        hidden: vec![96, 64, 64],
        dtype,
        ..lavl_runtime::random::RandomArch::pointmaze_small()
    }
}

/// Matrices of [`grouping_arch`] stored grouped for the layouts of `kernels`: 2 per actor and
/// for rep (96 -> 64, 64 -> 64) and 3 per value network (+ 64 -> 16) in AVX-512's whole 8-row
/// groups (bf16 only); AVX2 adds every network's first layer and the high actor's and rep's
/// 10-row outputs (the float dtypes), or for int8, in 64-row groups, takes the three layers of
/// 96 and 64 rows of each of the five networks.
fn grouped_in_arch(kernels: Kernels, dtype: lavl_runtime::blob::DType) -> usize {
    use lavl_runtime::blob::DType;
    match (kernels, dtype) {
        (Kernels::Avx512, DType::F16 | DType::BF16) => 2 + 2 + 2 + 3 + 3,
        (Kernels::Avx2, DType::I8) => 3 * 5,
        (Kernels::Avx2, _) => 4 + 3 + 4 + 4 + 4,
        (Kernels::AvxVnni, DType::F32 | DType::F16 | DType::BF16) => 4 + 3 + 4 + 4 + 4,
        _ => 0,
    }
}

/// `a` and `b` (the same blob, loaded two ways) give the same actions, subgoals and values bit
/// for bit on every kernel set this CPU runs, for `steps` random inputs from `seed`.
fn assert_same_policies(a: &mut Model<'_>, b: &mut Model<'_>, seed: u64, steps: usize) {
    let (obs_dim, action_dim) = (a.meta().obs_dim, a.meta().action_dim);
    let mut rng = SplitMix64(seed);
    for kernels in Kernels::ALL {
        if !a.use_kernels(kernels) || !b.use_kernels(kernels) {
            continue;
        }
        let (mut pa, mut pb) = (Policy::new(a), Policy::new(b));
        for _ in 0..steps {
            let obs = random_vec(&mut rng, obs_dim, 2.0);
            let goal = random_vec(&mut rng, obs_dim, 2.0);
            let (mut want, mut got) = (vec![0.0f32; action_dim], vec![0.0f32; action_dim]);
            pa.step(&obs, &goal, &mut want).unwrap();
            pb.step(&obs, &goal, &mut got).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "{kernels:?} action");
            assert_eq!(
                bits(pb.current_subgoal()),
                bits(pa.current_subgoal()),
                "{kernels:?} subgoal"
            );
            let (va, vb) = (
                pa.value(&obs, &goal).unwrap(),
                pb.value(&obs, &goal).unwrap(),
            );
            assert_eq!(vb.to_bits(), va.to_bits(), "{kernels:?} value");
        }
    }
}

/// A blob may point two tensors at the same bytes; a matrix that shares bytes with another
/// tensor (here the high actor's output bias, placed inside its last hidden matrix) stays
/// row-major, so rewriting it cannot change the other tensor.
#[test]
fn a_matrix_sharing_bytes_with_another_tensor_stays_row_major() {
    use lavl_runtime::blob::{self, write::assemble};
    let plain = grouping_arch(lavl_runtime::blob::DType::BF16)
        .blob(3)
        .unwrap();
    let raw = blob::parse(&plain).unwrap();
    let mut header = raw.header.clone();
    let high = header
        .nets
        .iter_mut()
        .find(|n| n.net == Net::HighActor)
        .unwrap();
    // Layer 2 is 64 x 64 (grouped when alone); layer 3 is the 10-row output.
    let inside = high.layers[2].weight.offset + 64;
    high.layers[3].bias.offset = inside;
    let blob = assemble(&header, raw.data).unwrap();
    let words = aligned(&blob);
    let mut in_place = Model::from_bytes(as_bytes(&words, blob.len())).unwrap();
    // The shared one does not group, whatever the layout (see the test above).
    for layouts in [Kernels::Avx512, Kernels::Avx2] {
        let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
        let mut copied = Model::load_into_for(&blob, &mut storage, layouts).unwrap();
        assert_eq!(
            copied.grouped_matrices(),
            grouped_in_arch(layouts, lavl_runtime::blob::DType::BF16) - 1
        );
        assert_same_policies(&mut in_place, &mut copied, 4, 4);
    }
}

#[test]
fn load_into_gives_the_same_step_at_every_storage_offset() {
    // The copy starts on a cache line whatever the storage's address (it skips up to
    // `ALIGN_SLACK` slots): each offset into one buffer must load and act bit for bit like the
    // zero-copy model.
    let m = build(11, 29, 8, &[64, 48, 32], false, true);
    let words = aligned(&m.blob);
    let reference = Model::from_bytes(as_bytes(&words, m.blob.len())).unwrap();
    let mut rng = SplitMix64(5);
    let obs = random_vec(&mut rng, 29, 2.0);
    let goal = random_vec(&mut rng, 29, 2.0);
    let mut want = [0.0f32; 8];
    Policy::new(&reference)
        .step(&obs, &goal, &mut want)
        .unwrap();
    let need = Model::weights_len(&m.blob).unwrap();
    let mut buf = vec![0.0f32; need + Model::ALIGN_SLACK];
    for offset in 0..=Model::ALIGN_SLACK {
        let model = Model::load_into(&m.blob, &mut buf[offset..offset + need]).unwrap();
        let mut got = [0.0f32; 8];
        Policy::new(&model).step(&obs, &goal, &mut got).unwrap();
        assert_eq!(
            got.map(f32::to_bits),
            want.map(f32::to_bits),
            "storage offset {offset}"
        );
    }
}
