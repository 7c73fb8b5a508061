#[path = "ops/elementwise.rs"]
mod elementwise;
pub use elementwise::*;
