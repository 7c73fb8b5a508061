mod elementwise;
pub use elementwise::*;
