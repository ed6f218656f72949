//! Writes a random-weight policy blob (lavl-runtime format) for trying the harness before a
//! trained model exists: `cargo run --release -p sim-harness --example random_blob -- antmaze
//! models/random-antmaze.bin [ENV_ID] [SEED]`. Kinds: `antmaze`, `humanoid` (paper-sized, 3 x 512)
//! and `pointmaze` (2 x 64). The optional env id overrides the one written into the header.

use anyhow::{Context, Result, bail};
use lavl_runtime::random::RandomArch;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 || args.len() > 4 {
        bail!("usage: random_blob antmaze|humanoid|pointmaze OUT.bin [ENV_ID] [SEED]");
    }
    let mut arch = match args[0].as_str() {
        "antmaze" => RandomArch::antmaze(),
        "humanoid" => RandomArch::humanoid(),
        "pointmaze" => RandomArch::pointmaze_small(),
        other => bail!("kind: expected antmaze, humanoid or pointmaze, found '{other}'"),
    };
    if let Some(id) = args.get(2) {
        // RandomArch holds a &'static str; this short-lived tool can leak one id.
        arch.env_id = Box::leak(id.clone().into_boxed_str());
    }
    let seed = match args.get(3) {
        Some(s) => s
            .parse()
            .with_context(|| format!("seed: expected an unsigned integer, found '{s}'"))?,
        None => 0,
    };
    let blob = arch
        .blob(seed)
        .map_err(|e| anyhow::anyhow!("building the blob: {e}"))?;
    let out = std::path::Path::new(&args[1]);
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(out, &blob).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{}: {} bytes, env {}",
        out.display(),
        blob.len(),
        arch.env_id
    );
    Ok(())
}
