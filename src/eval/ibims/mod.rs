//! The iBims-1 protocol (Koch et al., ECCV Workshops 2018), as the official
//! "Ibims Evaluation Script v0.9" computes it.
pub mod canny;
pub mod distance;
