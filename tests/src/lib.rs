//! What the workspace's crash tests share (dev-only): killing a command at spread-out moments,
//! and running one as on a full disk or without write permission. The tests themselves live
//! beside the binaries they run (trainer/tests/crash.rs, sim-harness/tests/crash.rs,
//! exporter/tests/crash.rs); this crate's own tests are cross-crate (tests/parity.rs).

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// `starts` delays rising evenly from `run_time / starts` to `run_time * over`: kills that land
/// later and later in a run that takes about `run_time`, and past its end.
pub fn ramp(run_time: Duration, starts: u32, over: f64) -> impl Iterator<Item = Duration> {
    (1..=starts).map(move |k| run_time.mul_f64(over * f64::from(k) / f64::from(starts)))
}

/// `starts` delays between `from` and `to` in a scattered order (step `k` of 97 evenly spaced
/// points, visited as `37 k mod 97`), so that consecutive kills land far apart in a run.
pub fn scattered(from: Duration, to: Duration, starts: u32) -> impl Iterator<Item = Duration> {
    (0..starts).map(move |k| from + (to - from).mul_f64(f64::from((37 * k) % 97) / 96.0))
}

/// Starts `make()` once for each delay, SIGKILLs the start when it is still running after the
/// delay, and then calls `check(k)` (which checks what start `k` left). Returns how many starts
/// were killed.
pub fn kill_after_each(
    mut make: impl FnMut() -> Command,
    delays: impl Iterator<Item = Duration>,
    mut check: impl FnMut(usize),
) -> usize {
    let mut kills = 0;
    for (k, delay) in delays.enumerate() {
        let mut child = make().spawn().expect("the command starts");
        let until = Instant::now() + delay;
        // Poll rather than sleep the whole delay: a start that finishes early is not waited for.
        while Instant::now() < until && child.try_wait().unwrap().is_none() {
            std::thread::sleep(Duration::from_micros(200));
        }
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            kills += 1;
        }
        child.wait().unwrap();
        check(k);
    }
    kills
}

/// Makes `cmd` run as on a full disk: no file it writes may grow past `bytes` (`RLIMIT_FSIZE`,
/// with SIGXFSZ ignored, so the write fails with EFBIG as it would with ENOSPC).
pub fn limit_file_size(cmd: &mut Command, bytes: u64) -> &mut Command {
    // SAFETY: only async-signal-safe calls (signal, setrlimit) between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit {
                rlim_cur: bytes,
                rlim_max: bytes,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        })
    }
}

/// Makes `cmd` obey file permissions even when the tests run as root (CI does): the child drops
/// CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from its bounding set before it starts, so that the
/// program it executes does not get them back (root regains its permitted set on exec otherwise).
pub fn obey_permissions(cmd: &mut Command) -> &mut Command {
    // SAFETY: prctl is a plain syscall, async-signal-safe. Dropping from the bounding set needs
    // CAP_SETPCAP, which only root has; for anyone else permissions already apply, so a refusal
    // (EPERM) is not an error.
    unsafe {
        cmd.pre_exec(|| {
            // linux/capability.h: CAP_DAC_OVERRIDE 1, CAP_DAC_READ_SEARCH 2.
            for cap in [1 as libc::c_ulong, 2] {
                if libc::prctl(libc::PR_CAPBSET_DROP, cap, 0, 0, 0) != 0 && libc::geteuid() == 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        })
    }
}

/// A folder without write permission while this lives (the permission comes back on drop, also
/// when an assertion fails, so that the temporary folder can be removed).
pub struct ReadOnlyFolder<'a>(&'a Path);

impl<'a> ReadOnlyFolder<'a> {
    /// Removes the write permission of `dir`.
    pub fn new(dir: &'a Path) -> Self {
        set_mode(dir, 0o555);
        ReadOnlyFolder(dir)
    }
}

impl Drop for ReadOnlyFolder<'_> {
    fn drop(&mut self) {
        set_mode(self.0, 0o755);
    }
}

fn set_mode(dir: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// Names of the files in `dir` that look like an unfinished atomic write (`.tmp` in the name).
pub fn temp_files_in(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect()
}

/// Runs `cmd` and asserts that it failed with exit code 1 and a message on stderr containing
/// every one of `needles`; returns the stderr.
pub fn fails_naming(cmd: &mut Command, needles: &[&str]) -> String {
    let Output { status, stderr, .. } = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&stderr).into_owned();
    assert_eq!(status.code(), Some(1), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "expected `{n}` in: {stderr}");
    }
    stderr
}

/// Runs `cmd` to the end, which must be a success.
pub fn run_ok(cmd: &mut Command) {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
