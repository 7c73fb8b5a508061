//! Ground truth as one stacked file, the way monodepth2's `evaluate_depth.py`
//! takes it: `gt_depths.npz` (map k = test frame k), and predictions either as
//! one stacked `.npy` of disparities (`--ext_disp_to_eval`, (N, h, w)) or as
//! per-frame depth files in the same order.
//!
//! For a disparity `d` of frame k, as evaluate_depth.py does it:
//! `pred = 1 / cv2.resize(d, (W, H))` (bilinear, as pip's OpenCV computes it: IPP),
//! then `pred *= pred_depth_scale_factor`, in float32; the result is scored at
//! the ground truth's size under the protocol (crop, caps, median scaling, clip).
use crate::depth::resize::resize_bilinear_cv2_ipp;
use crate::depth::DepthMap;
use crate::eval::protocol::EvalConfig;
use crate::eval::result::{Failure, ProtocolResult};
use crate::eval::score::score;
use crate::io::{read_depth, DepthScale};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Where frame k's prediction comes from.
pub enum StackedPred {
    /// Disparities, (h, w) each, in ground-truth order.
    Disparities(Vec<DepthMap>),
    /// Depth files in metres, in ground-truth order.
    Files(Vec<PathBuf>, DepthScale),
}

impl StackedPred {
    pub fn len(&self) -> usize {
        match self {
            StackedPred::Disparities(d) => d.len(),
            StackedPred::Files(f, _) => f.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Frame k's depth at `gt`'s size (a disparity is resized, inverted and
    /// multiplied by `factor`; a file is read, multiplied by `factor`, and left
    /// to the protocol's own resize rule).
    fn depth(&self, k: usize, gt: &DepthMap, factor: f32) -> Result<DepthMap, String> {
        let mut map = match self {
            StackedPred::Disparities(d) => {
                let disp = resize_bilinear_cv2_ipp(&d[k], gt.width(), gt.height());
                let inv: Vec<f32> = disp.data().iter().map(|v| 1.0 / v).collect();
                DepthMap::new(gt.width(), gt.height(), inv).map_err(|e| e.to_string())?
            }
            StackedPred::Files(files, scale) => read_depth(&files[k], *scale).map_err(|e| e.to_string())?,
        };
        if factor != 1.0 {
            map.data_mut().iter_mut().for_each(|v| *v *= factor);
        }
        Ok(map)
    }

    fn path(&self, k: usize) -> Option<PathBuf> {
        match self {
            StackedPred::Disparities(_) => None,
            StackedPred::Files(f, _) => Some(f[k].clone()),
        }
    }
}

/// Reads a stacked `.npy` of disparities: (N, h, w), or (h, w) for one frame.
pub fn read_stacked_disparities(path: &Path) -> crate::Result<Vec<DepthMap>> {
    let (shape, values) = crate::io::read_npy_f64(path)?;
    let (n, h, w) = match shape.as_slice() {
        [n, h, w] => (*n, *h, *w),
        [h, w] => (1, *h, *w),
        s => {
            return Err(crate::Error::format(
                path,
                format!(
                    "shape {s:?}: expected (N, H, W) disparities, as evaluate_depth.py's --ext_disp_to_eval"
                ),
            ))
        }
    };
    (0..n)
        .map(|k| {
            let v = values[k * h * w..(k + 1) * h * w]
                .iter()
                .map(|&x| x as f32)
                .collect();
            DepthMap::new(w, h, v).map_err(|e| crate::Error::format(path, e.to_string()))
        })
        .collect()
}

/// Scores frame k of `pred` against map k of `gts` under every config (ids
/// name the frames in reports). A count mismatch is for the caller to refuse.
pub fn score_stacked(
    gts: &[DepthMap],
    ids: &[String],
    gt_path: &Path,
    pred: &StackedPred,
    configs: &[EvalConfig],
    factor: f32,
    quiet: bool,
) -> (Vec<ProtocolResult>, Vec<Failure>) {
    let bar = crate::progress::bar(gts.len(), "eval", quiet);
    let outcomes: Vec<Result<Vec<_>, String>> = (0..gts.len())
        .into_par_iter()
        .map(|k| {
            let r = pred
                .depth(k, &gts[k], factor)
                .map(|p| configs.iter().map(|c| score(&gts[k], &p, c)).collect());
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let mut results: Vec<ProtocolResult> = configs.iter().map(|c| ProtocolResult::new(c.clone())).collect();
    let mut failed = Vec::new();
    for (k, outcome) in outcomes.into_iter().enumerate() {
        let fail = |protocol: Option<&str>, reason: String| Failure {
            id: ids[k].clone(),
            set: None,
            protocol: protocol.map(str::to_string),
            gt: Some(gt_path.to_path_buf()),
            pred: pred.path(k),
            reason,
        };
        match outcome {
            Err(reason) => failed.push(fail(None, reason)),
            Ok(scores) => {
                for (r, s) in results.iter_mut().zip(scores) {
                    match s {
                        Ok(s) => r.images.push((ids[k].clone(), s)),
                        Err(reason) => failed.push(fail(Some(r.config.protocol.name), reason)),
                    }
                }
            }
        }
    }
    (results, failed)
}

/// evaluate_depth.py's printed ratio line: the median of the per-image
/// scales and the standard deviation (population) of scales / median.
pub fn ratio_stats(result: &ProtocolResult) -> Option<(f64, f64)> {
    let mut r: Vec<f64> = result.images.iter().filter_map(|(_, s)| s.scale).collect();
    if r.is_empty() {
        return None;
    }
    r.sort_by(f64::total_cmp);
    let n = r.len();
    let med = if n % 2 == 1 {
        r[n / 2]
    } else {
        (r[n / 2 - 1] + r[n / 2]) / 2.0
    };
    let q: Vec<f64> = r.iter().map(|v| v / med).collect();
    let mean = q.iter().sum::<f64>() / n as f64;
    let var = q.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    Some((med, var.sqrt()))
}
