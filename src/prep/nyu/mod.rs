//! The official NYU Depth v2 labeled set (moved here whole; split by stage next).
mod labeled;
pub use labeled::*;
