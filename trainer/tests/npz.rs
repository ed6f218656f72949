//! Dataset loading: compact semantics and one test per rejected case.

mod common;

use common::{Arr, write_npz};
use lavl_trainer::TrainerError;
use lavl_trainer::data::Dataset;

/// Two episodes of 3 and 4 rows, obs 2, action 1.
fn good_arrays() -> (Vec<f32>, Vec<f32>, Vec<bool>) {
    let obs: Vec<f32> = (0..14).map(|v| v as f32).collect();
    let act: Vec<f32> = (0..7).map(|v| v as f32 * 0.1).collect();
    let term = vec![false, false, true, false, false, false, true];
    (obs, act, term)
}

fn write_with(dir: &tempdir::Dir, arrays: Vec<Arr<'_>>) -> std::path::PathBuf {
    let p = dir.path().join("d.npz");
    write_npz(&p, arrays);
    p
}

mod tempdir {
    pub struct Dir(std::path::PathBuf);
    impl Dir {
        pub fn new(tag: &str) -> Dir {
            let p = std::env::temp_dir().join(format!("lavl-npz-{tag}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&p);
            std::fs::create_dir_all(&p).unwrap();
            Dir(p)
        }
        pub fn path(&self) -> &std::path::Path {
            &self.0
        }
    }
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn expect_field(r: Result<Dataset, TrainerError>, field: &str) -> String {
    match r {
        Err(e @ TrainerError::Dataset { .. }) => {
            let msg = e.to_string();
            let TrainerError::Dataset { field: f, .. } = &e else {
                unreachable!()
            };
            assert_eq!(f, field, "wrong field in: {msg}");
            msg
        }
        Err(e) => panic!("expected a dataset error for `{field}`, got {e}"),
        Ok(_) => panic!("expected a dataset error for `{field}`, but it loaded"),
    }
}

#[test]
fn loads_with_compact_semantics_and_ignores_extra_arrays() {
    let dir = tempdir::Dir::new("ok");
    let (obs, act, term) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs.clone()),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
            Arr::F32("qpos", vec![7, 2], obs),
            Arr::U8("button_states", vec![7], vec![0; 7]),
        ],
    );
    let d = Dataset::load_npz(&p).unwrap();
    assert_eq!(d.rows(), 7);
    assert_eq!((d.obs_dim, d.action_dim), (2, 1));
    assert_eq!(d.valid_rows, vec![0, 1, 3, 4, 5]);
    assert_eq!(d.final_valid_row, vec![1, 1, 2, 5, 5, 5, 6]);
    assert_eq!(d.obs(4), &[8.0, 9.0]);
}

#[test]
fn rejects_missing_observations() {
    let dir = tempdir::Dir::new("missing");
    let (_, act, term) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
        ],
    );
    let msg = expect_field(Dataset::load_npz(&p), "observations");
    assert!(msg.contains("missing"), "{msg}");
}

#[test]
fn rejects_float64_observations() {
    let dir = tempdir::Dir::new("f64");
    let (obs, act, term) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F64(
                "observations",
                vec![7, 2],
                obs.iter().map(|&v| v as f64).collect(),
            ),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
        ],
    );
    let msg = expect_field(Dataset::load_npz(&p), "observations");
    assert!(msg.contains("float32") && msg.contains("<f8"), "{msg}");
}

#[test]
fn rejects_one_dimensional_observations() {
    let dir = tempdir::Dir::new("1d");
    let (obs, act, term) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![14], obs),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
        ],
    );
    let msg = expect_field(Dataset::load_npz(&p), "observations");
    assert!(msg.contains("2-D"), "{msg}");
}

#[test]
fn rejects_action_row_mismatch() {
    let dir = tempdir::Dir::new("rows");
    let (obs, _, term) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs),
            Arr::F32("actions", vec![6, 1], vec![0.0; 6]),
            Arr::Bool("terminals", vec![7], term),
        ],
    );
    let msg = expect_field(Dataset::load_npz(&p), "actions");
    assert!(msg.contains("7 rows") && msg.contains("6 rows"), "{msg}");
}

#[test]
fn rejects_non_bool_terminals() {
    let dir = tempdir::Dir::new("termtype");
    let (obs, act, term) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs),
            Arr::F32("actions", vec![7, 1], act),
            Arr::F32(
                "terminals",
                vec![7],
                term.iter().map(|&t| t as u8 as f32).collect(),
            ),
        ],
    );
    let msg = expect_field(Dataset::load_npz(&p), "terminals");
    assert!(msg.contains("bool"), "{msg}");
}

#[test]
fn rejects_terminal_length_mismatch() {
    let dir = tempdir::Dir::new("termlen");
    let (obs, act, _) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![5], vec![false, false, false, false, true]),
        ],
    );
    expect_field(Dataset::load_npz(&p), "terminals");
}

#[test]
fn rejects_unterminated_last_episode() {
    let dir = tempdir::Dir::new("unterm");
    let (obs, act, mut term) = good_arrays();
    term[6] = false;
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
        ],
    );
    let msg = expect_field(Dataset::load_npz(&p), "terminals");
    assert!(msg.contains("last row"), "{msg}");
}

#[test]
fn rejects_single_row_episode() {
    let dir = tempdir::Dir::new("onerow");
    let (obs, act, mut term) = good_arrays();
    term[3] = true; // episode [3] of one row
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
        ],
    );
    let msg = expect_field(Dataset::load_npz(&p), "terminals");
    assert!(msg.contains("row 3"), "{msg}");
}

#[test]
fn rejects_non_finite_observations() {
    let dir = tempdir::Dir::new("nan");
    let (mut obs, act, term) = good_arrays();
    obs[9] = f32::NAN;
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
        ],
    );
    let msg = expect_field(Dataset::load_npz(&p), "observations");
    assert!(msg.contains("row 4"), "{msg}");
}

#[test]
fn rejects_qpos_row_mismatch() {
    let dir = tempdir::Dir::new("qpos");
    let (obs, act, term) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
            Arr::F32("qpos", vec![3, 2], vec![0.0; 6]),
        ],
    );
    expect_field(Dataset::load_npz(&p), "qpos");
}

#[test]
fn missing_file_is_an_io_error_naming_the_path() {
    let err = Dataset::load_npz(std::path::Path::new("/nonexistent/x.npz")).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/x.npz"), "{err}");
}

#[test]
fn rejects_a_truncated_npz() {
    let dir = tempdir::Dir::new("truncated");
    let (obs, act, term) = good_arrays();
    let p = write_with(
        &dir,
        vec![
            Arr::F32("observations", vec![7, 2], obs),
            Arr::F32("actions", vec![7, 1], act),
            Arr::Bool("terminals", vec![7], term),
        ],
    );
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let msg = expect_field(Dataset::load_npz(&p), "(file)");
    assert!(
        msg.contains("expected a .npz (zip) archive, found invalid Zip archive"),
        "{msg}"
    );
}
