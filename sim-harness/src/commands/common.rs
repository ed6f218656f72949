//! What several subcommands share: the progress bar and reading `--policy`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

pub(crate) fn bar(len: u64, quiet: bool, msg: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    let style = ProgressStyle::with_template(
        "{msg} [{bar:40}] {pos}/{len} episodes ({elapsed}, eta {eta})",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    pb.set_style(style);
    pb.set_message(msg.to_string());
    pb
}

/// A policy blob read from a file plus the weight storage its `Model` borrows: the one place
/// the commands below read and validate `--policy`.
pub(crate) struct PolicyFile {
    path: PathBuf,
    blob: Vec<u8>,
    storage: Vec<f32>,
}

impl PolicyFile {
    pub(crate) fn read(path: &std::path::Path) -> Result<PolicyFile> {
        let blob =
            std::fs::read(path).with_context(|| format!("reading policy {}", path.display()))?;
        let n = lavl_runtime::Model::weights_len(&blob)
            .map_err(|e| anyhow::anyhow!("policy {}: {e}", path.display()))?;
        Ok(PolicyFile {
            path: path.to_path_buf(),
            blob,
            storage: vec![0.0; n],
        })
    }

    pub(crate) fn model(&mut self) -> Result<lavl_runtime::Model<'_>> {
        lavl_runtime::Model::load_into(&self.blob, &mut self.storage)
            .map_err(|e| anyhow::anyhow!("policy {}: {e}", self.path.display()))
    }
}
