mod torch;
pub use torch::*;
