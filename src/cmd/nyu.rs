//! `p3d-tools nyu`: the official NYU Depth v2 labeled set (extraction in progress).
use crate::cmd::Outcome;
use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// NYU Depth v2 tools.
#[derive(Args, Debug)]
pub struct NyuArgs {
    #[command(subcommand)]
    command: NyuCommand,
}

#[derive(Subcommand, Debug)]
enum NyuCommand {
    /// Extract RGB and depth PNGs from nyu_depth_v2_labeled.mat.
    Extract(ExtractArgs),
}

#[derive(Args, Debug)]
pub struct ExtractArgs {
    /// The labeled set (MATLAB v7.3 = HDF5), e.g. nyu_depth_v2_labeled.mat.
    mat: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: NyuArgs) -> Result<Outcome> {
    match args.command {
        NyuCommand::Extract(a) => bail!("nyu extract {} -> {}: not built yet", a.mat.display(), a.out.display()),
    }
}
