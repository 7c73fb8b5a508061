//! Evaluation: scoring depth predictions exactly the way each published code
//! base does. The modules follow the pipeline, in the order the data passes:
//!
//! ```text
//! protocol -> pairs -> score -> metrics (scaling) -> result -> report -> paper_table / html
//! ```
//!
//! - [`protocol`]: the presets as data (crop, caps, clipping order, scaling,
//!   resize rule, precision) per code base and dataset, resolved into one
//!   [`protocol::EvalConfig`];
//! - [`pairs`]: which prediction goes with which ground truth (directories or
//!   a split file);
//! - [`score`](mod@score): one pair under one config, and whole sets in parallel;
//! - [`metrics`] with [`scaling`] and [`logs`]: the error metrics on the valid
//!   pixels, in the code base's precision and order; [`metric_set`] names them
//!   (the papers' suite or [`kitti_devkit`]'s, the KITTI benchmark's own);
//! - [`result`]: what scoring produces ([`ImageScore`], [`ProtocolResult`],
//!   [`Failure`]), below both the scorer and the reports;
//! - [`report`] (table, JSON, CSV, Parquet), [`stats`] (bootstrap,
//!   permutation test), [`paper_table`] (LaTeX/Markdown), [`html`] (the worst
//!   images).
//!
//! Scoring one pair under a preset, as `eval --dataset nyu --protocol bts`
//! does for each image:
//!
//! ```
//! use p3d_tools::eval::protocol::{protocol, Dataset, EvalConfig, Overrides};
//! use p3d_tools::eval::score;
//! use p3d_tools::DepthMap;
//!
//! let cfg = EvalConfig::resolve(protocol("bts")?, Dataset::Nyu, Overrides::default())?;
//! let gt = DepthMap::new(640, 480, vec![2.0; 640 * 480])?;
//! let pred = DepthMap::new(640, 480, vec![2.2; 640 * 480])?;
//! let s = score(&gt, &pred, &cfg).expect("a pair of the same size scores");
//! assert!((s.metrics.abs_rel - 0.1).abs() < 1e-6);
//! assert_eq!(s.metrics.d1, 1.0);
//! assert!(s.valid_pixels < 640 * 480); // the Eigen crop
//! # Ok::<(), p3d_tools::Error>(())
//! ```
pub mod compare;
pub mod html;
pub mod ibims;
pub mod kitti_devkit;
pub mod logs;
pub mod merge;
pub mod metric_set;
pub mod metrics;
pub mod pairs;
pub mod paper_table;
pub mod protocol;
pub mod report;
pub mod request;
pub mod result;
pub mod scaling;
pub mod score;
pub(crate) mod scratch;
pub mod stacked;
pub mod stats;

pub use result::{BandMean, BandScore, Bootstrap, Failure, ImageScore, ProtocolResult, ScoreError};
pub use score::{score, score_pairing, score_sets, score_views};
