//! Per-image alignment of a prediction to the ground truth before scoring.
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scaling {
    /// Metric depth: the prediction is scored as it is.
    None,
    /// pred *= median(gt) / median(pred) over the valid pixels.
    Median,
    /// pred *= mean(gt) / mean(pred) over the valid pixels.
    Mean,
    /// Least-squares scale and shift: argmin_{s,t} sum (s*pred + t - gt)^2.
    Lstsq,
    /// The prediction is a disparity (MiDaS, DPT, Depth Anything): least-squares
    /// scale and shift to 1/gt, clip >= 1e-3, then depth = 1/x (Marigold's
    /// `least_square_disparity`).
    LstsqDisparity,
}

impl Scaling {
    pub fn name(self) -> &'static str {
        match self {
            Scaling::None => "none",
            Scaling::Median => "median",
            Scaling::Mean => "mean",
            Scaling::Lstsq => "lstsq",
            Scaling::LstsqDisparity => "lstsq-disparity",
        }
    }

    /// The affine map (scale, shift) this scaling fits on the valid pixels
    /// (for `LstsqDisparity`, the caller passes disparities). `None` is
    /// returned when the fit is undefined (e.g. a zero median).
    pub fn fit<T: Sample>(self, gt: &[T], pred: &[T]) -> Option<(f64, f64)> {
        let (scale, shift) = match self {
            Scaling::None => (1.0, 0.0),
            Scaling::Median => (median(gt)? / median(pred)?, 0.0),
            Scaling::Mean => (mean(gt)? / mean(pred)?, 0.0),
            Scaling::Lstsq | Scaling::LstsqDisparity => lstsq(gt, pred)?,
        };
        (scale.is_finite() && shift.is_finite()).then_some((scale, shift))
    }
}

/// A pixel value the fits take: f32 as gathered (widening to f64 is exact
/// and keeps the order, so fitting on f32 gives the f64 fit's numbers without
/// a widened copy) or f64.
pub trait Sample: Copy + Into<f64> {
    fn total_cmp(&self, other: &Self) -> std::cmp::Ordering;
    /// The top 16 bits of an unsigned key in `total_cmp`'s order (the sign
    /// bit flipped for positives, every bit for negatives): the median's
    /// radix pass buckets by them.
    fn bucket(self) -> usize;
}

impl Sample for f32 {
    fn total_cmp(&self, other: &Self) -> std::cmp::Ordering {
        f32::total_cmp(self, other)
    }
    #[inline(always)]
    fn bucket(self) -> usize {
        let b = self.to_bits();
        let key = if b >> 31 == 1 { !b } else { b | 1 << 31 };
        (key >> 16) as usize
    }
}

impl Sample for f64 {
    fn total_cmp(&self, other: &Self) -> std::cmp::Ordering {
        f64::total_cmp(self, other)
    }
    #[inline(always)]
    fn bucket(self) -> usize {
        let b = self.to_bits();
        let key = if b >> 63 == 1 { !b } else { b | 1 << 63 };
        (key >> 48) as usize
    }
}

/// numpy's median: the middle value, or the mean of the two middle values.
pub fn median<T: Sample>(values: &[T]) -> Option<f64> {
    // A fold, not `any`: it has no early exit, so it vectorises (the short-circuit
    // scan was an eighth of a median's time).
    let has_nan = values.iter().fold(false, |nan, &v| nan | v.into().is_nan());
    if values.is_empty() || has_nan {
        return None;
    }
    let n = values.len();
    let (lo, hi) = middle(values, n / 2);
    let hi: f64 = hi.into();
    Some(if n % 2 == 1 { hi } else { (lo.into() + hi) / 2.0 })
}

/// The `k`-th and the `k-1`-th smallest (from 0; `k >= 1` unless there is
/// one value, which is then both) of `values` in `total_cmp`'s order. Large
/// inputs go through one radix pass first: a histogram of the keys' top 16
/// bits finds the buckets that hold the two ranks, and only their values are
/// copied and selected in (depths fall into a few hundred buckets, so the
/// copy is small; a constant image keeps everything in one, as a plain
/// selection would).
fn middle<T: Sample>(values: &[T], k: usize) -> (T, T) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { middle_avx2(values, k) };
    }
    middle_body(values, k)
}

/// [`middle`] compiled for AVX2 (its scans vectorise 8 lanes wide), with the
/// same results.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn middle_avx2<T: Sample>(values: &[T], k: usize) -> (T, T) {
    middle_body(values, k)
}

#[inline(always)]
fn middle_body<T: Sample>(values: &[T], k: usize) -> (T, T) {
    let (mut v, k) = if values.len() < 1 << 14 || values.len() > u32::MAX as usize {
        (values.to_vec(), k)
    } else {
        // The histogram covers only the buckets the values span (a few hundred
        // for depths), in four interleaved copies: quantised ground truth puts
        // runs of equal values side by side, and each increment of one counter
        // would wait for the one before.
        let (first_b, last_b) = values.iter().fold((u32::MAX, 0u32), |(lo, hi), &x| {
            let b = x.bucket() as u32;
            (lo.min(b), hi.max(b))
        });
        let (base, width) = (first_b as usize, (last_b - first_b) as usize + 1);
        let mut counts = vec![0u32; 4 * width];
        let mut quads = values.chunks_exact(4);
        for q in &mut quads {
            for (lane, &x) in q.iter().enumerate() {
                counts[(x.bucket() - base) * 4 + lane] += 1;
            }
        }
        for &x in quads.remainder() {
            counts[(x.bucket() - base) * 4] += 1;
        }
        let count = |b: usize| counts[4 * b..4 * b + 4].iter().sum::<u32>() as usize;
        // The buckets of ranks k - 1 and k (adjacent ranks: the same bucket
        // or two neighbours with nothing between them), relative to `base`.
        let first = k.saturating_sub(1);
        let (mut below, mut from) = (0, 0);
        while below + count(from) <= first {
            below += count(from);
            from += 1;
        }
        let mut to = from;
        let mut through = below + count(from);
        while through <= k {
            to += 1;
            through += count(to);
        }
        // Exactly `through - below` values fall in those buckets, a few
        // percent of them: each block of 16 is tested at once (vectorised)
        // and only a block holding one is looked at value by value.
        let (from, span) = (base + from, to - from);
        let inside_of = |x: T| x.bucket().wrapping_sub(from) <= span;
        let mut inside = Vec::with_capacity(through - below);
        let mut blocks = values.chunks_exact(16);
        for block in &mut blocks {
            if block.iter().fold(false, |hit, &x| hit | inside_of(x)) {
                inside.extend(block.iter().copied().filter(|&x| inside_of(x)));
            }
        }
        inside.extend(blocks.remainder().iter().copied().filter(|&x| inside_of(x)));
        debug_assert_eq!(inside.len(), through - below);
        (inside, k - below)
    };
    let (left, &mut hi, _) = v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    let lo = left.iter().copied().max_by(|a, b| a.total_cmp(b)).unwrap_or(hi);
    (lo, hi)
}

pub fn mean<T: Sample>(values: &[T]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().map(|&v| v.into()).sum::<f64>() / values.len() as f64)
}

/// Marigold's `--alignment_max_res N` (`src/util/alignment.py`,
/// `align_depth_least_square`): the fit runs on `torch.nn.Upsample(scale_factor=s,
/// mode="nearest")` of the ground truth, prediction and valid mask, with
/// `s = min(N/H, N/W)`, and the scale and shift it finds are applied at full size.
/// The arrays are `[1, H, W]` there, which torch reads as (batch, channel, length):
/// only the last axis, the columns, is resampled and every row is kept (a quirk,
/// copied here). Output column `j < floor(W s)` takes source column
/// `min(floor(j * f32(1/s)), W - 1)`, torch's legacy `nearest` index in float32.
/// Returns which source columns the fit sees, or `None` where `s >= 1` (torch
/// does not resample then).
pub fn alignment_columns(height: usize, width: usize, max_res: usize) -> Option<Vec<bool>> {
    let s = (max_res as f64 / height as f64).min(max_res as f64 / width as f64);
    if !(s < 1.0) || width == 0 {
        return None;
    }
    let out = (width as f64 * s).floor() as usize;
    let step = (1.0 / s) as f32;
    let mut keep = vec![false; width];
    for j in 0..out {
        let src = ((j as f32 * step).floor() as usize).min(width - 1);
        keep[src] = true;
    }
    Some(keep)
}

/// Scale and shift by least squares, solved on centred data (the normal
/// equations on raw sums lose digits when depths are large).
fn lstsq<T: Sample>(gt: &[T], pred: &[T]) -> Option<(f64, f64)> {
    let (mg, mp) = (mean(gt)?, mean(pred)?);
    let (mut spp, mut spg) = (0.0, 0.0);
    for (&g, &p) in gt.iter().zip(pred) {
        let (g, p): (f64, f64) = (g.into(), p.into());
        spp += (p - mp) * (p - mp);
        spg += (p - mp) * (g - mg);
    }
    if spp == 0.0 {
        return None;
    }
    let scale = spg / spp;
    Some((scale, mg - scale * mp))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_matches_numpy() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median::<f64>(&[]), None);
        assert_eq!(median(&[1.0, f64::NAN]), None);
    }

    #[test]
    fn the_radix_pass_selects_what_a_plain_selection_does() {
        // Past the radix threshold, with ties, both zeros, negatives,
        // infinities, a constant run and values sharing a bucket.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let specials = [0.0f32, -0.0, f32::INFINITY, f32::NEG_INFINITY, 1e-3, 10.0, -5.5];
        for len in [1 << 14, (1 << 14) + 1, 50_001, 200_000] {
            let v: Vec<f32> = (0..len)
                .map(|i| match next() % 10 {
                    0 => specials[i % specials.len()],
                    1 => 2.5,
                    2 => 2.5 + (next() % 64) as f32 * 1e-6,
                    _ => (next() % 1_000_000) as f32 * 1e-4 - 10.0,
                })
                .collect();
            let mut sorted = v.clone();
            sorted.sort_by(|a, b| a.total_cmp(b));
            for k in [1, 2, len / 2, len / 2 + 1, len - 1] {
                let (lo, hi) = middle(&v, k);
                assert_eq!(
                    (lo.to_bits(), hi.to_bits()),
                    (sorted[k - 1].to_bits(), sorted[k].to_bits()),
                    "len {len}, k {k}"
                );
            }
            let widened: Vec<f64> = v.iter().map(|&f| f64::from(f)).collect();
            assert_eq!(median(&v), median(&widened));
            assert_eq!(middle(&widened, len / 2).1, f64::from(sorted[len / 2]));
        }
        assert_eq!(median(&[3.25f32; 70_000]), Some(3.25));
    }

    #[test]
    fn the_median_of_f32_values_is_that_of_their_f64_widening() {
        for v in [
            vec![3.0f32, 1.0, 2.0],
            vec![4.0, -0.0, 0.0, 2.5e-3, 1e-3, 7.0],
            vec![0.1; 5],
        ] {
            let widened: Vec<f64> = v.iter().map(|&f| f64::from(f)).collect();
            assert_eq!(median(&v), median(&widened));
        }
        assert_eq!(median(&[4.0f32, 1.0, 3.0, 2.0]), Some(2.5));
    }

    #[test]
    fn alignment_keeps_every_row_and_subsamples_the_columns_as_torch_does() {
        // ETH3D's 4032x6048 under --alignment_max_res 1024: s = 1024/6048, 1024
        // columns, 1/s = 5.90625 = 189/32 exactly, so column j is floor(189 j / 32).
        let keep = alignment_columns(4032, 6048, 1024).unwrap();
        let cols: Vec<usize> = (0..6048).filter(|&c| keep[c]).collect();
        let want: Vec<usize> = (0..1024).map(|j| 189 * j / 32).collect();
        assert_eq!(cols, want);
        // A frame inside the limit is not resampled (s >= 1), whatever its shape.
        assert_eq!(alignment_columns(480, 640, 1024), None);
        assert_eq!(alignment_columns(1024, 1024, 1024), None);
        // The longer side sets s; the rows still all count.
        let keep = alignment_columns(2000, 100, 1000).unwrap();
        assert_eq!(keep.iter().filter(|&&k| k).count(), 50);
        assert!(keep[0] && keep[2] && !keep[1] && keep[98]);
    }

    #[test]
    fn lstsq_recovers_an_affine_map() {
        let pred = [1.0, 2.0, 3.0, 5.0];
        let gt: Vec<f64> = pred.iter().map(|p| 2.5 * p - 0.75).collect();
        let (s, t) = Scaling::Lstsq.fit(&gt, &pred).unwrap();
        assert!((s - 2.5).abs() < 1e-12 && (t + 0.75).abs() < 1e-12);
        assert_eq!(Scaling::Lstsq.fit(&[1.0, 2.0], &[3.0, 3.0]), None);
    }
}
