//! Named evaluation protocols: what each published code base computes.
//!
//! A `Protocol` is data: the order of clipping and scaling, how non-finite
//! predictions are treated, how a 352x1216 KITTI-benchmark prediction meets a
//! full-size ground truth, and the arithmetic precision. `EvalConfig` adds the
//! dataset-dependent crop and caps. The README's protocol table mirrors
//! `PROTOCOLS`; keep them in step.
use crate::crop::Crop;
use crate::error::{Error, Result};
use crate::metrics::Precision;
use crate::scaling::Scaling;
use serde::Serialize;

/// How a 352x1216 prediction is matched with a larger KITTI ground truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum KbHandling {
    /// BTS: paste the prediction into a zero canvas at the kb window of the
    /// full-size ground truth; crops are fractions of the full size.
    Paste,
    /// AdaBins/ZoeDepth: cut the ground truth to the kb window; crops are
    /// fractions of 352x1216. Full-size predictions are cut too.
    CropGt,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Protocol {
    pub name: &'static str,
    /// The code base (file and function) whose numbers this reproduces.
    pub reference: &'static str,
    /// Clip the prediction to [min, max] (-inf -> min, +inf -> max) before scaling.
    pub clip_before_scaling: bool,
    /// Replace NaN predictions by min depth (ZoeDepth). Otherwise NaN inside
    /// the valid region makes the image fail: the reference would print NaN.
    pub nan_to_min: bool,
    pub scaling: Scaling,
    /// Clip the scaled prediction to [min, max] after scaling.
    pub clip_after_scaling: bool,
    /// A last floor on the prediction (Marigold clips at 1e-6).
    pub final_floor: Option<f64>,
    pub kb: KbHandling,
    /// Precision of the per-pixel arithmetic (float32 arrays in most code bases).
    pub precision: Precision,
    /// Per-image values (deltas included) stored in float32 arrays (BTS).
    pub float32_results: bool,
    /// Caps on KITTI: (min depth, max depth with --split garg).
    pub kitti_min_depth: f64,
    pub kitti_garg_max_depth: f64,
}

const MIN_DEPTH: f64 = 1e-3;

/// Every preset, in the order `--protocol all` prints them.
pub const PROTOCOLS: [Protocol; 6] = [
    Protocol {
        name: "p3depth",
        reference: "P3Depth paper (CVPR 2022), Sec. 4: per-image median scaling, then caps",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::Median,
        clip_after_scaling: true,
        final_floor: None,
        kb: KbHandling::Paste,
        precision: Precision::F64,
        float32_results: false,
        kitti_min_depth: MIN_DEPTH,
        kitti_garg_max_depth: 50.0,
    },
    Protocol {
        name: "p3depth-code",
        reference: "P3Depth released code: ZoeDepth-style clipping, then mean scaling (no re-clip)",
        clip_before_scaling: true,
        nan_to_min: true,
        scaling: Scaling::Mean,
        clip_after_scaling: false,
        final_floor: None,
        kb: KbHandling::CropGt,
        precision: Precision::F32,
        float32_results: false,
        kitti_min_depth: MIN_DEPTH,
        kitti_garg_max_depth: 50.0,
    },
    Protocol {
        name: "bts",
        reference: "BTS utils/eval_with_pngs.py",
        clip_before_scaling: true,
        nan_to_min: false,
        scaling: Scaling::None,
        clip_after_scaling: false,
        final_floor: None,
        kb: KbHandling::Paste,
        precision: Precision::F32,
        float32_results: true,
        kitti_min_depth: MIN_DEPTH,
        kitti_garg_max_depth: 50.0,
    },
    Protocol {
        name: "zoedepth",
        reference: "ZoeDepth zoedepth/utils/misc.py compute_metrics (= AdaBins)",
        clip_before_scaling: true,
        nan_to_min: true,
        scaling: Scaling::None,
        clip_after_scaling: false,
        final_floor: None,
        kb: KbHandling::CropGt,
        precision: Precision::F32,
        float32_results: false,
        kitti_min_depth: MIN_DEPTH,
        kitti_garg_max_depth: 80.0,
    },
    Protocol {
        name: "monodepth2",
        reference: "monodepth2 evaluate_depth.py (median scaling, then caps)",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::Median,
        clip_after_scaling: true,
        final_floor: None,
        kb: KbHandling::Paste,
        precision: Precision::F32,
        float32_results: false,
        kitti_min_depth: MIN_DEPTH,
        kitti_garg_max_depth: 80.0,
    },
    Protocol {
        name: "marigold",
        reference: "Marigold eval: align_depth_least_square, clip to caps, clip >= 1e-6",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::Lstsq,
        clip_after_scaling: true,
        final_floor: Some(1e-6),
        kb: KbHandling::CropGt,
        precision: Precision::F32,
        float32_results: false,
        kitti_min_depth: 1e-5,
        kitti_garg_max_depth: 80.0,
    },
];

pub fn protocol(name: &str) -> Result<&'static Protocol> {
    PROTOCOLS.iter().find(|p| p.name == name).ok_or_else(|| {
        let names: Vec<_> = PROTOCOLS.iter().map(|p| p.name).collect();
        Error::Invalid(format!(
            "unknown protocol {name:?}; known: {}, all",
            names.join(", ")
        ))
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Dataset {
    Nyu,
    Kitti,
    Scannet,
    Sunrgbd,
    Diode,
    Eth3d,
    Generic,
}

impl Dataset {
    pub fn name(self) -> &'static str {
        match self {
            Dataset::Nyu => "nyu",
            Dataset::Kitti => "kitti",
            Dataset::Scannet => "scannet",
            Dataset::Sunrgbd => "sunrgbd",
            Dataset::Diode => "diode",
            Dataset::Eth3d => "eth3d",
            Dataset::Generic => "generic",
        }
    }

    /// PNG value per metre in this dataset's files (KITTI 1/256 m, else mm).
    pub fn png_scale(self) -> f32 {
        match self {
            Dataset::Kitti => 256.0,
            _ => 1000.0,
        }
    }

    pub fn default_split(self) -> Split {
        match self {
            Dataset::Nyu | Dataset::Kitti => Split::Eigen,
            _ => Split::None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Eigen,
    Garg,
    None,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Eigen => "eigen",
            Split::Garg => "garg",
            Split::None => "none",
        }
    }
}

/// Explicit command-line choices that override a preset.
#[derive(Clone, Copy, Debug, Default)]
pub struct Overrides {
    pub min_depth: Option<f64>,
    pub max_depth: Option<f64>,
    pub crop: Option<Crop>,
    pub scaling: Option<Scaling>,
}

/// A protocol bound to a dataset and split: everything one score needs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalConfig {
    pub protocol: Protocol,
    pub dataset: Dataset,
    pub split: Split,
    pub crop: Crop,
    pub min_depth: f64,
    pub max_depth: f64,
}

impl EvalConfig {
    /// The defaults follow the dataset and split (NYU: Eigen crop, 10 m; KITTI
    /// garg: Garg crop, 50 m as in the P3Depth paper, or 80 m where the code
    /// base always uses 80; KITTI eigen: Eigen crop, 80 m; zero-shot indoor
    /// sets: 10 m, no crop; min depth 1e-3). Explicit overrides win.
    pub fn resolve(protocol: &Protocol, dataset: Dataset, split: Split, ov: Overrides) -> Result<Self> {
        let (crop, min_depth, max_depth) = match (dataset, split) {
            (Dataset::Kitti, Split::Garg) => (
                Crop::Garg,
                protocol.kitti_min_depth,
                protocol.kitti_garg_max_depth,
            ),
            (Dataset::Kitti, Split::Eigen) => (Crop::EigenKitti, protocol.kitti_min_depth, 80.0),
            (Dataset::Kitti, Split::None) => (Crop::None, protocol.kitti_min_depth, 80.0),
            (_, Split::Garg) => {
                return Err(Error::Invalid(format!(
                    "--split garg is a KITTI crop; dataset {} has none (use --crop garg to force it)",
                    dataset.name()
                )))
            }
            (Dataset::Generic, Split::Eigen) => (Crop::EigenNyu, MIN_DEPTH, f64::INFINITY),
            (Dataset::Generic, Split::None) => (Crop::None, MIN_DEPTH, f64::INFINITY),
            (_, Split::Eigen) => (Crop::EigenNyu, MIN_DEPTH, 10.0),
            (_, Split::None) => (Crop::None, MIN_DEPTH, 10.0),
        };
        let mut protocol = protocol.clone();
        if let Some(s) = ov.scaling {
            protocol.scaling = s;
        }
        let cfg = EvalConfig {
            protocol,
            dataset,
            split,
            crop: ov.crop.unwrap_or(crop),
            min_depth: ov.min_depth.unwrap_or(min_depth),
            max_depth: ov.max_depth.unwrap_or(max_depth),
        };
        if !(cfg.min_depth >= 0.0 && cfg.min_depth < cfg.max_depth) {
            return Err(Error::Invalid(format!(
                "depth caps must satisfy 0 <= min < max, got min {} and max {}",
                cfg.min_depth, cfg.max_depth
            )));
        }
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_dataset_and_split() {
        let p = protocol("p3depth").unwrap();
        let c = EvalConfig::resolve(p, Dataset::Nyu, Split::Eigen, Overrides::default()).unwrap();
        assert_eq!((c.crop, c.min_depth, c.max_depth), (Crop::EigenNyu, 1e-3, 10.0));
        let c = EvalConfig::resolve(p, Dataset::Kitti, Split::Garg, Overrides::default()).unwrap();
        assert_eq!((c.crop, c.max_depth), (Crop::Garg, 50.0));
        let c = EvalConfig::resolve(p, Dataset::Kitti, Split::Eigen, Overrides::default()).unwrap();
        assert_eq!((c.crop, c.max_depth), (Crop::EigenKitti, 80.0));
        let ov = Overrides {
            max_depth: Some(80.0),
            crop: Some(Crop::None),
            ..Default::default()
        };
        let c = EvalConfig::resolve(p, Dataset::Kitti, Split::Garg, ov).unwrap();
        assert_eq!((c.crop, c.max_depth), (Crop::None, 80.0));
        assert!(EvalConfig::resolve(p, Dataset::Nyu, Split::Garg, Overrides::default()).is_err());
        assert!(protocol("nope").is_err());
    }
}
