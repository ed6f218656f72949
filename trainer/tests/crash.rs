//! Crash safety of `lavl-train`: SIGKILL at pseudo-random moments (inside checkpoint writes too,
//! with a checkpoint every step), then `--resume`; and a checkpoint write that fails as on a full
//! disk. The run folder must always hold a complete checkpoint, and the resumed run must end
//! exactly where an uninterrupted one does.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::{logged_steps, write_line_dataset};
use lavl_trainer::checkpoint::Checkpoint;

const STEPS: u64 = 600;

fn fresh_dir(name: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("lavl-crash-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    root
}

/// A tiny dataset and a config that checkpoints after every step.
fn setup(root: &Path) -> PathBuf {
    let data = root.join("line.npz");
    write_line_dataset(&data, 8, 1);
    let config = root.join("config.toml");
    std::fs::write(
        &config,
        format!(
            "preset = \"pointmaze-medium-navigate\"\ndataset = \"{}\"\nvalue_hidden = [16, 16]\n\
             actor_hidden = [16]\nbatch_size = 32\nlog_interval = 1\ncheckpoint_interval = 1\n\
             seed = 5\nsteps = {STEPS}\n",
            data.display()
        ),
    )
    .unwrap();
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

/// Runs `cmd` to the end, which must be a success.
fn run_ok(cmd: &mut Command) {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn step_of(ck: &Checkpoint) -> u64 {
    ck.u64s["train.step"][0]
}

#[test]
fn sigkill_at_any_moment_then_resume_ends_where_an_uninterrupted_run_does() {
    let root = fresh_dir("kill");
    let config = setup(&root);

    let reference = root.join("reference");
    run_ok(&mut command(&config, &reference));
    let want = Checkpoint::read(&reference.join("checkpoint.safetensors")).unwrap();
    assert_eq!(step_of(&want), STEPS);

    let run = root.join("killed");
    // SplitMix64-style delays from 30 to 1,000 ms: some land in start-up (dataset load, burn
    // init), most in steps and the checkpoint writes that follow every step.
    let mut state = 0x5eed_u64;
    let mut delay = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        Duration::from_millis(30 + (z ^ (z >> 31)) % 970)
    };
    let (mut kills, mut last_step) = (0, 0);
    loop {
        let mut child = command(&config, &run).spawn().unwrap();
        std::thread::sleep(delay());
        if child.try_wait().unwrap().is_some() {
            break;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        let ck_path = run.join("checkpoint.safetensors");
        if ck_path.exists() {
            // Never a partial checkpoint under the final name, and never an older one.
            let ck = Checkpoint::read(&ck_path)
                .unwrap_or_else(|e| panic!("after kill {kills}: corrupt checkpoint: {e}"));
            assert!(
                step_of(&ck) >= last_step,
                "after kill {kills}: the checkpoint went back"
            );
            last_step = step_of(&ck);
        }
        assert!(kills < 200, "the run never finished between kills");
    }
    // The last start may have been killed just as it finished; one more start completes it.
    run_ok(&mut command(&config, &run));
    assert!(
        kills >= 3,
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

/// A write that fails as on a full disk: the checkpoint file may not grow past half its size
/// (`RLIMIT_FSIZE`, with SIGXFSZ ignored, so writes fail with EFBIG as they would with ENOSPC).
#[test]
fn a_failed_checkpoint_write_is_named_and_keeps_the_previous_checkpoint() {
    use std::os::unix::process::CommandExt;
    let root = fresh_dir("full");
    let config = setup(&root);
    let run = root.join("run");
    run_ok(command(&config, &run).args(["--steps", "10"]));
    let ck_path = run.join("checkpoint.safetensors");
    let before = std::fs::read(&ck_path).unwrap();
    let limit = before.len() as u64 / 2;

    let mut c = command(&config, &run);
    c.args(["--steps", "20"]);
    // SAFETY: only async-signal-safe calls (signal, setrlimit) between fork and exec.
    unsafe {
        c.pre_exec(move || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit {
                rlim_cur: limit,
                rlim_max: limit,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = c.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("checkpoint.safetensors"),
        "the error names the file: {stderr}"
    );
    assert!(
        stderr.contains("File too large"),
        "the error says why: {stderr}"
    );
    assert_eq!(
        std::fs::read(&ck_path).unwrap(),
        before,
        "the previous checkpoint is intact"
    );
    let leftovers: Vec<_> = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    // And the run goes on from it once the disk has room.
    run_ok(command(&config, &run).args(["--steps", "20"]));
    assert_eq!(step_of(&Checkpoint::read(&ck_path).unwrap()), 20);
    let _ = std::fs::remove_dir_all(&root);
}
