//! `p3d-tools adapt` (in progress).
use crate::cmd::Outcome;
use anyhow::{bail, Result};
use clap::Args;

/// (in progress)
#[derive(Args, Debug)]
pub struct AdaptArgs {}

pub fn run(_args: AdaptArgs) -> Result<Outcome> {
    bail!("adapt: not built yet")
}
