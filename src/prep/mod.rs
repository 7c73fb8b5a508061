//! Data preparation: from a dataset's own files to the ground truth and the
//! layout that `eval` and `infer` read.
//!
//! - [`nyu`]: the official NYU Depth v2 labeled set (`nyu_depth_v2_labeled.mat`)
//!   and its split, extracted to BTS's `official_splits/` tree or a flat folder;
//! - [`inpaint`]: the NYU toolbox's colorization fill (dense ground truth),
//!   exact and fast;
//! - [`kitti`]: KITTI raw, the Velodyne ground truth exactly as monodepth2's
//!   `generate_depth_map` makes it, and its `gt_depths.npz`;
//! - [`adapt`]: the zero-shot test sets (ScanNet, SUN-RGBD, DIODE, ETH3D, NYU,
//!   KITTI) to one normalized layout with a manifest.
//!
//! Filling the holes of a tiny raw depth map, as `p3d-tools inpaint` does for
//! each frame:
//!
//! ```
//! use p3d_tools::prep::inpaint::{FillOptions, FillSolver};
//!
//! let (w, h) = (4, 3);
//! let rgb = vec![128u8; w * h * 3]; // interleaved RGB, row-major
//! let mut depth = vec![2.0f32; w * h];
//! depth[5] = 0.0; // a hole: 0 is "no measurement"
//! let solver = FillSolver::new(w, h)?;
//! let filled = solver.fill(&rgb, &depth, &FillOptions::default())?;
//! assert!((filled[5] - 2.0).abs() < 1e-6); // a flat scene fills flat
//! # Ok::<(), p3d_tools::prep::inpaint::FillError>(())
//! ```
pub mod adapt;
pub mod inpaint;
pub mod kitti;
pub mod nyu;
