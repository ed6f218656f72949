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

/// The three arrays of [`good_arrays`] as a dataset's `observations`, `actions`, `terminals`.
fn good() -> Vec<Arr<'static>> {
    let (obs, act, term) = good_arrays();
    vec![
        Arr::F32("observations", vec![7, 2], obs),
        Arr::F32("actions", vec![7, 1], act),
        Arr::Bool("terminals", vec![7], term),
    ]
}

/// [`good`] with `arr` in place of the array of its name (or added).
fn good_but(arr: Arr<'static>) -> Vec<Arr<'static>> {
    let mut v: Vec<_> = good()
        .into_iter()
        .filter(|a| a.name() != arr.name())
        .collect();
    v.push(arr);
    v
}

/// Writes `arrays` into a fresh folder's `d.npz`, applies `damage` to its bytes and loads it.
fn load_damaged(
    tag: &str,
    arrays: Vec<Arr<'_>>,
    damage: fn(&mut Vec<u8>),
) -> Result<Dataset, TrainerError> {
    let dir = std::env::temp_dir().join(format!("lavl-npz-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("d.npz");
    write_npz(&p, arrays);
    let mut bytes = std::fs::read(&p).unwrap();
    damage(&mut bytes);
    std::fs::write(&p, bytes).unwrap();
    let r = Dataset::load_npz(&p);
    let _ = std::fs::remove_dir_all(&dir);
    r
}

fn load(tag: &str, arrays: Vec<Arr<'_>>) -> Result<Dataset, TrainerError> {
    load_damaged(tag, arrays, |_| {})
}

/// The message of the dataset error `r` must be, which must name `field`.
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
    let (obs, ..) = good_arrays();
    let mut arrays = good();
    arrays.push(Arr::F32("qpos", vec![7, 2], obs));
    arrays.push(Arr::U8("button_states", vec![7], vec![0; 7]));
    let d = load("ok", arrays).unwrap();
    assert_eq!(d.rows(), 7);
    assert_eq!((d.obs_dim, d.action_dim), (2, 1));
    assert_eq!(d.valid_rows, vec![0, 1, 3, 4, 5]);
    assert_eq!(d.final_valid_row, vec![1, 1, 2, 5, 5, 5, 6]);
    assert_eq!(d.obs(4), &[8.0, 9.0]);
}

#[test]
fn rejects_missing_observations() {
    let arrays = good()
        .into_iter()
        .filter(|a| a.name() != "observations")
        .collect();
    let msg = expect_field(load("missing", arrays), "observations");
    assert!(msg.contains("missing"), "{msg}");
}

#[test]
fn rejects_float64_observations() {
    let (obs, ..) = good_arrays();
    let f64s = obs.iter().map(|&v| v as f64).collect();
    let r = load("f64", good_but(Arr::F64("observations", vec![7, 2], f64s)));
    let msg = expect_field(r, "observations");
    assert!(msg.contains("float32") && msg.contains("<f8"), "{msg}");
}

#[test]
fn rejects_one_dimensional_observations() {
    let (obs, ..) = good_arrays();
    let r = load("1d", good_but(Arr::F32("observations", vec![14], obs)));
    let msg = expect_field(r, "observations");
    assert!(msg.contains("2-D"), "{msg}");
}

#[test]
fn rejects_action_row_mismatch() {
    let r = load(
        "rows",
        good_but(Arr::F32("actions", vec![6, 1], vec![0.0; 6])),
    );
    let msg = expect_field(r, "actions");
    assert!(msg.contains("7 rows") && msg.contains("6 rows"), "{msg}");
}

#[test]
fn rejects_non_bool_terminals() {
    let (.., term) = good_arrays();
    let floats = term.iter().map(|&t| t as u8 as f32).collect();
    let r = load("termtype", good_but(Arr::F32("terminals", vec![7], floats)));
    let msg = expect_field(r, "terminals");
    assert!(msg.contains("bool"), "{msg}");
}

#[test]
fn rejects_terminal_length_mismatch() {
    let five = vec![false, false, false, false, true];
    let r = load("termlen", good_but(Arr::Bool("terminals", vec![5], five)));
    expect_field(r, "terminals");
}

#[test]
fn rejects_unterminated_last_episode() {
    let (.., mut term) = good_arrays();
    term[6] = false;
    let r = load("unterm", good_but(Arr::Bool("terminals", vec![7], term)));
    let msg = expect_field(r, "terminals");
    assert!(msg.contains("last row"), "{msg}");
}

#[test]
fn rejects_single_row_episode() {
    let (.., mut term) = good_arrays();
    term[3] = true; // episode [3] of one row
    let r = load("onerow", good_but(Arr::Bool("terminals", vec![7], term)));
    let msg = expect_field(r, "terminals");
    assert!(msg.contains("row 3"), "{msg}");
}

#[test]
fn rejects_non_finite_observations() {
    let (mut obs, ..) = good_arrays();
    obs[9] = f32::NAN;
    let r = load("nan", good_but(Arr::F32("observations", vec![7, 2], obs)));
    let msg = expect_field(r, "observations");
    assert!(msg.contains("row 4"), "{msg}");
}

#[test]
fn rejects_qpos_row_mismatch() {
    let r = load("qpos", good_but(Arr::F32("qpos", vec![3, 2], vec![0.0; 6])));
    expect_field(r, "qpos");
}

#[test]
fn missing_file_is_an_io_error_naming_the_path() {
    let err = Dataset::load_npz(std::path::Path::new("/nonexistent/x.npz")).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/x.npz"), "{err}");
}

#[test]
fn rejects_a_truncated_npz() {
    let r = load_damaged("truncated", good(), |b| b.truncate(b.len() / 2));
    let msg = expect_field(r, "(file)");
    assert!(
        msg.contains("expected a .npz (zip) archive, found invalid Zip archive"),
        "{msg}"
    );
}
