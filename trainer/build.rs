//! Records the source revision the trainer is built from (`git describe`, `-dirty` when tracked
//! files differ from it), so checkpoints name the code that trained them rather than whatever
//! the working tree holds when a run starts.
use std::process::Command;

/// The trimmed standard output of a successful `git` command.
fn git(args: &[&str]) -> Option<String> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
}

fn main() {
    let rev = git(&["describe", "--always", "--tags"])
        .filter(|s| !s.is_empty())
        .map(|rev| {
            // Not `describe --dirty`: it refreshes the index and writes it back whenever some
            // file's stat data is stale (as right after a clone), which changed `.git/index`,
            // watched below, so that the next cargo command rebuilt the trainer. `status` under
            // `--no-optional-locks` compares without writing.
            let changes = git(&[
                "--no-optional-locks",
                "status",
                "--porcelain",
                "--untracked-files=no",
            ]);
            match changes {
                Some(c) if !c.is_empty() => format!("{rev}-dirty"),
                _ => rev,
            }
        })
        .unwrap_or_else(|| {
            format!(
                "lavl-trainer {}",
                std::env::var("CARGO_PKG_VERSION").unwrap_or_default()
            )
        });
    println!("cargo:rustc-env=LAVL_TRAINER_REVISION={rev}");
    // Re-run when the commit changes, or when any source of the trainer or the runtime changes.
    for p in ["../.git/HEAD", "../.git/index", "src", "../runtime/src"] {
        println!("cargo:rerun-if-changed={p}");
    }
}
