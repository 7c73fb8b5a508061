//! Named evaluation protocols: what each published code base computes, on each
//! dataset it evaluates.
//!
//! A `Protocol` is data: the order of clipping and scaling, how non-finite
//! predictions are treated, how a prediction whose size differs from the
//! ground truth is brought onto it, the arithmetic precision, and one
//! [`DatasetDefaults`] per dataset the code base has a configuration for (its
//! crop, caps and ground-truth window, with the file and flag they come from).
//! A dataset without one is refused unless the user gives the crop and caps.
//! `EvalConfig` is a protocol bound to a dataset with the user's overrides.
//! The README's preset x dataset matrix is [`matrix_markdown`]; a test keeps
//! them in step.
use crate::depth::crop::Crop;
use crate::error::{Error, Result};
use crate::eval::metric_set::MetricSet;
use crate::eval::metrics::Precision;
use crate::eval::scaling::Scaling;
use serde::Serialize;

/// Where the ground truth is evaluated before the crop is applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GtWindow {
    /// The whole ground-truth frame.
    Full,
    /// BTS: a 352x1216 KITTI-benchmark prediction is pasted into a zero canvas
    /// at the kb window of the full-size ground truth; crops are fractions of
    /// the full size, and pixels outside the pasted window are not scored.
    KbPaste,
    /// The data loader cuts the ground truth to this window first (ZoeDepth,
    /// Marigold, P3Depth on KITTI: the kb window; P3Depth on NYU: rows 45:471,
    /// cols 41:601); crops are fractions of the cut frame. A prediction of the
    /// full ground-truth size is cut with it, unless the protocol resizes.
    Cut(Crop),
}

impl GtWindow {
    pub fn name(self) -> String {
        match self {
            GtWindow::Full => "full".into(),
            GtWindow::KbPaste => "kb-paste".into(),
            GtWindow::Cut(c) => format!("cut-{}", c.name()),
        }
    }
}

/// What a protocol does with a prediction whose size differs from the
/// ground truth (after the ground-truth window).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ResizeRule {
    /// Refuse the image: the reference code would fail on the shapes.
    Refuse,
    /// ZoeDepth `compute_metrics(interpolate=True)`: `F.interpolate(pred,
    /// gt.shape, mode="bilinear", align_corners=True)`.
    BilinearAlignCorners,
    /// monodepth2: `cv2.resize` (INTER_LINEAR) of the disparity 1/pred to the
    /// ground-truth size, then depth = 1/disparity; as pip's OpenCV computes it,
    /// through Intel IPP ([`crate::depth::resize::resize_bilinear_cv2_ipp`]), which
    /// monodepth2's own outputs (shared/golden/kitti_velodyne) show.
    Disparity,
}

impl ResizeRule {
    pub fn describe(self) -> &'static str {
        match self {
            ResizeRule::Refuse => "not resized",
            ResizeRule::BilinearAlignCorners => {
                "resized onto the ground truth as ZoeDepth's compute_metrics(interpolate=True) does \
                 (bilinear, align_corners=True)"
            }
            ResizeRule::Disparity => {
                "resized as monodepth2's evaluate_depth.py does (cv2.resize of the disparity 1/pred \
                 to the ground-truth size, then 1/x)"
            }
        }
    }
}

/// A code base's configuration for one dataset: the defaults `eval` uses.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DatasetDefaults {
    pub dataset: Dataset,
    /// The crop family; [`crop_for`] turns it into the crop.
    pub split: Split,
    /// The prediction is clipped to [min_depth, max_depth] where the protocol clips.
    pub min_depth: f64,
    pub max_depth: f64,
    /// The cap with `--split garg` where it differs (the P3Depth paper: 50 m).
    pub garg_max_depth: f64,
    /// The valid ground truth is gt_min < gt < gt_max; `None` follows the caps.
    pub gt_min: Option<f64>,
    pub gt_max: Option<f64>,
    pub window: GtWindow,
    /// The arithmetic where this dataset's loader differs from the code
    /// base's others (ZoeDepth's SUN RGB-D loader: float64 ground truth);
    /// `None`: the protocol's.
    pub precision: Option<Precision>,
    /// Marigold's `--alignment_max_res`: the least-squares fit sees a
    /// nearest-subsampled copy when the frame exceeds this (see
    /// [`alignment_columns`](crate::eval::scaling::alignment_columns)); `None`: every valid pixel.
    pub alignment_max_res: Option<usize>,
    /// The ground-truth frame (height, width) the code base scores this dataset
    /// at, where its loader fixes one, with what to run to get it: `eval` notes
    /// a ground truth of another size (the number is then not the code base's).
    pub native: Option<((usize, usize), &'static str)>,
    /// The code base's file and flag these defaults come from.
    pub source: &'static str,
}

/// The defaults of one (code base, dataset) cell, with the caps as both the
/// ground-truth range and the prediction clip.
const fn cell(
    dataset: Dataset,
    split: Split,
    min_depth: f64,
    max_depth: f64,
    window: GtWindow,
    source: &'static str,
) -> DatasetDefaults {
    DatasetDefaults {
        dataset,
        split,
        min_depth,
        max_depth,
        garg_max_depth: max_depth,
        gt_min: None,
        gt_max: None,
        window,
        precision: None,
        alignment_max_res: None,
        native: None,
        source,
    }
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
    pub resize: ResizeRule,
    /// Precision of the per-pixel arithmetic (float32 arrays in most code bases).
    pub precision: Precision,
    /// Per-image values (deltas included) stored in float32 arrays (BTS).
    pub float32_results: bool,
    /// Which metrics it reports (the devkit's are not the papers').
    pub metric_set: MetricSet,
    /// The datasets the code base has a configuration for.
    #[serde(skip)]
    pub datasets: &'static [DatasetDefaults],
}

impl Protocol {
    pub fn defaults(&self, dataset: Dataset) -> Option<&'static DatasetDefaults> {
        self.datasets.iter().find(|d| d.dataset == dataset)
    }
}

const MIN_DEPTH: f64 = 1e-3;
use Dataset::{Diode, Eth3d, Kitti, Nyu, Scannet, Sunrgbd};
const KB: GtWindow = GtWindow::Cut(Crop::Kb);

const P3DEPTH_ZERO_SHOT: &str =
    "the P3Depth paper, Sec. 4.4: no crop, 10 m cap, median scaling on all four zero-shot sets";

/// The DIODE trees that reproduce each code base (`adapt diode` writes 640x480 with
/// the mask applied unless told otherwise).
const DIODE_FOR_MARIGOLD: &str = "Marigold's data_diode_all scores the 771 indoor and outdoor \
     scans at 768x1024 with DIODE's mask: adapt diode --size 1024x768 --diode-scenes all --depth-format npy";
const DIODE_FOR_ZOEDEPTH: &str = "ZoeDepth's diode_indoor scores the 325 indoor scans at \
     768x1024 and ignores DIODE's mask: adapt diode --size 1024x768 --diode-mask ignore";

const MARIGOLD_DATASETS: [DatasetDefaults; 5] = [
    cell(Nyu, Split::Eigen, MIN_DEPTH, 10.0, GtWindow::Full,
        "Marigold config/dataset_depth/data_nyu_test.yaml: eigen_valid_mask true; src/dataset/nyu_dataset.py: min_depth 1e-3, max_depth 10"),
    cell(Kitti, Split::Eigen, 1e-5, 80.0, KB,
        "Marigold config/dataset_depth/data_kitti_eigen_test.yaml: kitti_bm_crop true, valid_mask_crop eigen; src/dataset/kitti_dataset.py: min_depth 1e-5, max_depth 80"),
    cell(Scannet, Split::None, MIN_DEPTH, 10.0, GtWindow::Full,
        "Marigold config/dataset_depth/data_scannet_val.yaml: no crop; src/dataset/scannet_dataset.py: min_depth 1e-3, max_depth 10"),
    // Marigold's DIODE loader replaces the base class's valid mask
    // (min < gt < max) by DIODE's own *_depth_mask.npy; 0.6..350 only clips
    // the prediction (script/depth/eval.py). `adapt diode` writes masked
    // pixels as 0, so the mask is gt > 0.
    DatasetDefaults {
        gt_min: Some(0.0),
        gt_max: Some(f64::INFINITY),
        native: Some(((768, 1024), DIODE_FOR_MARIGOLD)),
        ..cell(Diode, Split::None, 0.6, 350.0, GtWindow::Full,
            "Marigold config/dataset_depth/data_diode_all.yaml (indoor and outdoor, native 768x1024); src/dataset/diode_dataset.py: valid = DIODE's depth mask only (written as 0 by adapt diode), min_depth 0.6, max_depth 350 clip the prediction")
    },
    DatasetDefaults {
        alignment_max_res: Some(1024),
        ..cell(Eth3d, Split::None, 1e-5, f64::INFINITY, GtWindow::Full,
            "Marigold config/dataset_depth/data_eth3d.yaml; src/dataset/eth3d_dataset.py: min_depth 1e-5, max_depth inf (inf in the ground truth is invalid); script/depth/eval/32_eval_eth3d.sh: --alignment_max_res 1024")
    },
];

/// Every preset, in the order `--protocol all` prints them.
pub const PROTOCOLS: [Protocol; 9] = [
    Protocol {
        name: "p3depth",
        reference: "P3Depth paper (CVPR 2022), Sec. 4: per-image median scaling, then caps",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::Median,
        clip_after_scaling: true,
        final_floor: None,
        resize: ResizeRule::Refuse,
        precision: Precision::F64,
        float32_results: false,
        metric_set: MetricSet::Eigen,
        datasets: &[
            cell(Nyu, Split::Eigen, MIN_DEPTH, 10.0, GtWindow::Full,
                "the P3Depth paper, Sec. 4.1: Eigen crop, 10 m"),
            DatasetDefaults {
                garg_max_depth: 50.0,
                ..cell(Kitti, Split::Eigen, MIN_DEPTH, 80.0, GtWindow::KbPaste,
                    "the P3Depth paper, Sec. 4.1: Eigen crop 80 m; --split garg: Garg crop 50 m")
            },
            cell(Scannet, Split::None, MIN_DEPTH, 10.0, GtWindow::Full, P3DEPTH_ZERO_SHOT),
            cell(Sunrgbd, Split::None, MIN_DEPTH, 10.0, GtWindow::Full, P3DEPTH_ZERO_SHOT),
            cell(Diode, Split::None, MIN_DEPTH, 10.0, GtWindow::Full, P3DEPTH_ZERO_SHOT),
            cell(Eth3d, Split::None, MIN_DEPTH, 10.0, GtWindow::Full, P3DEPTH_ZERO_SHOT),
        ],
    },
    Protocol {
        name: "p3depth-code",
        reference: "P3Depth released code src/metrics.py: ZoeDepth-style clipping, then mean scaling (no re-clip)",
        clip_before_scaling: true,
        nan_to_min: true,
        scaling: Scaling::Mean,
        clip_after_scaling: false,
        final_floor: None,
        resize: ResizeRule::Refuse,
        precision: Precision::F32,
        float32_results: false,
        metric_set: MetricSet::Eigen,
        datasets: &[
            cell(Nyu, Split::Eigen, MIN_DEPTH, 10.0, GtWindow::Cut(Crop::EigenNyu),
                "P3Depth src/data/NYU_dataset.py: depth_gt.crop((41, 45, 601, 471)); src/metrics.py: min_depth_eval 1e-3; configs/datasets/NYU_Depth_v2.yaml: DATA.MAX_DEPTH 10"),
            cell(Kitti, Split::Eigen, MIN_DEPTH, 80.0, KB,
                "P3Depth src/data/KITTI_dataset.py: do_kb_crop; src/metrics.py: Eigen fractions of the cut frame, min_depth_eval 1e-3; configs/datasets/KITTI_eigen.yaml: DATA.MAX_DEPTH 80"),
        ],
    },
    Protocol {
        name: "bts",
        reference: "BTS utils/eval_with_pngs.py",
        clip_before_scaling: true,
        nan_to_min: false,
        scaling: Scaling::None,
        clip_after_scaling: false,
        final_floor: None,
        resize: ResizeRule::Refuse,
        precision: Precision::F32,
        float32_results: true,
        metric_set: MetricSet::Eigen,
        datasets: &[
            cell(Nyu, Split::Eigen, MIN_DEPTH, 10.0, GtWindow::Full,
                "BTS README: eval_with_pngs.py --dataset nyu --min_depth_eval 1e-3 --max_depth_eval 10 --eigen_crop"),
            cell(Kitti, Split::Garg, MIN_DEPTH, 80.0, GtWindow::KbPaste,
                "BTS README: eval_with_pngs.py --dataset kitti --min_depth_eval 1e-3 --max_depth_eval 80 --do_kb_crop --garg_crop"),
        ],
    },
    Protocol {
        name: "zoedepth",
        reference: "ZoeDepth zoedepth/utils/misc.py compute_metrics (= AdaBins)",
        clip_before_scaling: true,
        nan_to_min: true,
        scaling: Scaling::None,
        clip_after_scaling: false,
        final_floor: None,
        resize: ResizeRule::BilinearAlignCorners,
        precision: Precision::F32,
        float32_results: false,
        metric_set: MetricSet::Eigen,
        datasets: &[
            cell(Nyu, Split::Eigen, MIN_DEPTH, 10.0, GtWindow::Full,
                "ZoeDepth zoedepth/utils/config.py \"nyu\": eigen_crop, min_depth_eval 1e-3, max_depth_eval 10"),
            cell(Kitti, Split::Garg, MIN_DEPTH, 80.0, KB,
                "ZoeDepth zoedepth/utils/config.py \"kitti\": do_kb_crop, garg_crop, min_depth_eval 1e-3, max_depth_eval 80"),
            // ZoeDepth's SUN RGB-D loader divides the uint16 PNG by 1000.0 into
            // float64 (its other loaders stay float32), so every term with
            // the ground truth is float64 there.
            DatasetDefaults {
                precision: Some(Precision::Mixed),
                ..cell(Sunrgbd, Split::Eigen, 0.0, 8.0, GtWindow::Full,
                    "ZoeDepth zoedepth/utils/config.py \"sunrgbd\": eigen_crop, min_depth_eval 0, max_depth_eval 8; zoedepth/data/sun_rgbd_loader.py: uint16 / 1000.0 (float64), > 8 m invalid")
            },
            DatasetDefaults {
                native: Some(((768, 1024), DIODE_FOR_ZOEDEPTH)),
                ..cell(Diode, Split::Eigen, MIN_DEPTH, 10.0, GtWindow::Full,
                "ZoeDepth zoedepth/utils/config.py \"diode_indoor\": eigen_crop, min_depth_eval 1e-3, max_depth_eval 10; zoedepth/data/diode.py: indoor scans at the native 768x1024, DIODE's mask read and not used")
            },
        ],
    },
    Protocol {
        name: "monodepth2",
        reference: "monodepth2 evaluate_depth.py --eval_split eigen (median scaling, then caps)",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::Median,
        clip_after_scaling: true,
        final_floor: None,
        resize: ResizeRule::Disparity,
        precision: Precision::F32,
        float32_results: false,
        metric_set: MetricSet::Eigen,
        datasets: &[cell(Kitti, Split::Garg, MIN_DEPTH, 80.0, GtWindow::Full,
            "monodepth2 evaluate_depth.py --eval_split eigen: MIN_DEPTH 1e-3, MAX_DEPTH 80, Garg crop (np.int32 fractions)")],
    },
    Protocol {
        name: "monodepth2-benchmark",
        reference: "monodepth2 evaluate_depth.py --eval_split eigen_benchmark (gt > 0, median scaling, then caps)",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::Median,
        clip_after_scaling: true,
        final_floor: None,
        resize: ResizeRule::Disparity,
        precision: Precision::F32,
        float32_results: false,
        metric_set: MetricSet::Eigen,
        datasets: &[DatasetDefaults {
            gt_min: Some(0.0),
            gt_max: Some(f64::INFINITY),
            ..cell(Kitti, Split::None, MIN_DEPTH, 80.0, GtWindow::Full,
                "monodepth2 evaluate_depth.py --eval_split eigen_benchmark: mask = gt_depth > 0 (no crop, no gt cap); pred clipped to [MIN_DEPTH 1e-3, MAX_DEPTH 80]")
        }],
    },
    Protocol {
        name: "marigold",
        reference: "Marigold script/depth/eval.py --alignment least_square: clip to caps, clip >= 1e-6",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::Lstsq,
        clip_after_scaling: true,
        final_floor: Some(1e-6),
        resize: ResizeRule::Refuse,
        precision: Precision::F32,
        float32_results: false,
        metric_set: MetricSet::Eigen,
        datasets: &MARIGOLD_DATASETS,
    },
    Protocol {
        name: "marigold-disparity",
        reference: "Marigold script/depth/eval.py --alignment least_square_disparity (the prediction is a disparity)",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::LstsqDisparity,
        clip_after_scaling: true,
        final_floor: Some(1e-6),
        resize: ResizeRule::Refuse,
        precision: Precision::F32,
        float32_results: false,
        metric_set: MetricSet::Eigen,
        datasets: &MARIGOLD_DATASETS,
    },
    Protocol {
        name: "kitti-devkit",
        reference: "KITTI depth prediction devkit cpp/evaluate_depth.cpp depthError (the evaluation server's numbers)",
        clip_before_scaling: false,
        nan_to_min: false,
        scaling: Scaling::None,
        clip_after_scaling: false,
        final_floor: None,
        resize: ResizeRule::Refuse,
        precision: Precision::F32,
        float32_results: false,
        metric_set: MetricSet::KittiDevkit,
        datasets: &[DatasetDefaults {
            gt_min: Some(0.0),
            gt_max: Some(f64::INFINITY),
            ..cell(Kitti, Split::None, 0.0, f64::INFINITY, GtWindow::Full,
                "KITTI devkit_depth.zip cpp/evaluate_depth.cpp depthError: every ground-truth pixel with a value, no caps, no crop; cpp/io_depth.h interpolateBackground() of the prediction; files paired by sorted index")
        }],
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
    /// iBims-1 as its files come (`NAME.mat`), scored by the `ibims` protocol
    /// only ([`crate::eval::ibims`]).
    Ibims,
    Generic,
}

impl Dataset {
    pub const ALL: [Dataset; 8] = [
        Nyu,
        Kitti,
        Scannet,
        Sunrgbd,
        Diode,
        Eth3d,
        Dataset::Ibims,
        Dataset::Generic,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Dataset::Nyu => "nyu",
            Dataset::Kitti => "kitti",
            Dataset::Scannet => "scannet",
            Dataset::Sunrgbd => "sunrgbd",
            Dataset::Diode => "diode",
            Dataset::Eth3d => "eth3d",
            Dataset::Ibims => "ibims",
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
}

/// The crop family: KITTI's Garg or Eigen crop, the NYU Eigen crop, or none.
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

/// The crop a split means on a dataset, measured on the frame after `window`.
pub fn crop_for(split: Split, dataset: Dataset, window: GtWindow) -> Result<Crop> {
    Ok(match (dataset, split) {
        (Dataset::Kitti, Split::Garg) => Crop::Garg,
        (Dataset::Kitti, Split::Eigen) => Crop::EigenKitti,
        (_, Split::Garg) => {
            return Err(Error::Invalid(format!(
                "--split garg is a KITTI crop; dataset {} has none (use --crop garg to force it)",
                dataset.name()
            )))
        }
        // P3Depth's NYU loader has already cut the ground truth to the Eigen window.
        (_, Split::Eigen) if window == GtWindow::Cut(Crop::EigenNyu) => Crop::None,
        (_, Split::Eigen) => Crop::EigenNyu,
        (_, Split::None) => Crop::None,
    })
}

/// Explicit command-line choices that override a preset.
#[derive(Clone, Copy, Debug, Default)]
pub struct Overrides {
    pub split: Option<Split>,
    pub min_depth: Option<f64>,
    pub max_depth: Option<f64>,
    pub gt_min: Option<f64>,
    pub gt_max: Option<f64>,
    pub crop: Option<Crop>,
    pub scaling: Option<Scaling>,
    /// `--alignment-max-res N`; `Some(0)` turns the preset's subsampling off.
    pub alignment_max_res: Option<usize>,
}

impl Overrides {
    /// The flags that stand in for a missing dataset configuration.
    fn replace_a_config(&self) -> bool {
        self.crop.is_some() && self.min_depth.is_some() && self.max_depth.is_some()
    }
}

/// A protocol bound to a dataset: everything one score needs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalConfig {
    pub protocol: Protocol,
    pub dataset: Dataset,
    pub split: Split,
    pub crop: Crop,
    /// The prediction clip range (the caps).
    pub min_depth: f64,
    pub max_depth: f64,
    /// The valid ground truth: gt_min < gt < gt_max.
    pub gt_min: f64,
    pub gt_max: f64,
    pub window: GtWindow,
    /// The least-squares fit's subsampling (Marigold's `--alignment_max_res`).
    pub alignment_max_res: Option<usize>,
    /// [`DatasetDefaults::native`].
    #[serde(skip)]
    pub native: Option<((usize, usize), &'static str)>,
    /// Where the defaults came from (the code base's file and flag), or "command line".
    pub source: &'static str,
    /// `--depth-bands`: ground-truth depth bands [a, b) in metres, each scored
    /// on its own after the whole image's scaling; empty for none.
    pub bands: Vec<(f64, f64)>,
    /// Fill [`crate::eval::ImageScore::mean_gt_depth`] (`eval --report`'s
    /// scatter); it costs the float32 one-pass path.
    pub scene_depth: bool,
}

/// Parses `--depth-bands 0,5,10` into the bands [0, 5), [5, 10): at least two
/// finite, strictly increasing edges in metres, none negative.
pub fn parse_bands(text: &str) -> Result<Vec<(f64, f64)>> {
    let edges: Vec<f64> = text
        .split(',')
        .map(|e| {
            let e = e.trim();
            e.parse::<f64>().map_err(|_| {
                Error::Invalid(format!(
                    "--depth-bands: {e:?} is not a number (give edges in metres, e.g. 0,5,10)"
                ))
            })
        })
        .collect::<Result<_>>()?;
    if edges.len() < 2 {
        return Err(Error::Invalid(
            "--depth-bands needs at least two edges, e.g. 0,5,10".into(),
        ));
    }
    if let Some(w) = edges.windows(2).find(|w| !(w[0] < w[1])) {
        return Err(Error::Invalid(format!(
            "--depth-bands edges must increase strictly, got {} then {}",
            w[0], w[1]
        )));
    }
    if edges.iter().any(|e| !e.is_finite() || *e < 0.0) {
        return Err(Error::Invalid(
            "--depth-bands edges must be finite and not negative".into(),
        ));
    }
    Ok(edges.windows(2).map(|w| (w[0], w[1])).collect())
}

impl EvalConfig {
    /// The code base's own configuration for the dataset, with explicit
    /// overrides on top. A dataset the code base has no configuration for is
    /// refused unless --crop, --min-depth and --max-depth are all given.
    pub fn resolve(protocol: &Protocol, dataset: Dataset, ov: Overrides) -> Result<Self> {
        let defaults = match protocol.defaults(dataset) {
            Some(d) => *d,
            None if ov.replace_a_config() => DatasetDefaults {
                window: if dataset == Dataset::Kitti {
                    GtWindow::KbPaste
                } else {
                    GtWindow::Full
                },
                ..cell(
                    dataset,
                    Split::None,
                    MIN_DEPTH,
                    10.0,
                    GtWindow::Full,
                    "command line",
                )
            },
            None => return Err(no_config(protocol, dataset)),
        };
        let split = ov.split.unwrap_or(defaults.split);
        let crop = match ov.crop {
            Some(c) => c,
            None => crop_for(split, dataset, defaults.window)?,
        };
        let cap = if split == Split::Garg {
            defaults.garg_max_depth
        } else {
            defaults.max_depth
        };
        let min_depth = ov.min_depth.unwrap_or(defaults.min_depth);
        let max_depth = ov.max_depth.unwrap_or(cap);
        let mut protocol = protocol.clone();
        if let Some(s) = ov.scaling {
            protocol.scaling = s;
        }
        if let Some(p) = defaults.precision {
            protocol.precision = p;
        }
        let alignment_max_res = match ov.alignment_max_res {
            Some(0) => None,
            Some(n) => Some(n),
            None => defaults.alignment_max_res,
        };
        let cfg = EvalConfig {
            protocol,
            dataset,
            split,
            crop,
            min_depth,
            max_depth,
            gt_min: ov.gt_min.or(defaults.gt_min).unwrap_or(min_depth),
            gt_max: ov.gt_max.or(defaults.gt_max).unwrap_or(max_depth),
            window: defaults.window,
            alignment_max_res,
            native: defaults.native,
            source: defaults.source,
            bands: Vec::new(),
            scene_depth: false,
        };
        if !(cfg.min_depth >= 0.0 && cfg.min_depth < cfg.max_depth) {
            return Err(Error::Invalid(format!(
                "depth caps must satisfy 0 <= min < max, got min {} and max {}",
                cfg.min_depth, cfg.max_depth
            )));
        }
        if !(cfg.gt_min >= 0.0 && cfg.gt_min < cfg.gt_max) {
            return Err(Error::Invalid(format!(
                "the valid ground-truth range must satisfy 0 <= min < max, got {} and {}",
                cfg.gt_min, cfg.gt_max
            )));
        }
        Ok(cfg)
    }
}

fn no_config(protocol: &Protocol, dataset: Dataset) -> Error {
    let has: Vec<_> = protocol.datasets.iter().map(|d| d.dataset.name()).collect();
    Error::Invalid(format!(
        "the {} protocol has no configuration for {} ({} evaluates {}): pass --crop, --min-depth \
         and --max-depth to apply its arithmetic with your own crop and caps, e.g. --crop none \
         --min-depth 1e-3 --max-depth 10",
        protocol.name,
        dataset.name(),
        protocol.reference.split(' ').next().unwrap_or(protocol.name),
        has.join(", ")
    ))
}

/// The presets `--protocol all` runs on a dataset, and the ones it skips.
pub fn presets_for(dataset: Dataset, ov: &Overrides) -> (Vec<&'static Protocol>, Vec<&'static str>) {
    let (mut run, mut skipped) = (Vec::new(), Vec::new());
    // `all` compares the papers' protocols; the devkit's metrics are others
    // and are asked for by name.
    for p in PROTOCOLS.iter().filter(|p| p.metric_set == MetricSet::Eigen) {
        if p.defaults(dataset).is_some() || ov.replace_a_config() {
            run.push(p);
        } else {
            skipped.push(p.name);
        }
    }
    (run, skipped)
}

/// The preset x dataset matrix as the README prints it.
pub fn matrix_markdown() -> String {
    let datasets = &Dataset::ALL[..6];
    let mut out = String::from("| preset |");
    for d in datasets {
        out += &format!(" {} |", d.name());
    }
    out += "\n|---|";
    out += &"---|".repeat(datasets.len());
    out += "\n";
    for p in PROTOCOLS.iter() {
        out += &format!("| `{}` |", p.name);
        for &d in datasets {
            out += &match p.defaults(d) {
                Some(c) => format!(" {} |", describe_cell(p, c)),
                None => " no config |".to_string(),
            };
        }
        out += "\n";
    }
    out
}

fn describe_cell(p: &Protocol, c: &DatasetDefaults) -> String {
    let crop = crop_for(c.split, c.dataset, c.window).expect("presets name valid splits");
    let mut parts = Vec::new();
    match c.window {
        GtWindow::Cut(Crop::Kb) => parts.push("gt cut to kb".to_string()),
        GtWindow::Cut(w) => parts.push(format!("gt cut to {}", w.name())),
        GtWindow::KbPaste => parts.push("kb paste".to_string()),
        GtWindow::Full => {}
    }
    parts.push(format!("crop {}", crop.name()));
    let num = |v: f64| {
        if v.is_infinite() {
            "inf".to_string()
        } else if v > 0.0 && v < 0.01 {
            format!("{v:e}")
        } else {
            format!("{v}")
        }
    };
    let mut caps = format!("{}..{}", num(c.min_depth), num(c.max_depth));
    if c.garg_max_depth != c.max_depth {
        caps += &format!(" (garg {})", num(c.garg_max_depth));
    }
    parts.push(caps);
    if c.gt_min.is_some() || c.gt_max.is_some() {
        let lo = num(c.gt_min.unwrap_or(c.min_depth));
        let hi = c.gt_max.unwrap_or(c.max_depth);
        parts.push(if hi.is_infinite() {
            format!("valid gt > {lo}, no gt cap")
        } else {
            format!("valid {lo} < gt < {}", num(hi))
        });
    }
    if p.scaling != Scaling::None {
        parts.push(p.scaling.name().to_string());
    }
    if p.metric_set == MetricSet::KittiDevkit {
        parts.push("prediction holes interpolated, the devkit's metrics".to_string());
    }
    if let Some(n) = c.alignment_max_res {
        parts.push(format!("fit on columns subsampled to {n} px"));
    }
    if c.precision == Some(Precision::Mixed) {
        parts.push("float64 gt".to_string());
    }
    if let Some(((h, w), _)) = c.native {
        parts.push(format!("native {h}x{w}"));
    }
    parts.join(", ")
}

/// Where each preset's defaults come from, for `eval --help`.
pub fn sources_text() -> String {
    let mut out = String::new();
    for (i, p) in PROTOCOLS.iter().enumerate() {
        if let Some(prev) = PROTOCOLS[..i].iter().find(|q| q.datasets == p.datasets) {
            out += &format!("  {}: the datasets of {}\n", p.name, prev.name);
            continue;
        }
        out += &format!("  {}:\n", p.name);
        for c in p.datasets {
            out += &format!("    {}: {}\n", c.dataset.name(), c.source);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resolve(name: &str, dataset: Dataset, ov: Overrides) -> Result<EvalConfig> {
        EvalConfig::resolve(protocol(name).unwrap(), dataset, ov)
    }

    #[test]
    fn defaults_follow_the_code_base_and_dataset() {
        let d = Overrides::default();
        let c = resolve("p3depth", Nyu, d).unwrap();
        assert_eq!((c.crop, c.min_depth, c.max_depth), (Crop::EigenNyu, 1e-3, 10.0));
        let c = resolve("p3depth", Kitti, d).unwrap();
        assert_eq!((c.crop, c.max_depth), (Crop::EigenKitti, 80.0));
        let garg = Overrides {
            split: Some(Split::Garg),
            ..d
        };
        let c = resolve("p3depth", Kitti, garg).unwrap();
        assert_eq!((c.crop, c.max_depth), (Crop::Garg, 50.0));
        for name in ["bts", "zoedepth", "monodepth2"] {
            let c = resolve(name, Kitti, d).unwrap();
            assert_eq!((c.crop, c.max_depth), (Crop::Garg, 80.0), "{name}");
            let c = resolve(name, Kitti, garg).unwrap();
            assert_eq!((c.crop, c.max_depth), (Crop::Garg, 80.0), "{name}");
        }
        let c = resolve("monodepth2-benchmark", Kitti, d).unwrap();
        assert_eq!((c.crop, c.gt_min, c.gt_max), (Crop::None, 0.0, f64::INFINITY));
        assert_eq!((c.min_depth, c.max_depth), (1e-3, 80.0));
        let c = resolve("p3depth-code", Nyu, d).unwrap();
        assert_eq!((c.crop, c.window), (Crop::None, GtWindow::Cut(Crop::EigenNyu)));
        let c = resolve("zoedepth", Sunrgbd, d).unwrap();
        assert_eq!((c.crop, c.gt_min, c.gt_max), (Crop::EigenNyu, 0.0, 8.0));
        let c = resolve("marigold", Eth3d, d).unwrap();
        assert_eq!(
            (c.crop, c.min_depth, c.max_depth),
            (Crop::None, 1e-5, f64::INFINITY)
        );
    }

    #[test]
    fn flags_override_and_missing_configs_are_refused() {
        let ov = Overrides {
            max_depth: Some(50.0),
            crop: Some(Crop::None),
            ..Default::default()
        };
        let c = resolve("bts", Kitti, ov).unwrap();
        assert_eq!((c.crop, c.max_depth, c.gt_max), (Crop::None, 50.0, 50.0));
        let c = resolve("monodepth2-benchmark", Kitti, ov).unwrap();
        assert_eq!((c.max_depth, c.gt_max), (50.0, f64::INFINITY), "no gt cap stays");
        let err = resolve("bts", Scannet, Overrides::default())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("--crop, --min-depth") && err.contains("nyu, kitti"),
            "{err}"
        );
        let full = Overrides {
            min_depth: Some(1e-3),
            ..ov
        };
        assert!(resolve("bts", Scannet, full).is_ok());
        assert!(resolve(
            "p3depth",
            Nyu,
            Overrides {
                split: Some(Split::Garg),
                ..Default::default()
            }
        )
        .is_err());
        assert!(protocol("nope").is_err());
        let (run, skipped) = presets_for(Scannet, &Overrides::default());
        assert_eq!(
            run.iter().map(|p| p.name).collect::<Vec<_>>(),
            ["p3depth", "marigold", "marigold-disparity"]
        );
        assert_eq!(skipped.len(), 5);
    }
}
