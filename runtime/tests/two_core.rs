//! The two-core step against the single-core `Policy::step`: the same output bit for bit (each
//! row is the same dot product), the same subgoal schedule, the same errors.

mod common;

use lavl_runtime::blob::DType;
use lavl_runtime::random::{RandomArch, SplitMix64};
use lavl_runtime::two_core::{TwoCoreError, with_two_cores};
use lavl_runtime::{Input, Kernels, Model, Policy, StepError};

fn inputs(arch: &RandomArch, n: usize, seed: u64) -> Vec<(Vec<f32>, Vec<f32>)> {
    let mut rng = SplitMix64(seed);
    (0..n)
        .map(|_| {
            let o = (0..arch.obs_dim).map(|_| rng.uniform(-3.0, 3.0)).collect();
            let g = (0..arch.obs_dim).map(|_| rng.uniform(-3.0, 3.0)).collect();
            (o, g)
        })
        .collect()
}

/// Runs both over the same inputs, `replan_every` and a reset midway, on every kernel set this
/// CPU has; compares every action and subgoal bit for bit.
fn same_as_single_core(arch: &RandomArch, replan_every: u32) {
    let blob = arch.blob(11).unwrap();
    let words = common::aligned(&blob);
    let mut model = Model::from_bytes(common::as_bytes(&words, blob.len())).unwrap();
    for kernels in Kernels::ALL {
        if model.use_kernels(kernels) {
            same_on(&model, arch, replan_every);
        }
    }
}

/// A model stored grouped (forced, so on any CPU), every layout and dtype: its grouped layers
/// split on group boundaries, unevenly where the rows allow (40 rows: 24 and 16 in 8-row
/// groups (AVX-512's bf16 and AVX2's int8), 24 and 16 in 6-row ones with 4 of the 16 a row-major rest),
/// and give the row-major model's bits.
#[test]
fn grouped_storage_gives_the_single_core_bits() {
    for (layouts, dtype) in [
        (Kernels::Avx512, DType::F16),
        (Kernels::Avx512, DType::BF16),
        (Kernels::Avx2, DType::F32),
        (Kernels::Avx2, DType::F16),
        (Kernels::Avx2, DType::BF16),
        (Kernels::Avx2, DType::I8),
    ] {
        let arch = RandomArch {
            obs_dim: 7,
            action_dim: 3,
            hidden: vec![96, 64, 40],
            dtype,
            ..RandomArch::pointmaze_small()
        };
        let blob = arch.blob(13).unwrap();
        let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
        let mut model = Model::load_into_for(&blob, &mut storage, layouts).unwrap();
        assert!(model.grouped_matrices() > 0);
        let words = common::aligned(&blob);
        let mut row_major = Model::from_bytes(common::as_bytes(&words, blob.len())).unwrap();
        for kernels in Kernels::ALL {
            if !(model.use_kernels(kernels) && row_major.use_kernels(kernels)) {
                continue;
            }
            same_on(&model, &arch, 1);
            // And the grouped single-core step is the row-major one on the same kernels.
            let (mut a, mut b) = (Policy::new(&model), Policy::new(&row_major));
            for (o, g) in inputs(&arch, 8, 3) {
                let (mut x, mut y) = ([0.0f32; 3], [0.0f32; 3]);
                a.step(&o, &g, &mut x).unwrap();
                b.step(&o, &g, &mut y).unwrap();
                let what = (layouts, dtype, kernels);
                assert_eq!(x.map(f32::to_bits), y.map(f32::to_bits), "{what:?}");
            }
        }
    }
}

fn same_on(model: &Model, arch: &RandomArch, replan_every: u32) {
    let steps = inputs(arch, 40, 5);
    let mut single = Box::new(Policy::new(model).with_replan_every(replan_every));
    let expected: Vec<(Vec<f32>, Vec<f32>)> = steps
        .iter()
        .enumerate()
        .map(|(i, (o, g))| {
            if i == 17 {
                single.reset();
            }
            let mut a = vec![0.0; arch.action_dim];
            single.step(o, g, &mut a).unwrap();
            (a, single.current_subgoal().to_vec())
        })
        .collect();
    let got = with_two_cores(model, None, |p| {
        p.set_replan_every(replan_every);
        steps
            .iter()
            .enumerate()
            .map(|(i, (o, g))| {
                if i == 17 {
                    p.reset();
                }
                let mut a = vec![0.0; arch.action_dim];
                p.step(o, g, &mut a).unwrap();
                (a, p.current_subgoal().to_vec())
            })
            .collect::<Vec<_>>()
    })
    .unwrap();
    for (i, (e, g)) in expected.iter().zip(&got).enumerate() {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let k = model.kernels().name();
        assert_eq!(
            bits(&e.0),
            bits(&g.0),
            "{} {k} step {i}: action",
            arch.env_id
        );
        assert_eq!(
            bits(&e.1),
            bits(&g.1),
            "{} {k} step {i}: subgoal",
            arch.env_id
        );
    }
}

#[test]
fn antmaze_every_dtype_matches_single_core() {
    for dtype in DType::ALL {
        same_as_single_core(
            &RandomArch {
                dtype,
                ..RandomArch::antmaze()
            },
            1,
        );
    }
}

#[test]
fn humanoid_with_replanning_every_3_steps_matches_single_core() {
    same_as_single_core(&RandomArch::humanoid(), 3);
}

#[test]
fn odd_widths_and_a_flat_policy_match_single_core() {
    // Odd row counts split unevenly (65 = 33 + 32, 63 = 32 + 31); 7 rows and the
    // one-dimensional action run whole on both threads.
    let odd = RandomArch {
        hidden: vec![65, 63, 7],
        action_dim: 1,
        ..RandomArch::pointmaze_small()
    };
    same_as_single_core(&odd, 2);
    same_as_single_core(
        &RandomArch {
            flat: true,
            value: false,
            ..RandomArch::antmaze()
        },
        1,
    );
}

#[test]
fn steps_without_a_split_layer_match_single_core() {
    // Every layer narrow enough to run whole on both threads: the act-only steps between
    // plans have no layer barrier, only the one that keeps the inputs from being overwritten
    // while the helper reads them.
    let narrow = RandomArch {
        hidden: vec![32, 16],
        ..RandomArch::pointmaze_small()
    };
    same_as_single_core(&narrow, 3);
    same_as_single_core(&narrow, 1);
}

#[test]
fn bad_inputs_give_the_single_core_errors_and_leave_the_action() {
    let arch = RandomArch::pointmaze_small();
    let blob = arch.blob(2).unwrap();
    let words = common::aligned(&blob);
    let model = Model::from_bytes(common::as_bytes(&words, blob.len())).unwrap();
    with_two_cores(&model, None, |p| {
        let mut a = [7.0f32; 2];
        assert_eq!(
            p.step(&[0.0, f32::NAN], &[1.0, 1.0], &mut a),
            Err(StepError::NonFinite {
                input: Input::Observation,
                index: 1
            })
        );
        assert_eq!(
            p.step(&[0.0], &[1.0, 1.0], &mut a),
            Err(StepError::WrongLength {
                input: Input::Observation,
                expected: 2,
                found: 1
            })
        );
        assert_eq!(a, [7.0, 7.0]);
        // And the threads are still in step afterwards.
        p.step(&[0.5, 0.5], &[1.0, 1.0], &mut a).unwrap();
        let mut single = Policy::new(&model);
        let mut b = [0.0f32; 2];
        single.step(&[0.5, 0.5], &[1.0, 1.0], &mut b).unwrap();
        assert_eq!(a, b);
    })
    .unwrap();
}

#[test]
fn rejects_the_same_cpu_twice_and_unknown_cpus() {
    let arch = RandomArch::pointmaze_small();
    let blob = arch.blob(2).unwrap();
    let words = common::aligned(&blob);
    let model = Model::from_bytes(common::as_bytes(&words, blob.len())).unwrap();
    let r = with_two_cores(&model, Some([0, 0]), |_| ());
    assert_eq!(r, Err(TwoCoreError::SameCpu { cpu: 0 }));
    let r = with_two_cores(&model, Some([0, 100_000]), |_| ());
    assert_eq!(r, Err(TwoCoreError::CpuUnavailable { cpu: 100_000 }));
    assert!(
        TwoCoreError::CpuUnavailable { cpu: 100_000 }
            .to_string()
            .contains("CPU 100000 is not available")
    );
}

#[test]
fn a_panicking_closure_stops_the_helper() {
    let arch = RandomArch::pointmaze_small();
    let blob = arch.blob(2).unwrap();
    let words = common::aligned(&blob);
    let model = Model::from_bytes(common::as_bytes(&words, blob.len())).unwrap();
    // Without the stop-on-unwind the scope would wait for the spinning helper forever.
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        with_two_cores(&model, None, |_| panic!("controller bug"))
    }));
    assert!(r.is_err());
}
