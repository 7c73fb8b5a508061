//! Scoring one (ground truth, prediction) pair under an `EvalConfig`.
//!
//! The whole protocol in one place, in the order the reference code runs it:
//! 1. match frames (same size, or a 352x1216 KITTI-benchmark prediction that
//!    is pasted into the full frame or meets a kb-cropped ground truth);
//! 2. valid = min < gt < max, inside the crop (and the pasted window);
//! 3. clip the prediction (protocols that clip first);
//! 4. scale per image (none / median / mean / least squares);
//! 5. clip again (protocols that clip after scaling);
//! 6. metrics on the valid pixels.
use crate::crop::{kb_window, KB_HEIGHT, KB_WIDTH};
use crate::depth::{DepthMap, Rect};
use crate::metrics::{Metrics, Precision};
use crate::protocol::{Dataset, EvalConfig, KbHandling};
use crate::scaling::Scaling;
use serde::Serialize;
use std::borrow::Cow;

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ImageScore {
    pub valid_pixels: usize,
    pub metrics: Metrics,
}

/// Why one image could not be scored (the image is reported, not averaged).
pub type ScoreError = String;

/// The two maps on a common frame, plus the window where the prediction exists.
struct Frame<'a> {
    gt: Cow<'a, DepthMap>,
    pred: Cow<'a, DepthMap>,
    window: Rect,
}

fn match_frames<'a>(gt: &'a DepthMap, pred: &'a DepthMap, cfg: &EvalConfig) -> Result<Frame<'a>, ScoreError> {
    let kb_size = (KB_HEIGHT, KB_WIDTH);
    let err = |e: crate::Error| e.to_string();
    if gt.shape() == pred.shape() {
        let (h, w) = gt.shape();
        // ZoeDepth-style protocols evaluate KITTI on the kb window; a
        // full-size prediction is cut to it together with the ground truth.
        if cfg.dataset == Dataset::Kitti && cfg.protocol.kb == KbHandling::CropGt && gt.shape() != kb_size {
            let kb = kb_window(h, w).map_err(err)?;
            let (g, p) = (gt.crop(kb).map_err(err)?, pred.crop(kb).map_err(err)?);
            return Ok(Frame {
                gt: Cow::Owned(g),
                pred: Cow::Owned(p),
                window: Rect::full(KB_HEIGHT, KB_WIDTH),
            });
        }
        return Ok(Frame {
            gt: Cow::Borrowed(gt),
            pred: Cow::Borrowed(pred),
            window: Rect::full(h, w),
        });
    }
    let (h, w) = gt.shape();
    if pred.shape() == kb_size && h >= KB_HEIGHT && w >= KB_WIDTH {
        let kb = kb_window(h, w).map_err(err)?;
        return Ok(match cfg.protocol.kb {
            KbHandling::Paste => Frame {
                gt: Cow::Borrowed(gt),
                pred: Cow::Owned(pred.paste_into(h, w, kb.top, kb.left).map_err(err)?),
                // Pixels outside the pasted window have no prediction; with
                // the standard crops they lie outside the crop anyway.
                window: kb,
            },
            KbHandling::CropGt => Frame {
                gt: Cow::Owned(gt.crop(kb).map_err(err)?),
                pred: Cow::Borrowed(pred),
                window: Rect::full(KB_HEIGHT, KB_WIDTH),
            },
        });
    }
    Err(format!(
        "size mismatch: ground truth is {}x{}, prediction is {}x{}; no protocol explains this \
         (only a 352x1216 KITTI-benchmark prediction may differ from its ground truth)",
        h,
        w,
        pred.height(),
        pred.width()
    ))
}

/// Scores one pair. Errors are per-image reasons, meant for the failure list.
pub fn score(gt: &DepthMap, pred: &DepthMap, cfg: &EvalConfig) -> Result<ImageScore, ScoreError> {
    let p = &cfg.protocol;
    let frame = match_frames(gt, pred, cfg)?;
    let (h, w) = frame.gt.shape();
    let crop = cfg
        .crop
        .rect(h, w)
        .map_err(|e| e.to_string())?
        .intersect(&frame.window);

    // Masks and clips compare in f32, as the reference's float32 arrays do
    // (so a gt of exactly the cap, e.g. 10 m, is excluded in every protocol).
    let (min, max) = (cfg.min_depth as f32, cfg.max_depth as f32);
    let mut g = Vec::with_capacity(crop.height() * crop.width());
    let mut pr = Vec::with_capacity(g.capacity());
    let mut nan = 0usize;
    for r in crop.top..crop.bottom {
        let (grow, prow) = (frame.gt.row(r), frame.pred.row(r));
        for c in crop.left..crop.right {
            let gv = grow[c];
            if !(gv > min && gv < max) {
                continue;
            }
            let mut pv = prow[c];
            if p.clip_before_scaling {
                pv = clip(pv, min, max);
            }
            if pv.is_nan() {
                if p.nan_to_min {
                    pv = min;
                } else {
                    nan += 1;
                }
            }
            g.push(gv);
            pr.push(pv);
        }
    }
    if g.is_empty() {
        return Err(format!(
            "no valid pixels: no ground truth in ({}, {}) m inside the {} crop ({crop})",
            cfg.min_depth,
            cfg.max_depth,
            cfg.crop.name()
        ));
    }
    if nan > 0 {
        return Err(format!(
            "prediction is NaN at {nan} valid pixels; the {} protocol leaves NaN undefined \
             (the zoedepth and p3depth-code protocols map NaN to min depth)",
            p.name
        ));
    }

    // Scaling fits in f64 on the f32 values; the f64 copies also serve the
    // float64 protocols' arithmetic, and the identity needs none.
    let widen = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let wide = (p.scaling != Scaling::None || p.precision == Precision::F64).then(|| (widen(&g), widen(&pr)));
    let (scale, shift) = match (&wide, p.scaling) {
        (_, Scaling::None) => Some((1.0, 0.0)),
        (Some((g64, p64)), s) => s.fit(g64, p64),
        (None, _) => unreachable!("widened whenever scaling is on"),
    }
    .ok_or_else(|| {
        format!(
            "{} scaling is undefined for this image (zero, constant or non-finite prediction)",
            p.scaling.name()
        )
    })?;
    let undefined = |bad: f64| {
        format!(
            "prediction is {bad} at a valid pixel after the {} protocol's clipping and scaling; \
             metrics would be undefined",
            p.name
        )
    };
    let metrics = match p.precision {
        // float32 arrays: scale, clip and floor in f32, as numpy/torch do.
        Precision::F32 => {
            let identity = (scale, shift) == (1.0, 0.0) && !p.clip_after_scaling && p.final_floor.is_none();
            if !identity {
                let (s, t) = (scale as f32, shift as f32);
                for v in pr.iter_mut() {
                    let mut x = *v * s + t;
                    if p.clip_after_scaling {
                        x = clip(x, min, max);
                    }
                    if let Some(floor) = p.final_floor {
                        x = x.max(floor as f32);
                    }
                    *v = x;
                }
            }
            if let Some(bad) = pr.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(undefined(*bad as f64));
            }
            Metrics::compute_f32(&g, &pr)
        }
        Precision::F64 => {
            let (g64, mut p64) = wide.expect("widened for float64");
            for x in p64.iter_mut() {
                *x = *x * scale + shift;
                if p.clip_after_scaling {
                    *x = x.clamp(cfg.min_depth, cfg.max_depth);
                }
                if let Some(floor) = p.final_floor {
                    *x = x.max(floor);
                }
            }
            if let Some(bad) = p64.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(undefined(*bad));
            }
            Metrics::compute(&g64, &p64, Precision::F64)
        }
    };
    Ok(ImageScore {
        valid_pixels: g.len(),
        metrics: if p.float32_results {
            metrics.rounded_to_f32()
        } else {
            metrics
        },
    })
}

/// `pred[pred < min] = min; pred[pred > max] = max; pred[isinf] = max`, in
/// that order, so -inf ends at min and +inf at max; NaN passes through.
fn clip(v: f32, min: f32, max: f32) -> f32 {
    if v < min {
        min
    } else if v > max {
        max
    } else {
        v
    }
}
