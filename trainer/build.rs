//! Records the source revision the trainer is built from (`git describe`), so checkpoints name
//! the code that trained them rather than whatever the working tree holds when a run starts.
fn main() {
    // `--no-optional-locks`: `describe --dirty` refreshes the index and, unless told not to,
    // writes it back whenever some file's stat data is stale (as right after a clone); that
    // changed `.git/index`, watched below, so the next cargo command rebuilt the trainer.
    let rev = std::process::Command::new("git")
        .args([
            "--no-optional-locks",
            "describe",
            "--always",
            "--dirty",
            "--tags",
        ])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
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
