//! `p3d-tools viz` (in progress).
use crate::cmd::Outcome;
use anyhow::{bail, Result};
use clap::Args;

/// (in progress)
#[derive(Args, Debug)]
pub struct VizArgs {}

pub fn run(_args: VizArgs) -> Result<Outcome> {
    bail!("viz: not built yet")
}
