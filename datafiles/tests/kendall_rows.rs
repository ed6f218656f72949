//! Kendall order consistency on hand-computed cases, and the rows-with-goals contract.

use lavl_datafiles::kendall::{Summary, order_consistency, summarise};
use lavl_datafiles::npy::{self, Array, Data};
use lavl_datafiles::rows::RowsWithGoals;

#[test]
fn kendall_matches_hand_computed_values() {
    assert_eq!(order_consistency(&[0.0, 1.0, 2.0, 3.0]), Some(1.0));
    assert_eq!(order_consistency(&[3.0, 2.0, 1.0, 0.0]), Some(0.0));
    // (0,1) and (0,2) increase, (1,2) does not: 2 of 3 pairs.
    assert_eq!(order_consistency(&[0.0, 2.0, 1.0]), Some(2.0 / 3.0));
    assert_eq!(
        order_consistency(&[1.0, 1.0]),
        Some(0.0),
        "ties do not increase"
    );
    assert_eq!(order_consistency(&[1.0]), None);
    assert_eq!(order_consistency(&[]), None);
}

#[test]
fn summary_counts_successful_episodes_with_a_pair() {
    // Episodes: [0,1,2] (1.0), [5] (one state: left out), [2,1] (0.0), [0,1] failed.
    let v = [0.0, 1.0, 2.0, 5.0, 2.0, 1.0, 0.0, 1.0];
    let s = summarise(&v, &[0, 3, 4, 6, 8], &[true, true, true, false]).unwrap();
    assert_eq!(
        s,
        Summary {
            mean: 0.5,
            std: 0.5,
            min: 0.0,
            max: 1.0,
            episodes: 2
        }
    );
    assert_eq!(summarise(&v, &[0, 8], &[false]), None);
}

fn write(dir: &std::path::Path, name: &str, arrays: &[(&str, &Array)]) -> std::path::PathBuf {
    let p = dir.join(name);
    npy::write_npz(&p, arrays).unwrap();
    p
}

#[test]
fn reads_states_and_trajectories_files() {
    let dir = tempfile::tempdir().unwrap();
    let obs = Array::f32_2d(2, 3, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    let goal = Array::vector(Data::F64(vec![7.0, 8.0, 9.0]));
    let states = write(
        dir.path(),
        "s.npz",
        &[("observations", &obs), ("goal", &goal)],
    );
    let r = RowsWithGoals::read(&states, 3).unwrap();
    assert_eq!((r.len(), r.per_row_goals()), (2, false));
    assert_eq!(r.observation(1), [3.0, 4.0, 5.0]);
    assert_eq!(r.goal(1), [7.0, 8.0, 9.0]);

    let goals = Array::f32_2d(2, 3, vec![1.0; 6]);
    let traj = write(
        dir.path(),
        "t.npz",
        &[("observations", &obs), ("goals", &goals), ("goal", &goal)],
    );
    let r = RowsWithGoals::read(&traj, 3).unwrap();
    assert!(r.per_row_goals(), "`goals` wins over `goal`");
    assert_eq!(r.goal(1), [1.0; 3]);
}

#[test]
fn rejects_bad_rows_files_naming_the_array() {
    let dir = tempfile::tempdir().unwrap();
    let obs = Array::f32_2d(2, 3, vec![0.0; 6]);
    let cases: Vec<(Vec<(&str, Array)>, &str)> = vec![
        (
            vec![("observations", obs.clone())],
            "array `goals/goal`: expected `goals` [n, D]",
        ),
        (
            vec![
                ("observations", Array::f32_2d(3, 2, vec![0.0; 6])),
                ("goal", Array::vector(Data::F32(vec![0.0; 3]))),
            ],
            "array `observations`: expected shape [n, 3] (the model's obs_dim), found shape [3, 2]",
        ),
        (
            vec![
                ("observations", obs.clone()),
                ("goal", Array::vector(Data::F32(vec![0.0; 2]))),
            ],
            "array `goal`: expected shape [3] (the model's obs_dim), found shape [2]",
        ),
        (
            vec![
                ("observations", obs.clone()),
                ("goals", Array::f32_2d(1, 3, vec![0.0; 3])),
            ],
            "array `goals`: expected shape [2, 3] (one goal per observation row), found shape [1, 3]",
        ),
        (
            vec![
                (
                    "observations",
                    Array::f32_2d(2, 3, vec![0.0, 0.0, 0.0, 0.0, f32::NAN, 0.0]),
                ),
                ("goal", Array::vector(Data::F32(vec![0.0; 3]))),
            ],
            "array `observations`: expected finite values, found NaN at row 1",
        ),
        (
            vec![
                ("observations", obs.clone()),
                ("goal", Array::vector(Data::I64(vec![0; 3]))),
            ],
            "array `goal`: expected dtype float32 or float64, found dtype '<i8'",
        ),
    ];
    for (k, (arrays, want)) in cases.iter().enumerate() {
        let refs: Vec<(&str, &Array)> = arrays.iter().map(|(n, a)| (*n, a)).collect();
        let p = write(dir.path(), &format!("bad{k}.npz"), &refs);
        let e = RowsWithGoals::read(&p, 3).unwrap_err().to_string();
        assert!(e.contains(want), "case {k}: {e}");
    }
}
