//! p3d-tools: data preparation, evaluation and inference for supervised
//! monocular depth estimation in the setting of P3Depth (CVPR 2022).
//!
//! The library is laid out by stage; data flows one way, from files through
//! the depth maps in memory to an operation and back to files:
//!
//! ```text
//! io (decode) -> depth::DepthMap -> prep | infer | eval | viz -> io (encode, atomically)
//! ```
//!
//! | module | stage |
//! |---|---|
//! | [`error`], [`progress`], [`batch`] | shared plumbing: errors that name the file, progress bars, the parallel batch runner |
//! | [`depth`] | [`DepthMap`] and its geometry: [`depth::crop`] (Eigen/Garg/KB windows), [`depth::resize`] (depth nearest, RGB area/bilinear, intrinsics) |
//! | [`io`] | file formats (PNG, EXR, NPY, PFM, JPEG) and the atomic writer |
//! | [`prep`] | data preparation: [`prep::nyu`] (the labeled `.mat`), [`prep::inpaint`] (the toolbox fill), [`prep::adapt`] (zero-shot test sets) |
//! | [`infer`] | the framing around the network (crops, canvases); the network is `p3d-core` |
//! | [`eval`] | the protocol pipeline: protocol -> pairs -> score -> metrics -> report -> tables / HTML |
//! | [`viz`] | pictures of depth and point clouds |
//! | [`submission`] | benchmark uploads: the KITTI depth-prediction zip, checked as the server checks it |
//!
//! A lower module never imports a higher one: `depth` and `io` know nothing of
//! the stages, and no stage imports `cmd/` (the binary's subcommands).
//!
//! ```
//! use p3d_tools::DepthMap;
//!
//! // 2 x 3 metres; 0 is "no measurement", as in the files.
//! let map = DepthMap::new(3, 2, vec![1.0, 0.0, 2.0, 3.0, 4.0, 0.0])?;
//! assert_eq!((map.width(), map.height()), (3, 2));
//! assert_eq!(map.get(0, 1), 0.0); // row 0, column 1
//! # Ok::<(), p3d_tools::Error>(())
//! ```
pub mod batch;
pub mod depth;
pub mod error;
pub mod eval;
pub mod infer;
pub mod io;
pub mod prep;
pub mod progress;
pub mod submission;
pub mod viz;

pub use depth::{DepthMap, DepthView, Rect};
pub use error::{Error, Result};
