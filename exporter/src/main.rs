//! `lavl-export`: checkpoint (safetensors) -> model blob; `inspect` and `convert` for blobs.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use lavl_exporter::{ExportOptions, convert, export, inspect, write_atomic};
use lavl_runtime::blob::DType;

#[derive(Parser, Debug)]
#[command(
    name = "lavl-export",
    version,
    about = "Export a lavl safetensors checkpoint to a lavl-runtime model blob, or inspect a blob",
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// The checkpoint (safetensors, tensor names as in runtime/FORMAT.md).
    #[arg(required = true)]
    checkpoint: Option<PathBuf>,
    /// Where to write the blob (written atomically: a temporary file, then a rename).
    #[arg(long, short, required = true)]
    out: Option<PathBuf>,
    /// Also export rep, value_state and value_goal (for `encode_goal` and `value`).
    #[arg(long)]
    with_value: bool,
    /// Weight storage: f32 (exact), f16 or bf16 (half size), i8 (symmetric per row, f32 scales).
    #[arg(long, default_value = "f32")]
    dtype: DType,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print what a blob holds (dims, networks, dtypes, metadata, checksum) or why it is rejected.
    Inspect {
        /// The blob.
        blob: PathBuf,
    },
    /// Re-encode the weights of an f32 blob as f16, bf16 or i8 (the same blob as exporting its
    /// checkpoint with --dtype), for when only the blob is at hand.
    Convert {
        /// The f32 blob.
        blob: PathBuf,
        /// Weight storage of the new blob.
        #[arg(long)]
        dtype: DType,
        /// Where to write it (atomically).
        #[arg(long, short)]
        out: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("lavl-export: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    if let Some(Command::Convert { blob, dtype, out }) = &cli.command {
        let bytes = std::fs::read(blob).with_context(|| format!("reading {}", blob.display()))?;
        let converted =
            convert(&bytes, *dtype).with_context(|| format!("converting {}", blob.display()))?;
        write_atomic(out, &converted).with_context(|| format!("writing {}", out.display()))?;
        eprintln!(
            "wrote {} ({} bytes, {dtype} weights, from {} bytes)",
            out.display(),
            converted.len(),
            bytes.len()
        );
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(Command::Inspect { blob }) = cli.command {
        let bytes = std::fs::read(&blob).with_context(|| format!("reading {}", blob.display()))?;
        return Ok(match inspect(&bytes) {
            Ok(text) => {
                println!("{}: {text}", blob.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                println!("{}: rejected: {e}", blob.display());
                ExitCode::FAILURE
            }
        });
    }
    let (Some(checkpoint), Some(out)) = (cli.checkpoint, cli.out) else {
        unreachable!("clap requires CHECKPOINT and --out without a subcommand");
    };
    let bytes =
        std::fs::read(&checkpoint).with_context(|| format!("reading {}", checkpoint.display()))?;
    let opts = ExportOptions {
        with_value: cli.with_value,
        dtype: cli.dtype,
    };
    let result =
        export(&bytes, &opts).with_context(|| format!("exporting {}", checkpoint.display()))?;
    write_atomic(&out, &result.blob).with_context(|| format!("writing {}", out.display()))?;
    let nets: Vec<String> = result.nets.iter().map(ToString::to_string).collect();
    eprintln!(
        "wrote {} ({} bytes, {} weights): {}",
        out.display(),
        result.blob.len(),
        opts.dtype,
        nets.join(", ")
    );
    if !result.left_out.is_empty() {
        let left: Vec<String> = result.left_out.iter().map(ToString::to_string).collect();
        eprintln!(
            "left out {} (pass --with-value to include them)",
            left.join(", ")
        );
    }
    if result.training_only > 0 {
        eprintln!(
            "ignored {} training-only tensors (target./train.)",
            result.training_only
        );
    }
    Ok(ExitCode::SUCCESS)
}
