//! Observation standardisation (`normalize_obs`) against hand-computed statistics.

use std::path::Path;

use lavl_trainer::data::{Dataset, ObsNorm};

fn dataset(obs: &[[f32; 3]]) -> Dataset {
    let n = obs.len();
    Dataset::from_arrays(
        Path::new("test"),
        obs.iter().flatten().copied().collect(),
        3,
        vec![0.0; n],
        1,
        (0..n).map(|i| i + 1 == n).collect(),
    )
    .unwrap()
}

#[test]
fn statistics_are_the_population_mean_and_deviation_of_every_row() {
    // x: 0, 2, 4, 6 (mean 3, var 5); y: 1, 1, 1, 5 (mean 2, var 3); z constant 7.
    let d = dataset(&[
        [0.0, 1.0, 7.0],
        [2.0, 1.0, 7.0],
        [4.0, 1.0, 7.0],
        [6.0, 5.0, 7.0],
    ]);
    let n = ObsNorm::of(&d, false);
    assert_eq!(n.mean, vec![3.0, 2.0, 7.0]);
    let want = [5f32.sqrt(), 3f32.sqrt(), ObsNorm::MIN_STD as f32];
    for (s, w) in n.std.iter().zip(want) {
        assert!((s - w).abs() < 1e-6, "{:?}", n.std);
    }
    // Shared xy: one scale, the root of the mean variance (5 + 3) / 2 = 4.
    let shared = ObsNorm::of(&d, true);
    assert_eq!(shared.mean, n.mean);
    assert_eq!(&shared.std[..2], &[2.0, 2.0]);
    assert_eq!(shared.std[2], n.std[2]);
}

#[test]
fn apply_standardises_rows_and_goal_prefixes() {
    let n = ObsNorm {
        mean: vec![1.0, -2.0, 3.0],
        std: vec![2.0, 4.0, 0.5],
    };
    let mut obs = vec![3.0, 2.0, 4.0, 1.0, -2.0, 3.0];
    n.apply(&mut obs, 3);
    assert_eq!(obs, vec![1.0, 1.0, 2.0, 0.0, 0.0, 0.0]);
    // A goal of the first two coordinates uses their statistics.
    let mut goals = vec![5.0, -6.0, -1.0, 2.0];
    n.apply(&mut goals, 2);
    assert_eq!(goals, vec![2.0, -1.0, -1.0, 1.0]);
    let mut same = vec![0.5, 7.0];
    ObsNorm::identity(2).apply(&mut same, 2);
    assert_eq!(same, vec![0.5, 7.0]);
}
