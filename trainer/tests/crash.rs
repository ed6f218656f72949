//! Crash safety of `lavl-train`: SIGKILL at scattered moments (inside checkpoint writes too,
//! with a checkpoint every step), then `--resume`; and a checkpoint write that fails as on a full
//! disk or in a read-only folder. The run folder must always hold a complete checkpoint, and the
//! resumed run must end exactly where an uninterrupted one does.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::{fresh_dir, logged_steps, write_line_dataset, write_small_config};
use lavl_tests::{
    ReadOnlyFolder, fails_naming, kill_after_each, limit_file_size, obey_permissions, run_ok,
    scattered, temp_files_in,
};
use lavl_trainer::checkpoint::Checkpoint;

const STEPS: u64 = 600;

/// A tiny dataset and a config that checkpoints after every step.
fn setup(root: &Path) -> PathBuf {
    let data = root.join("line.npz");
    write_line_dataset(&data, 8, 1);
    let config = root.join("config.toml");
    let extra = format!("log_interval = 1\ncheckpoint_interval = 1\nseed = 5\nsteps = {STEPS}\n");
    write_small_config(&config, &data, &extra);
    config
}

fn command(config: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lavl-train"));
    c.arg("--config")
        .arg(config)
        .arg("--out")
        .arg(out)
        .arg("--no-progress");
    if out.join("checkpoint.safetensors").exists() {
        c.arg("--resume");
    }
    c.env("RAYON_NUM_THREADS", "1");
    c
}

fn step_of(ck: &Checkpoint) -> u64 {
    ck.u64s["train.step"][0]
}

#[test]
fn sigkill_at_any_moment_then_resume_ends_where_an_uninterrupted_run_does() {
    let root = fresh_dir("crash-kill");
    let config = setup(&root);

    let reference = root.join("reference");
    let t0 = std::time::Instant::now();
    run_ok(&mut command(&config, &reference));
    let took = t0.elapsed();
    let want = Checkpoint::read(&reference.join("checkpoint.safetensors")).unwrap();
    assert_eq!(step_of(&want), STEPS);

    let run = root.join("killed");
    // Delays from 30 ms to a quarter of the uninterrupted run: some land in start-up (dataset
    // load, burn init), most in steps and the checkpoint writes that follow every step; each
    // start resumes from the last, so about ten starts are killed before the run completes,
    // however fast this machine is.
    let ck_path = run.join("checkpoint.safetensors");
    let mut last_step = 0;
    let starts = 40;
    let delays = scattered(Duration::from_millis(30), took / 4, starts);
    let kills = kill_after_each(
        || command(&config, &run),
        delays,
        |k| {
            if ck_path.exists() {
                // Never a partial checkpoint under the final name, and never an older one.
                let ck = Checkpoint::read(&ck_path)
                    .unwrap_or_else(|e| panic!("after start {k}: corrupt checkpoint: {e}"));
                assert!(
                    step_of(&ck) >= last_step,
                    "after start {k}: the checkpoint went back"
                );
                last_step = step_of(&ck);
            }
        },
    );
    eprintln!("{kills} of {starts} starts killed (the uninterrupted run took {took:?})");
    // The kills may have left steps to go; one more start completes the run.
    run_ok(&mut command(&config, &run));
    assert!(
        kills >= 5,
        "only {kills} kills: the delays no longer reach into training"
    );

    let got = Checkpoint::read(&run.join("checkpoint.safetensors")).unwrap();
    assert_eq!(step_of(&got), STEPS);
    let mut names: Vec<_> = want.f32s.keys().collect();
    names.sort();
    for name in names {
        assert!(
            got.f32s[name] == want.f32s[name],
            "{name}: the resumed run differs from the uninterrupted one after {kills} kills"
        );
    }
    assert_eq!(got.u64s, want.u64s, "step and RNG state");
    assert_eq!(
        logged_steps(&run),
        (1..=STEPS).collect::<Vec<_>>(),
        "one metrics line a step"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A write that fails as on a full disk (no file may grow past half the checkpoint's size), and
/// one into a folder without write permission.
#[test]
fn a_failed_checkpoint_write_is_named_and_keeps_the_previous_checkpoint() {
    let root = fresh_dir("crash-full");
    let config = setup(&root);
    let run = root.join("run");
    run_ok(command(&config, &run).args(["--steps", "10"]));
    let ck_path = run.join("checkpoint.safetensors");
    let before = std::fs::read(&ck_path).unwrap();
    let limit = before.len() as u64 / 2;

    let mut full = command(&config, &run);
    full.args(["--steps", "20"]);
    limit_file_size(&mut full, limit);
    fails_naming(&mut full, &["checkpoint.safetensors", "File too large"]);
    assert_eq!(
        std::fs::read(&ck_path).unwrap(),
        before,
        "the previous checkpoint is intact"
    );
    assert_eq!(temp_files_in(&run), Vec::<String>::new());

    // A run folder that cannot be written to.
    {
        let _read_only = ReadOnlyFolder::new(&run);
        let mut read_only = command(&config, &run);
        read_only.args(["--steps", "20"]);
        fails_naming(
            obey_permissions(&mut read_only),
            &["checkpoint.safetensors", "Permission denied"],
        );
    }
    assert_eq!(
        std::fs::read(&ck_path).unwrap(),
        before,
        "the previous checkpoint is intact"
    );
    assert_eq!(temp_files_in(&run), Vec::<String>::new());
    // And the run goes on from it once the disk has room.
    run_ok(command(&config, &run).args(["--steps", "20"]));
    assert_eq!(step_of(&Checkpoint::read(&ck_path).unwrap()), 20);
    let _ = std::fs::remove_dir_all(&root);
}
