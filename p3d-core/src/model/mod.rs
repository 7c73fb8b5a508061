mod conv;
pub use conv::*;
