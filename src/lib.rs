//! p3d-tools: data preparation, evaluation and inference for supervised
//! monocular depth estimation in the setting of P3Depth (CVPR 2022).
//!
//! Data flows one way: files -> [`io`] decoders -> [`DepthMap`] in memory ->
//! an operation ([`crop`], [`inpaint`], [`eval`]) -> [`report`] / [`io`] encoders.
pub mod adapt;
pub mod batch;
pub mod crop;
pub mod depth;
pub mod error;
pub mod eval;
pub mod html_report;
pub mod infer;
pub mod inpaint;
pub mod io;
pub mod metrics;
pub mod nyu;
pub mod pairs;
pub mod paper_table;
pub mod pointcloud;
pub mod progress;
pub mod protocol;
pub mod report;
pub mod resize;
pub mod scaling;
pub mod stats;
pub mod viz;

pub use depth::{DepthMap, Rect};
pub use error::{Error, Result};
