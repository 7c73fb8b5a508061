//! `p3d-tools convert-checkpoint`: any supported checkpoint to safetensors.
use crate::cmd::Outcome;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

const AFTER_HELP: &str = "\
Examples:
  p3d-tools convert-checkpoint p3depth_nyu.ckpt p3depth_nyu.safetensors
  p3d-tools convert-checkpoint model.pth model.safetensors

Reads a PyTorch Lightning .ckpt (the state_dict entry; hyper-parameters and optimizer
state are ignored and not read), a .pth state dict (plain or under state_dict/model,
prefixes net./module. or none) or a .safetensors file, drops net.coords and
num_batches_tracked, and writes the tensors under the canonical key names (no
prefix). The result loads without PyTorch or pickle, and is faster to open.";

/// Convert a .ckpt/.pth/.safetensors checkpoint to .safetensors.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct ConvertArgs {
    /// Input checkpoint (.ckpt, .pth or .safetensors).
    input: PathBuf,
    /// Output .safetensors file.
    output: PathBuf,
}

pub fn run(args: ConvertArgs) -> Result<Outcome> {
    let ext = args.output.extension().and_then(|e| e.to_str()).unwrap_or("");
    anyhow::ensure!(
        ext == "safetensors",
        "{}: the output must be a .safetensors file",
        args.output.display()
    );
    // Written beside the target and renamed: no half-written checkpoint.
    let dir = args
        .output
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let tmp = tempfile::Builder::new()
        .prefix(".p3d-")
        .suffix(".safetensors")
        .tempfile_in(dir)?;
    let n = p3d_core::convert_checkpoint(&args.input, tmp.path())
        .with_context(|| format!("converting {}", args.input.display()))?;
    tmp.persist(&args.output)
        .with_context(|| format!("writing {}", args.output.display()))?;
    println!("{n} tensors -> {}", args.output.display());
    Ok(Outcome::Success)
}
