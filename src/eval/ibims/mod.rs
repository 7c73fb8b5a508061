//! The iBims-1 protocol (Koch et al., "Evaluation of CNN-based Single-Image
//! Depth Estimation Methods", ECCV Workshops 2018), as the official "Ibims
//! Evaluation Script v0.9" computes it: besides the global errors, the
//! geometry of the prediction: planarity and orientation errors on annotated
//! planes, depth-boundary accuracy and completeness against annotated edges,
//! and directed depth errors around a plane at 3 m.
//!
//! ```text
//! scene (NAME.mat, prediction) -> valid mask V -> global + directed errors (on V, work dtype)
//!                                              -> boundary errors (unmasked prediction, Canny)
//!                                              -> plane fits (per annotated plane, on V)
//! images -> dataset figures: per-image nanmean; planes pooled over all images
//! ```
//!
//! Quirks of v0.9 that are kept, each in one place:
//! - the work dtype is numpy's promotion: float32 only when ground truth and
//!   prediction are both single ([`score_image`]);
//! - NaN predictions are 0, "no prediction"; negative ones are valid (they
//!   count as accurate for thr1-3 and make the image's log10 NaN) ([`global`]);
//! - the boundary errors take the *unmasked* prediction, so Canny sees the
//!   invalid regions and the NaN holes ([`boundary_errors`]);
//! - the 5 % plane rule divides by a hard-coded 640 x 480 ([`planes`]);
//! - plane errors are pooled over planes, the others averaged over images
//!   ([`IbimsResult::mean`]).
pub mod canny;
pub mod dataset;
pub mod distance;
pub mod global;
pub mod numpy;
pub mod picture;
pub mod planes;
pub mod report;
pub mod scene;

use numpy::{nanmean, pairwise_sum, Real};
use scene::{Depth, PlaneKind, Scene};

/// The script's printed names, in its printout order (the order of `--json`
/// `metrics` and of the table).
pub const NAMES: [&str; 14] = [
    "rel", "sq_rel", "rms", "log10", "thr1", "thr2", "thr3", "dde_0", "dde_p", "dde_m", "pe_fla", "pe_ori",
    "dbe_acc", "dbe_com",
];

/// The units of [`NAMES`], in the same order.
pub const UNITS: [&str; 14] = [
    "fraction", "m", "m", "log10", "fraction", "fraction", "fraction", "fraction", "fraction", "fraction",
    "cm", "deg", "px", "px",
];

/// The per-image metrics (all but the pooled plane errors), in [`NAMES`] order
/// without `pe_fla` and `pe_ori`.
pub const IMAGE_NAMES: [&str; 12] = [
    "rel", "sq_rel", "rms", "log10", "thr1", "thr2", "thr3", "dde_0", "dde_p", "dde_m", "dbe_acc", "dbe_com",
];

/// Whether lower is better, per [`NAMES`] entry (thr and dde_0 are accuracies).
pub fn lower_is_better(name: &str) -> bool {
    !matches!(name, "thr1" | "thr2" | "thr3" | "dde_0")
}

/// The radius of the boundary errors' neighbourhood, pixels (`max_dist_thr`).
pub const DBE_RADIUS_PX: f64 = 10.0;

/// One annotated plane's result.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PlaneScore {
    pub kind: PlaneKind,
    /// The plane's label in its label image (its row in the table, 1-based).
    pub label: usize,
    /// The plane's valid pixels, as the 5 % rule counts them.
    pub valid_pixels: usize,
    /// Flatness error, cm; NaN under the 5 % rule.
    pub pe_fla: f64,
    /// Orientation error, degrees; NaN under the 5 % rule.
    pub pe_ori: f64,
}

/// One image's result: the script's float32 per-image values and its planes.
#[derive(Clone, Debug, PartialEq)]
pub struct IbimsScore {
    /// In [`IMAGE_NAMES`] order, float32 as the script stores them.
    pub values: [f32; 12],
    pub planes: Vec<PlaneScore>,
    /// The valid mask's pixels.
    pub valid_pixels: usize,
    /// The prediction's Canny edge pixels (0 when the image has no GT edge).
    pub canny_edges: usize,
    /// float32 or float64: numpy's promotion of the two depth dtypes.
    pub work_dtype: &'static str,
    /// Why a value is NaN, in the script's terms.
    pub nan_reasons: Vec<String>,
}

impl IbimsScore {
    /// A per-image value by its name in [`IMAGE_NAMES`].
    pub fn value(&self, name: &str) -> Option<f32> {
        IMAGE_NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| self.values[i])
    }
}

/// The depth-boundary errors of one image and the prediction's edge map:
/// `(dbe_acc, dbe_com, edges)`; NaN, NaN when the ground truth has no edge
/// pixel (no edge map is computed then), 10, 10 when no predicted edge lies
/// within 10 px of one.
pub fn boundary_errors(
    gt_edges: &[bool],
    pred: &[f32],
    height: usize,
    width: usize,
) -> (f64, f64, Option<Vec<bool>>) {
    let n_gt = gt_edges.iter().filter(|&&e| e).count();
    if n_gt == 0 {
        return (f64::NAN, f64::NAN, None);
    }
    let est = canny::ibims_edges(pred, height, width);
    let d_gt = distance::distance_to_nearest(gt_edges, height, width);
    let near: Vec<bool> = est
        .iter()
        .zip(&d_gt)
        .map(|(&e, &d)| e && d < DBE_RADIUS_PX)
        .collect();
    let n_near = near.iter().filter(|&&b| b).count();
    if n_near == 0 {
        return (DBE_RADIUS_PX, DBE_RADIUS_PX, Some(est));
    }
    let d_est = distance::distance_to_nearest(&est, height, width);
    // float64 sums over the whole image in numpy's order (zeros included).
    let n = height * width;
    let acc = pairwise_sum(n, &|i| if near[i] { d_gt[i] } else { 0.0 }) / n_near as f64;
    let com = pairwise_sum(n, &|i| if gt_edges[i] { d_est[i] } else { 0.0 }) / n_gt as f64;
    (acc, com, Some(est))
}

/// Why an image cannot be scored at all (it is listed, not averaged).
pub type ImageError = String;

/// Scores one image: `pred` is the prediction read by
/// [`scene::read_prediction`] (NaN already 0), of the scene's size.
pub fn score_image(scene: &Scene, pred: &Depth) -> Result<IbimsScore, ImageError> {
    let (h, w) = (scene.height, scene.width);
    if pred.len() != h * w {
        return Err(format!(
            "size mismatch: the ground truth is {h}x{w}, the prediction has {} values; the iBims-1 \
             script compares them pixel by pixel (no resize)",
            pred.len()
        ));
    }
    // V = mask_transp x mask_invalid x (depth != 0) x (pred != 0).
    let valid: Vec<bool> = (0..h * w)
        .map(|i| scene.usable[i] && scene.depth.get(i) != 0.0 && pred.get(i) != 0.0)
        .collect();
    let n_valid = valid.iter().filter(|&&v| v).count();
    if n_valid == 0 {
        return Err("no valid pixel: no pixel has ground truth, a prediction and both masks set".into());
    }
    let mut nan_reasons = Vec::new();
    // numpy's promotion: float32 only when both are single.
    let (work_dtype, global) = match (&scene.depth, pred) {
        (Depth::F32(g), Depth::F32(p)) => (
            "float32",
            global::global_errors(&gather(g, &valid), &gather(p, &valid)),
        ),
        _ => {
            let g = gather_f64(&scene.depth, &valid);
            let p = gather_f64(pred, &valid);
            ("float64", global::global_errors(&g, &p))
        }
    };
    if global.log10.is_nan() {
        nan_reasons
            .push("log10 is NaN: a valid prediction is negative (the script keeps it as valid)".to_string());
    }
    let (acc, com, est) = boundary_errors(&scene.edges, &pred.to_f32(), h, w);
    if acc.is_nan() {
        nan_reasons.push("dbe_acc and dbe_com are NaN: the ground truth has no edge pixel".to_string());
    }
    let mut planes = Vec::new();
    for table in &scene.planes {
        for (j, normal) in table.normals.iter().enumerate() {
            let label = j + 1;
            let mut pixels = Vec::new();
            let (mut gt, mut pr) = (Vec::new(), Vec::new());
            for i in (0..h * w).filter(|&i| valid[i] && table.labels[i] as usize == label) {
                pixels.push((i / w, i % w));
                // float64 of the work dtype's values: a float32 value widens
                // exactly, as numpy's product with the float64 plane mask does.
                gt.push(scene.depth.get(i));
                pr.push(pred.get(i));
            }
            let fit = planes::fit_plane(&pixels, &gt, &pr, &scene.calib, *normal);
            planes.push(PlaneScore {
                kind: table.kind,
                label,
                valid_pixels: pixels.len(),
                pe_fla: fit.map_or(f64::NAN, |f| f.flatness_cm),
                pe_ori: fit.map_or(f64::NAN, |f| f.orientation_deg),
            });
        }
    }
    let g = global;
    Ok(IbimsScore {
        values: [
            g.rel, g.sq_rel, g.rms, g.log10, g.thr[0], g.thr[1], g.thr[2], g.dde_0, g.dde_p, g.dde_m,
            acc as f32, com as f32,
        ],
        planes,
        valid_pixels: n_valid,
        canny_edges: est.map_or(0, |e| e.iter().filter(|&&x| x).count()),
        work_dtype,
        nan_reasons,
    })
}

fn gather<T: Real>(v: &[T], valid: &[bool]) -> Vec<T> {
    v.iter()
        .zip(valid)
        .filter(|(_, &ok)| ok)
        .map(|(x, _)| *x)
        .collect()
}

fn gather_f64(v: &Depth, valid: &[bool]) -> Vec<f64> {
    (0..v.len()).filter(|&i| valid[i]).map(|i| v.get(i)).collect()
}

/// The protocol's results over a dataset, in `imagelist.txt` order (the
/// order of the script's sums).
#[derive(Clone, Debug, Default)]
pub struct IbimsResult {
    pub images: Vec<(String, IbimsScore)>,
}

impl IbimsResult {
    /// The 14 dataset figures in [`NAMES`] order, NaN where the script gives
    /// nan: each per-image value's `np.nanmean` over the float32 array of all
    /// images (rounded to float32), and pe_fla, pe_ori `np.nanmean` over every
    /// plane of every image pooled (float64).
    pub fn mean(&self) -> [f64; 14] {
        self.mean_of(&(0..self.images.len()).collect::<Vec<_>>())
    }

    /// [`IbimsResult::mean`] of the images at `indices` (repetitions allowed:
    /// the bootstrap's resample; planes follow their image).
    pub fn mean_of(&self, indices: &[usize]) -> [f64; 14] {
        let column = |k: usize| -> f64 {
            let v: Vec<f32> = indices.iter().map(|&i| self.images[i].1.values[k]).collect();
            nanmean(&v).map_or(f64::NAN, f64::from)
        };
        let pooled = |f: fn(&PlaneScore) -> f64| -> f64 {
            let v: Vec<f64> = indices
                .iter()
                .flat_map(|&i| self.images[i].1.planes.iter().map(f))
                .collect();
            nanmean(&v).unwrap_or(f64::NAN)
        };
        let mut out = [f64::NAN; 14];
        for (k, name) in NAMES.iter().enumerate() {
            out[k] = match *name {
                "pe_fla" => pooled(|p| p.pe_fla),
                "pe_ori" => pooled(|p| p.pe_ori),
                _ => column(
                    IMAGE_NAMES
                        .iter()
                        .position(|n| n == name)
                        .expect("a per-image name"),
                ),
            };
        }
        out
    }

    pub fn valid_pixels(&self) -> usize {
        self.images.iter().map(|(_, s)| s.valid_pixels).sum()
    }

    /// Planes scored (including those under the 5 % rule).
    pub fn planes(&self) -> usize {
        self.images.iter().map(|(_, s)| s.planes.len()).sum()
    }
}
