//! Crash safety of `lavl-export`'s output: SIGKILL at spread-out moments never leaves a partial
//! blob under its final name, and a write that fails (full disk, read-only folder) is named and
//! keeps the previous blob. The write itself is `lavl_datafiles::write_atomic`.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use common::{Arch, Ckpt};
use lavl_tests::{
    ReadOnlyFolder, fails_naming, kill_after_each, limit_file_size, obey_permissions, ramp, run_ok,
    temp_files_in,
};

fn export(ck: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lavl-export"));
    c.arg(ck).arg("--out").arg(out);
    c
}

/// A random checkpoint of the paper's widths (3 x 512), so that exporting takes long enough for
/// kills to land inside it.
fn checkpoint(dir: &Path) -> std::path::PathBuf {
    let ck = dir.join("model.safetensors");
    let arch = Arch {
        hidden: vec![512, 512, 512],
        ..Arch::antmaze_like()
    };
    std::fs::write(&ck, Ckpt::random(&arch, 5).bytes()).unwrap();
    ck
}

#[test]
fn sigkill_at_any_moment_leaves_the_blob_whole_or_absent() {
    let dir = tempfile::tempdir().unwrap();
    let ck = checkpoint(dir.path());
    let reference = dir.path().join("reference.bin");
    let t0 = Instant::now();
    run_ok(&mut export(&ck, &reference));
    let took = t0.elapsed();
    let want = std::fs::read(&reference).unwrap();

    let out = dir.path().join("killed.bin");
    let kills = kill_after_each(
        || export(&ck, &out),
        ramp(took, 120, 1.2),
        |k| {
            if out.exists() {
                assert!(
                    std::fs::read(&out).unwrap() == want,
                    "after start {k}: a blob that is not the whole one"
                );
            }
        },
    );
    assert!(
        kills >= 30,
        "only {kills} kills: the ramp no longer reaches into the run"
    );
    run_ok(&mut export(&ck, &out));
    assert!(std::fs::read(&out).unwrap() == want);
}

#[test]
fn a_failed_write_is_named_and_keeps_the_previous_blob() {
    let dir = tempfile::tempdir().unwrap();
    let ck = checkpoint(dir.path());
    let out = dir.path().join("policy.bin");
    run_ok(&mut export(&ck, &out));
    let before = std::fs::read(&out).unwrap();

    let mut full = export(&ck, &out);
    limit_file_size(&mut full, before.len() as u64 / 2);
    fails_naming(&mut full, &["policy.bin", "File too large"]);
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the previous blob is intact"
    );
    assert_eq!(temp_files_in(dir.path()), Vec::<String>::new());

    // A folder that cannot be written to.
    {
        let _read_only = ReadOnlyFolder::new(dir.path());
        fails_naming(
            obey_permissions(&mut export(&ck, &out)),
            &["policy.bin", "Permission denied"],
        );
    }
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the previous blob is intact"
    );
    assert_eq!(temp_files_in(dir.path()), Vec::<String>::new());
}
