//! Crash safety of `sim-harness generate`'s outputs: SIGKILL at spread-out moments never leaves a
//! partial dataset under its final name, and a write that fails (full disk, read-only folder) is
//! named and keeps the previous dataset. The write itself is `lavl_datafiles::write_atomic`.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use lavl_datafiles::npy;
use lavl_tests::{
    ReadOnlyFolder, fails_naming, kill_after_each, limit_file_size, obey_permissions, ramp, run_ok,
    temp_files_in,
};

/// 20 train and 2 validation episodes of 200 steps: about a second here.
fn generate(out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sim-harness"));
    c.args([
        "generate",
        "--env",
        "pointmaze-medium",
        "--kind",
        "navigate",
    ])
    .args(["--episodes", "20", "--max-steps", "200", "--seed", "7"])
    .args(["--threads", "1", "--quiet", "--out"])
    .arg(out);
    c
}

fn arrays(p: &Path) -> Vec<(String, npy::Array)> {
    npy::read_npz(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn sigkill_at_any_moment_leaves_the_dataset_whole_or_absent() {
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("reference.npz");
    let t0 = Instant::now();
    run_ok(&mut generate(&reference));
    let took = t0.elapsed();
    let want = arrays(&reference);
    let want_val = arrays(&dir.path().join("reference-val.npz"));

    let out = dir.path().join("killed.npz");
    let val = dir.path().join("killed-val.npz");
    // Kills every thirtieth of the reference's time, until a start finishes: the last ones
    // land in the two writes at the end.
    let kills = kill_after_each(
        || generate(&out),
        ramp(took, 40, 1.2),
        |k| {
            // Same seed, same data: a file present under its final name must be the whole one.
            if out.exists() {
                assert!(
                    arrays(&out) == want,
                    "after start {k}: the train file differs"
                );
            }
            if val.exists() {
                assert!(
                    arrays(&val) == want_val,
                    "after start {k}: the val file differs"
                );
            }
        },
    );
    assert!(
        kills >= 10,
        "only {kills} kills: the ramp no longer reaches into the run"
    );
    run_ok(&mut generate(&out));
    assert!(arrays(&out) == want && arrays(&val) == want_val);
}

#[test]
fn a_failed_write_is_named_and_keeps_the_previous_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data.npz");
    run_ok(&mut generate(&out));
    let before = std::fs::read(&out).unwrap();

    // As on a full disk: no file may grow past half the dataset.
    let mut full = generate(&out);
    limit_file_size(&mut full, before.len() as u64 / 2);
    fails_naming(&mut full, &["data.npz", "File too large"]);
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the previous dataset is intact"
    );
    assert_eq!(temp_files_in(dir.path()), Vec::<String>::new());

    // A folder that cannot be written to.
    {
        let _read_only = ReadOnlyFolder::new(dir.path());
        fails_naming(
            obey_permissions(&mut generate(&out)),
            &["data.npz", "Permission denied"],
        );
    }
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the previous dataset is intact"
    );
    assert_eq!(temp_files_in(dir.path()), Vec::<String>::new());
}
