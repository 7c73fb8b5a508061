//! `p3d-tools pointcloud` (in progress).
use crate::cmd::Outcome;
use anyhow::{bail, Result};
use clap::Args;

/// (in progress)
#[derive(Args, Debug)]
pub struct PointcloudArgs {}

pub fn run(_args: PointcloudArgs) -> Result<Outcome> {
    bail!("pointcloud: not built yet")
}
