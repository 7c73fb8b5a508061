//! Scoring one (ground truth, prediction) pair under an `EvalConfig`.
//!
//! The whole protocol in one place, in the order the reference code runs it:
//! 1. match frames: cut the ground truth to the protocol's window (kb window,
//!    P3Depth's NYU loader crop), paste a 352x1216 KITTI prediction (BTS), or
//!    resize a prediction of another size the way the code base does;
//! 2. valid = gt_min < gt < gt_max, inside the crop (and the pasted window);
//! 3. clip the prediction (protocols that clip first);
//! 4. scale per image (none / median / mean / least squares, in depth or in
//!    disparity);
//! 5. clip again (protocols that clip after scaling);
//! 6. metrics on the valid pixels.
use crate::depth::crop::{KB_HEIGHT, KB_WIDTH};
use crate::depth::resize::{resize_bilinear_align_corners, resize_bilinear_cv2_ipp};
use crate::depth::{DepthMap, DepthView, Rect};
use crate::eval::kitti_devkit;
use crate::eval::metric_set::MetricSet;
use crate::eval::metrics::{aligned, masked_f32, Aligned, Metrics, PixelRule, Precision};
use crate::eval::pairs::{Pair, Pairing};
use crate::eval::protocol::{EvalConfig, GtWindow, ResizeRule};
use crate::eval::result::{BandScore, Failure, ImageScore, ProtocolResult, ScoreError};
use crate::eval::scaling::{alignment_columns, Scaling};
use crate::eval::scratch;
use crate::io::{read_depth, DepthScale};
use rayon::prelude::*;
use std::borrow::Cow;

/// A map of a frame: the caller's, borrowed, or one this stage made (cut,
/// pasted, resized).
enum Plane<'a> {
    Borrowed(DepthView<'a>),
    Owned(DepthMap),
}

impl Plane<'_> {
    fn view(&self) -> DepthView<'_> {
        match self {
            Plane::Borrowed(v) => *v,
            Plane::Owned(m) => m.view(),
        }
    }
}

/// The two maps on a common frame, plus the window where the prediction exists.
struct Frame<'a> {
    gt: Plane<'a>,
    pred: Plane<'a>,
    window: Rect,
    resized_from: Option<(usize, usize)>,
}

fn match_frames<'a>(
    gt: DepthView<'a>,
    pred: DepthView<'a>,
    cfg: &EvalConfig,
) -> Result<Frame<'a>, ScoreError> {
    let err = |e: crate::Error| e.to_string();
    let full = gt.shape();
    // 1. The data loader's window: the ground truth is cut to it first (unless
    //    it already has the window's size).
    let cut = match cfg.window {
        GtWindow::Cut(window) if window.window_size() != Some(full) => {
            Some(window.rect(full.0, full.1).map_err(err)?)
        }
        _ => None,
    };
    let gt = match cut {
        Some(rect) => Plane::Owned(gt.crop(rect).map_err(err)?),
        None => Plane::Borrowed(gt),
    };
    let (h, w) = gt.view().shape();
    let full_window = Rect::full(h, w);
    let on_gt = |pred, window, resized_from| Frame {
        gt,
        pred,
        window,
        resized_from,
    };
    if pred.shape() == (h, w) {
        return Ok(on_gt(Plane::Borrowed(pred), full_window, None));
    }
    // A full-size prediction is cut with the ground truth (where the code base
    // has no resize rule that would claim it).
    if let (Some(rect), ResizeRule::Refuse) = (cut, cfg.protocol.resize) {
        if pred.shape() == full {
            return Ok(on_gt(
                Plane::Owned(pred.crop(rect).map_err(err)?),
                full_window,
                None,
            ));
        }
    }
    // 2. BTS: a kb prediction goes into a zero canvas at the kb window.
    if cfg.window == GtWindow::KbPaste
        && pred.shape() == (KB_HEIGHT, KB_WIDTH)
        && h >= KB_HEIGHT
        && w >= KB_WIDTH
    {
        let kb = crate::depth::crop::kb_window(h, w).map_err(err)?;
        // Pixels outside the pasted window have no prediction; with the
        // standard crops they lie outside the crop anyway.
        let pasted = pred.paste_into(h, w, kb.top, kb.left).map_err(err)?;
        return Ok(on_gt(Plane::Owned(pasted), kb, None));
    }
    // 3. The code base's own resize, or a refusal.
    let from = Some(pred.shape());
    match cfg.protocol.resize {
        ResizeRule::BilinearAlignCorners => Ok(on_gt(
            Plane::Owned(resize_bilinear_align_corners(pred, w, h)),
            full_window,
            from,
        )),
        ResizeRule::Disparity => {
            let inverse = |m: DepthView<'_>| {
                DepthMap::new(m.width(), m.height(), m.data().iter().map(|d| 1.0 / d).collect())
            };
            let disparity = resize_bilinear_cv2_ipp(&inverse(pred).map_err(err)?, w, h);
            Ok(on_gt(
                Plane::Owned(inverse(disparity.view()).map_err(err)?),
                full_window,
                from,
            ))
        }
        ResizeRule::Refuse => Err(format!(
            "size mismatch: ground truth is {h}x{w}{}, prediction is {}x{}; the {} protocol's code \
             base does not resize (zoedepth and monodepth2 do; BTS pastes a 352x1216 KITTI \
             prediction)",
            if cut.is_some() {
                format!(" after the {} window", cfg.window.name())
            } else {
                String::new()
            },
            pred.height(),
            pred.width(),
            cfg.protocol.name
        )),
    }
}

/// Scores one pair. Errors are per-image reasons, meant for the failure list.
pub fn score(gt: &DepthMap, pred: &DepthMap, cfg: &EvalConfig) -> Result<ImageScore, ScoreError> {
    score_views(gt.view(), pred.view(), cfg)
}

/// [`score`] of two borrowed maps (the Python package's numpy buffers):
/// nothing is copied unless the protocol cuts, pastes or resizes.
pub fn score_views(
    gt: DepthView<'_>,
    pred: DepthView<'_>,
    cfg: &EvalConfig,
) -> Result<ImageScore, ScoreError> {
    let p = &cfg.protocol;
    let frame = match_frames(gt, pred, cfg)?;
    let (fgt, fpred) = (frame.gt.view(), frame.pred.view());
    let (h, w) = fgt.shape();
    if p.metric_set == MetricSet::KittiDevkit {
        let s = kitti_devkit::score(fgt.data(), fpred.data(), w, h)?;
        return Ok(ImageScore {
            valid_pixels: s.n_gt_valid,
            metrics: Metrics::from_values(s.values.map(f64::from)),
            resized_from: None,
            crop_off_size: false,
            gt_size: (h, w),
            nan_reason: s.nan_reason,
            mean_gt_depth: None,
            bands: Vec::new(),
            scale: None,
        });
    }
    let (crop, crop_off_size) = cfg.crop.eval_rect(h, w).map_err(|e| e.to_string())?;
    let crop = crop.intersect(&frame.window);

    // Masks and clips compare in f32, as the reference's float32 arrays do
    // (so a gt of exactly the cap, e.g. 10 m, is excluded in every protocol).
    let (min, max) = (cfg.min_depth as f32, cfg.max_depth as f32);
    let (gt_min, gt_max) = (cfg.gt_min as f32, cfg.gt_max as f32);
    // Float32 protocols without scaling: mask, clip and every metric's sums
    // in one pass over the crop. Anything unusual (no valid pixel, a NaN or
    // non-positive prediction, a subnormal) takes the general path below,
    // which names it.
    // One rule for both paths: the one-pass scoring reads all of it, the
    // gather below the part that applies before a fit.
    let rule = PixelRule {
        gt_min,
        gt_max,
        min,
        max,
        clip_first: p.clip_before_scaling,
        nan_to_min: p.nan_to_min,
        clip_after: p.clip_after_scaling,
        floor: p.final_floor.map(|f| f as f32),
    };
    if p.scaling == Scaling::None && p.precision == Precision::F32 && cfg.bands.is_empty() && !cfg.scene_depth
    {
        let rows: Vec<(&[f32], &[f32])> = (crop.top..crop.bottom)
            .map(|r| {
                (
                    &fgt.row(r)[crop.left..crop.right],
                    &fpred.row(r)[crop.left..crop.right],
                )
            })
            .collect();
        if let Some((metrics, valid_pixels)) = masked_f32(&rows, &rule) {
            return Ok(ImageScore {
                valid_pixels,
                metrics: if p.float32_results {
                    metrics.rounded_to_f32()
                } else {
                    metrics
                },
                resized_from: frame.resized_from,
                crop_off_size,
                gt_size: (h, w),
                nan_reason: None,
                mean_gt_depth: None,
                bands: Vec::new(),
                scale: None,
            });
        }
    }

    // Branch-free compaction: every pixel is written at the next free slot,
    // which only advances for a valid one.
    let is_valid = |gv: f32| gv > gt_min && gv < gt_max;
    // The two buffers are this thread's reused ones: every slot below `n` is
    // written before it is read, so what a previous image left does not matter.
    let cap = crop.height() * crop.width();
    let (mut g, mut pr) = (scratch::uninit(cap + 1), scratch::uninit(cap + 1));
    let gather = Gather(rule);
    let (mut n, mut nan) = (0usize, 0usize);
    for r in crop.top..crop.bottom {
        let grow = &fgt.row(r)[crop.left..crop.right];
        let prow = &fpred.row(r)[crop.left..crop.right];
        let (rn, rnan) = gather.row(grow, prow, &mut g[n..], &mut pr[n..]);
        n += rn;
        nan += rnan;
    }
    let (g, pr) = (&g[..n], &pr[..n]);
    if g.is_empty() {
        return Err(format!(
            "no valid pixels: no ground truth in ({}, {}) m inside the {} crop ({crop})",
            cfg.gt_min,
            cfg.gt_max,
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

    // The per-image fit, in f64 on the gathered f32 values. Marigold's
    // --alignment_max_res fits on the valid pixels of the subsampled columns
    // only: they are picked out of the gathered ones (same row-major order) in
    // a pass of their own, so the compaction above stays as it is for every
    // other protocol.
    let fit_columns = match (p.scaling, cfg.alignment_max_res) {
        (Scaling::Lstsq | Scaling::LstsqDisparity, Some(n)) => alignment_columns(h, w, n),
        _ => None,
    };
    let (fit_g, fit_p): (Cow<[f32]>, Cow<[f32]>) = match &fit_columns {
        None => (Cow::Borrowed(g), Cow::Borrowed(pr)),
        Some(cols) => {
            let (mut fg, mut fp) = (Vec::new(), Vec::new());
            let mut k = 0;
            for r in crop.top..crop.bottom {
                let grow = &fgt.row(r)[crop.left..crop.right];
                for (&gv, &keep) in grow.iter().zip(&cols[crop.left..crop.right]) {
                    if is_valid(gv) {
                        if keep {
                            fg.push(g[k]);
                            fp.push(pr[k]);
                        }
                        k += 1;
                    }
                }
            }
            (Cow::Owned(fg), Cow::Owned(fp))
        }
    };
    let disparity = p.scaling == Scaling::LstsqDisparity;
    let fit = match p.scaling {
        Scaling::None => Some((1.0, 0.0)),
        // Marigold's least_square_disparity: gt disparity = 1/gt (float32)
        // where gt > 0, fitted over the valid pixels where pred > 0 too.
        Scaling::LstsqDisparity => {
            let (gd, pd): (Vec<f64>, Vec<f64>) = fit_g
                .iter()
                .zip(fit_p.iter())
                .filter(|(gv, pv)| **gv > 0.0 && **pv > 0.0)
                .map(|(gv, pv)| ((1.0 / gv) as f64, *pv as f64))
                .unzip();
            p.scaling.fit(&gd, &pd)
        }
        s => s.fit(&fit_g, &fit_p),
    };
    let (scale, shift) = fit.ok_or_else(|| {
        format!(
            "{} scaling is undefined for this image (zero, constant or non-finite prediction)",
            p.scaling.name()
        )
    })?;
    // Scale, clip and floor each prediction inside the metric pass: in f32
    // for the float32 protocols (as numpy/torch do), in f64 otherwise.
    let align = Aligned {
        scale,
        shift,
        disparity,
        clip: p.clip_after_scaling.then_some((cfg.min_depth, cfg.max_depth)),
        floor: p.final_floor,
    };
    let undefined = |bad| {
        format!(
            "prediction is {bad} at a valid pixel after the {} protocol's clipping and scaling; \
             metrics would be undefined",
            p.name
        )
    };
    let as_reported = |m: Metrics| if p.float32_results { m.rounded_to_f32() } else { m };
    let metrics = aligned(g, pr, &align, p.precision).map_err(undefined)?;
    // Each band: the valid pixels whose ground truth lies in [a, b), scored
    // with the whole image's scale and shift (as the paper protocols scale).
    let mut bands = Vec::with_capacity(cfg.bands.len());
    for &(a, b) in &cfg.bands {
        let (lo, hi) = (a as f32, b as f32);
        let (bg, bp): (Vec<f32>, Vec<f32>) = g
            .iter()
            .zip(pr)
            .filter(|(gv, _)| **gv >= lo && **gv < hi)
            .map(|(gv, pv)| (*gv, *pv))
            .unzip();
        bands.push(if bg.is_empty() {
            None
        } else {
            Some(BandScore {
                valid_pixels: bg.len(),
                metrics: as_reported(aligned(&bg, &bp, &align, p.precision).map_err(undefined)?),
            })
        });
    }
    // Only `eval --report`'s scatter asks for it: a serial f64 sum is a tenth
    // of a median-scaled image's time.
    let mean_gt_depth = cfg
        .scene_depth
        .then(|| g.iter().map(|&v| v as f64).sum::<f64>() / g.len() as f64);
    Ok(ImageScore {
        valid_pixels: g.len(),
        metrics: as_reported(metrics),
        resized_from: frame.resized_from,
        crop_off_size,
        gt_size: (h, w),
        nan_reason: None,
        mean_gt_depth,
        bands,
        scale: (p.scaling != Scaling::None).then_some(scale),
    })
}

/// Scores every pair of `pairing` under every config: each pair is decoded
/// once, pairs in parallel. Ground truths without a prediction, unreadable
/// files and images a protocol cannot score are the failures.
pub fn score_pairing(
    pairing: &Pairing,
    configs: &[EvalConfig],
    gt_scale: DepthScale,
    pred_scale: DepthScale,
    quiet: bool,
) -> (Vec<ProtocolResult>, Vec<Failure>) {
    score_sets(&[(None, pairing)], configs, gt_scale, pred_scale, quiet)
}

/// Several prediction sets against the same ground truth (`eval --pred A
/// --pred B`): every ground truth is decoded once for all the sets. The
/// results come set by set, each set's configs in order, labelled with the
/// set's name; so do the failures.
pub fn score_sets(
    sets: &[(Option<&str>, &Pairing)],
    configs: &[EvalConfig],
    gt_scale: DepthScale,
    pred_scale: DepthScale,
    quiet: bool,
) -> (Vec<ProtocolResult>, Vec<Failure>) {
    let label = |set: usize| sets[set].0.map(str::to_string);
    let mut failed: Vec<Failure> = Vec::new();
    for (set, (_, pairing)) in sets.iter().enumerate() {
        failed.extend(pairing.missing.iter().map(|m| Failure {
            id: m.id.clone(),
            set: label(set),
            protocol: None,
            gt: Some(m.path.clone()),
            pred: None,
            reason: m.reason.clone(),
        }));
    }
    // The ground truths in the pairings' order, each with its prediction in
    // every set.
    let mut items: Vec<(&Pair, Vec<Option<&Pair>>)> = Vec::new();
    let mut index: std::collections::HashMap<&str, usize> = Default::default();
    for (set, (_, pairing)) in sets.iter().enumerate() {
        for pair in &pairing.pairs {
            let k = *index.entry(pair.id.as_str()).or_insert_with(|| {
                items.push((pair, vec![None; sets.len()]));
                items.len() - 1
            });
            items[k].1[set] = Some(pair);
        }
    }
    let bar = crate::progress::bar(items.len(), "eval", quiet);
    let read = |path: &std::path::Path, scale| read_depth(path, scale).map_err(|e| e.to_string());
    type Scores = Result<Vec<Result<ImageScore, ScoreError>>, String>;
    // Per item: the ground truth's own error, or one outcome per set.
    let outcomes: Vec<Result<Vec<Option<Scores>>, String>> = items
        .par_iter()
        .map(|(first, in_sets)| {
            let scored = read(&first.gt, gt_scale).map(|gt| {
                in_sets
                    .iter()
                    .map(|pair| {
                        pair.map(|pair| {
                            read(&pair.pred, pred_scale)
                                .map(|pred| configs.iter().map(|cfg| score(&gt, &pred, cfg)).collect())
                        })
                    })
                    .collect()
            });
            bar.inc(1);
            scored
        })
        .collect();
    bar.finish_and_clear();

    let mut results: Vec<ProtocolResult> = (0..sets.len())
        .flat_map(|set| {
            configs.iter().map(move |c| ProtocolResult {
                set: label(set),
                ..ProtocolResult::new(c.clone())
            })
        })
        .collect();
    for ((first, in_sets), outcome) in items.iter().zip(outcomes) {
        let fail = |set: usize, protocol: Option<&str>, reason: String| Failure {
            id: first.id.clone(),
            set: label(set),
            protocol: protocol.map(str::to_string),
            gt: Some(first.gt.clone()),
            pred: in_sets[set].map(|p| p.pred.clone()),
            reason,
        };
        let per_set = match outcome {
            Ok(per_set) => per_set,
            Err(reason) => {
                // An unreadable ground truth fails the image in every set that has it.
                for set in (0..sets.len()).filter(|&s| in_sets[s].is_some()) {
                    failed.push(fail(set, None, reason.clone()));
                }
                continue;
            }
        };
        for (set, scores) in per_set.into_iter().enumerate() {
            match scores {
                None => {}
                Some(Err(reason)) => failed.push(fail(set, None, reason)),
                Some(Ok(scores)) => {
                    let row = &mut results[set * configs.len()..(set + 1) * configs.len()];
                    for (result, s) in row.iter_mut().zip(scores) {
                        match s {
                            Ok(s) => result.images.push((first.id.clone(), s)),
                            Err(reason) => failed.push(fail(set, Some(result.config.protocol.name), reason)),
                        }
                    }
                }
            }
        }
    }
    (results, failed)
}

/// Gathers a row's valid pixels (ground truth in (gt_min, gt_max)), with the
/// prediction as the protocol takes it before any fit (clipped first, NaN to
/// the minimum, where `rule` says so): the fields of the one-pass rule that
/// apply before a fit.
struct Gather(PixelRule);

impl Gather {
    #[inline(always)]
    fn pred(&self, pv: f32) -> f32 {
        let rule = &self.0;
        let pv = if rule.clip_first { rule.clip(pv) } else { pv };
        if rule.nan_to_min && pv.is_nan() {
            rule.min
        } else {
            pv
        }
    }

    /// Writes the row's valid pixels to the front of `g` and `p` (which have
    /// room for the row plus one); returns how many, and how many of their
    /// predictions are NaN.
    fn row(&self, grow: &[f32], prow: &[f32], g: &mut [f32], p: &mut [f32]) -> (usize, usize) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { self.row_avx2(grow, prow, g, p) };
        }
        self.row_body(grow, prow, g, p)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn row_avx2(&self, grow: &[f32], prow: &[f32], g: &mut [f32], p: &mut [f32]) -> (usize, usize) {
        self.row_body(grow, prow, g, p)
    }

    /// Blocks of 16 pixels that are all valid (most: holes and the far range
    /// cluster) are copied whole, which vectorises; the others go pixel by
    /// pixel, branch-free: each pixel is written at the next free slot, which
    /// only advances for a valid one.
    #[inline(always)]
    fn row_body(&self, grow: &[f32], prow: &[f32], g: &mut [f32], p: &mut [f32]) -> (usize, usize) {
        const BLOCK: usize = 16;
        let is_valid = |gv: f32| gv > self.0.gt_min && gv < self.0.gt_max;
        let (mut n, mut nan) = (0usize, 0usize);
        let (gb, pb) = (grow.chunks_exact(BLOCK), prow.chunks_exact(BLOCK));
        let (gr, pr) = (gb.remainder(), pb.remainder());
        for (gc, pc) in gb.zip(pb) {
            if gc.iter().fold(true, |all, &gv| all & is_valid(gv)) {
                g[n..n + BLOCK].copy_from_slice(gc);
                let out = &mut p[n..n + BLOCK];
                for (o, &pv) in out.iter_mut().zip(pc) {
                    *o = self.pred(pv);
                }
                nan += out.iter().fold(0, |c, v| c + v.is_nan() as usize);
                n += BLOCK;
            } else {
                self.pixel_by_pixel(gc, pc, g, p, &mut n, &mut nan);
            }
        }
        self.pixel_by_pixel(gr, pr, g, p, &mut n, &mut nan);
        (n, nan)
    }

    /// The branch-free gather of `row_body`'s mixed blocks and its remainder.
    #[inline(always)]
    fn pixel_by_pixel(
        &self,
        gs: &[f32],
        ps: &[f32],
        g: &mut [f32],
        p: &mut [f32],
        n: &mut usize,
        nan: &mut usize,
    ) {
        for (&gv, &pv) in gs.iter().zip(ps) {
            let valid = gv > self.0.gt_min && gv < self.0.gt_max;
            let pv = self.pred(pv);
            *nan += (valid && pv.is_nan()) as usize;
            g[*n] = gv;
            p[*n] = pv;
            *n += valid as usize;
        }
    }
}
