//! The standard depth metric suite, on the valid pixels of one image.
//!
//! Formulas (g = ground truth, p = prediction, means over valid pixels):
//! `abs_rel = mean(|g-p|/g)`, `sq_rel = mean((g-p)^2/g)`, `rmse = sqrt(mean((g-p)^2))`,
//! `rmse_log = sqrt(mean((ln g - ln p)^2))`, `log10 = mean(|log10 p - log10 g|)`,
//! `silog = 100 sqrt(mean(e^2) - mean(e)^2)` with `e = ln p - ln g`,
//! `dk = fraction of max(g/p, p/g) < 1.25^k`.
use crate::eval::logs::{ln, ln_f32};
use serde::{Deserialize, Serialize};

/// Metric values, in the order the JSON report lists them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub abs_rel: f64,
    pub sq_rel: f64,
    pub rmse: f64,
    pub rmse_log: f64,
    pub log10: f64,
    pub silog: f64,
    pub d1: f64,
    pub d2: f64,
    pub d3: f64,
}

/// The names, in report order (CSV columns, table columns).
pub const METRIC_NAMES: [&str; 9] = [
    "abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "silog", "d1", "d2", "d3",
];

/// The arithmetic precision of the per-pixel terms, which is what the
/// reference code runs them in (numpy/torch float32 arrays or float64).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    F32,
    F64,
    /// ZoeDepth's SUN RGB-D loader: the ground truth is the file's uint16
    /// divided by 1000.0 in float64 (`np.asarray(..., dtype='uint16') / 1000.0`)
    /// and the prediction stays float32, so every term with the ground truth
    /// is float64 (numpy promotes) while `np.log(pred)` is float32. A ground
    /// truth decoded as f32(mm / 1000) is taken back to mm / 1000 in f64
    /// ([`millimetres_f64`]).
    Mixed,
}

impl Metrics {
    pub fn values(&self) -> [f64; 9] {
        [
            self.abs_rel,
            self.sq_rel,
            self.rmse,
            self.rmse_log,
            self.log10,
            self.silog,
            self.d1,
            self.d2,
            self.d3,
        ]
    }

    pub fn from_values(v: [f64; 9]) -> Self {
        Metrics {
            abs_rel: v[0],
            sq_rel: v[1],
            rmse: v[2],
            rmse_log: v[3],
            log10: v[4],
            silog: v[5],
            d1: v[6],
            d2: v[7],
            d3: v[8],
        }
    }

    /// The mean of each metric over images (the dataset figure).
    pub fn mean<'a>(items: impl IntoIterator<Item = &'a Metrics>) -> Option<Metrics> {
        let mut sum = [0.0f64; 9];
        let mut n = 0usize;
        for m in items {
            for (s, v) in sum.iter_mut().zip(m.values()) {
                *s += v;
            }
            n += 1;
        }
        (n > 0).then(|| Metrics::from_values(sum.map(|s| s / n as f64)))
    }

    /// Rounds every value to f32, as reference code that stores results in
    /// float32 arrays does.
    pub fn rounded_to_f32(&self) -> Metrics {
        Metrics::from_values(self.values().map(|v| v as f32 as f64))
    }

    /// The suite on float32 pixels, as reference code on float32 arrays gets it:
    /// float metrics are float32 scalars, deltas (means of bool arrays) float64.
    pub fn compute_f32(gt: &[f32], pred: &[f32]) -> Metrics {
        assert_eq!(gt.len(), pred.len());
        assert!(!gt.is_empty(), "metrics need at least one valid pixel");
        let m = accumulate_f32(gt, pred);
        Metrics {
            d1: m.d1,
            d2: m.d2,
            d3: m.d3,
            ..m.rounded_to_f32()
        }
    }

    /// Computes the suite on paired valid pixels. `gt` must be > 0 and `pred`
    /// finite and > 0 (the caller's protocol guarantees both); empty input is
    /// the caller's error, not a NaN here.
    pub fn compute(gt: &[f64], pred: &[f64], precision: Precision) -> Metrics {
        assert_eq!(gt.len(), pred.len());
        assert!(!gt.is_empty(), "metrics need at least one valid pixel");
        match precision {
            Precision::F32 => {
                let g: Vec<f32> = gt.iter().map(|&v| v as f32).collect();
                let p: Vec<f32> = pred.iter().map(|&v| v as f32).collect();
                Metrics::compute_f32(&g, &p)
            }
            Precision::F64 => accumulate_f64(gt, pred),
            Precision::Mixed => {
                let g: Vec<f32> = gt.iter().map(|&v| v as f32).collect();
                let p: Vec<f32> = pred.iter().map(|&v| v as f32).collect();
                accumulate_mixed(&g, &p).finish(g.len())
            }
        }
    }
}

/// The float64 value a ground truth decoded from a millimetre PNG had in
/// ZoeDepth's SUN RGB-D loader: `g` = f32(mm / 1000) gives back mm / 1000 in
/// f64 (exact: mm < 2^16); a value that is no such quotient (a float file) is
/// widened as it is.
pub fn millimetres_f64(g: f32) -> f64 {
    let v = (f64::from(g) * 1000.0).round() / 1000.0;
    if v as f32 == g {
        v
    } else {
        f64::from(g)
    }
}

/// [`Precision::Mixed`]'s sums: float32 predictions against float64 ground
/// truth, one pixel after another (numpy's `np.maximum(gt / pred, pred / gt)`,
/// `np.abs(gt - pred) / gt`, ... in float64; `np.log(pred)` in float32).
fn accumulate_mixed(gt: &[f32], pred: &[f32]) -> Sums {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        return unsafe { accumulate_mixed_avx2(gt, pred) };
    }
    accumulate_mixed_body(gt, pred)
}

/// [`accumulate_mixed`] compiled for AVX2 and FMA: `ln_f32`'s fused
/// multiply-adds become one instruction each instead of a call to libm's `fmaf`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn accumulate_mixed_avx2(gt: &[f32], pred: &[f32]) -> Sums {
    accumulate_mixed_body(gt, pred)
}

#[inline(always)]
fn accumulate_mixed_body(gt: &[f32], pred: &[f32]) -> Sums {
    let mut s = Sums::default();
    for (&g32, &p32) in gt.iter().zip(pred) {
        let (g, p) = (millimetres_f64(g32), f64::from(p32));
        let ratio = (g / p).max(p / g);
        for (k, t) in [1.25f64, 1.5625, 1.953125].into_iter().enumerate() {
            s.within[k] += (ratio < t) as u64;
        }
        let d = g - p;
        s.abs_rel += d.abs() / g;
        s.sq_rel += d * d / g;
        s.sq += d * d;
        // ln_f32 takes positive normal numbers; a subnormal goes through f64.
        let ln_p = if positive_normal(p32) {
            ln_f32(p32)
        } else {
            f64::from(p32).ln() as f32
        };
        let e = f64::from(ln_p) - ln(g);
        s.e += e;
        s.e_sq += e * e;
        s.e_abs += e.abs();
    }
    s
}

/// The per-image sums every metric is built from, accumulated in f64.
#[derive(Clone, Copy, Debug, Default)]
struct Sums {
    abs_rel: f64,
    sq_rel: f64,
    sq: f64,
    /// e = ln p - ln g, summed, squared, absolute.
    e: f64,
    e_sq: f64,
    e_abs: f64,
    within: [u64; 3],
}

impl Sums {
    fn add(&mut self, s: &Sums) {
        self.abs_rel += s.abs_rel;
        self.sq_rel += s.sq_rel;
        self.sq += s.sq;
        self.e += s.e;
        self.e_sq += s.e_sq;
        self.e_abs += s.e_abs;
        for k in 0..3 {
            self.within[k] += s.within[k];
        }
    }

    fn finish(&self, n: usize) -> Metrics {
        let n = n as f64;
        let mean_e = self.e / n;
        Metrics {
            abs_rel: self.abs_rel / n,
            sq_rel: self.sq_rel / n,
            rmse: (self.sq / n).sqrt(),
            rmse_log: (self.e_sq / n).sqrt(),
            // log10 p - log10 g = e / ln 10.
            log10: self.e_abs / n * std::f64::consts::LOG10_E,
            // A perfect prediction gives 0 - 0; rounding must not turn it into NaN.
            silog: 100.0 * (self.e_sq / n - mean_e * mean_e).max(0.0).sqrt(),
            d1: self.within[0] as f64 / n,
            d2: self.within[1] as f64 / n,
            d3: self.within[2] as f64 / n,
        }
    }
}

/// Pixels per accumulator row: every lane keeps its own f64 sums, so the loop
/// vectorises without reassociating a sum, and the result is the same on every
/// CPU (the AVX2 build and the baseline build add in the same order).
const LANES: usize = 8;

/// Lane-wise accumulators; `acc[k][i]` is sum k of lane i.
struct Lanes {
    acc: [[f64; LANES]; 6],
    /// Float32 partial sums of the last (at most [`FLUSH`]) rows of pixels,
    /// added into `acc` then: f64 adds do not vectorise as well, and a run of
    /// 32 float32 additions loses ~1e-7 relative of a partial, nothing a
    /// metric's 6th digit can show.
    part: [[f32; LANES]; 6],
    pending: u32,
    within: [[u32; LANES]; 3],
}

const FLUSH: u32 = 32;

impl Lanes {
    fn new() -> Self {
        Lanes {
            acc: [[0.0; LANES]; 6],
            part: [[0.0; LANES]; 6],
            pending: 0,
            within: [[0; LANES]; 3],
        }
    }

    #[inline(always)]
    fn flush(&mut self) {
        for (acc, part) in self.acc.iter_mut().zip(&mut self.part) {
            for i in 0..LANES {
                acc[i] += f64::from(part[i]);
                part[i] = 0.0;
            }
        }
        self.pending = 0;
    }

    /// One row of [`LANES`] pixels, the pixels where `valid`: the per-pixel
    /// terms in float32, as the reference's float32 arrays compute them
    /// (`np.maximum(g/p, p/g)`, `np.abs(g-p)/g`, `(g-p)**2/g`,
    /// `np.log(p) - np.log(g)`), summed in runs of float32 then in f64
    /// (see `part`). Each step is a loop over the
    /// lanes, which the compiler turns into one vector instruction; the terms
    /// of an invalid pixel may be NaN and are selected away, not multiplied by 0.
    #[inline(always)]
    fn add_f32(&mut self, g: &[f32; LANES], p: &[f32; LANES], valid: &[bool; LANES]) {
        let mut ratio = [0.0f32; LANES];
        let mut d = [0.0f32; LANES];
        let mut e = [0.0f32; LANES];
        for i in 0..LANES {
            ratio[i] = (g[i] / p[i]).max(p[i] / g[i]);
            d[i] = g[i] - p[i];
            e[i] = ln_f32(p[i]) - ln_f32(g[i]);
        }
        for (k, t) in [1.25f32, 1.5625, 1.953125].into_iter().enumerate() {
            for i in 0..LANES {
                self.within[k][i] += (valid[i] && ratio[i] < t) as u32;
            }
        }
        // (No closures here: they would not inherit the caller's AVX2.)
        let mut terms = [[0.0f32; LANES]; 6];
        for i in 0..LANES {
            terms[0][i] = d[i].abs() / g[i];
            terms[1][i] = d[i] * d[i] / g[i];
            terms[2][i] = d[i] * d[i];
            terms[3][i] = e[i];
            terms[4][i] = e[i] * e[i];
            terms[5][i] = e[i].abs();
        }
        for (part, term) in self.part.iter_mut().zip(&terms) {
            for i in 0..LANES {
                part[i] += if valid[i] { term[i] } else { 0.0 };
            }
        }
        self.pending += 1;
        if self.pending == FLUSH {
            self.flush();
        }
    }

    /// [`Lanes::add_f32`] in float64 (the float64 protocols), straight into
    /// the f64 sums.
    #[inline(always)]
    fn add_f64(&mut self, g: &[f64; LANES], p: &[f64; LANES], valid: &[bool; LANES]) {
        let mut ratio = [0.0f64; LANES];
        let mut d = [0.0f64; LANES];
        let mut e = [0.0f64; LANES];
        // Four divisions a pixel, the slowest instruction here: p/g serves the
        // ratio and the log error (ln p - ln g = ln(p/g), equal to within an
        // ulp of the logarithms), d/g both relative errors. (Deciding g/p < t
        // by a fused multiply-add instead, exactly, was slower: more registers
        // live than the division saved.)
        let mut rel = [0.0f64; LANES];
        for i in 0..LANES {
            let q = p[i] / g[i];
            let r = g[i] / p[i];
            // A plain select, not f64::max: the inputs are positive normal
            // numbers here (the pass counts any other), so max's NaN rule is
            // two instructions for nothing.
            ratio[i] = if r > q { r } else { q };
            d[i] = g[i] - p[i];
            rel[i] = d[i] / g[i];
            e[i] = ln(q);
        }
        for (k, t) in [1.25f64, 1.5625, 1.953125].into_iter().enumerate() {
            for i in 0..LANES {
                self.within[k][i] += (valid[i] && ratio[i] < t) as u32;
            }
        }
        let mut terms = [[0.0f64; LANES]; 6];
        for i in 0..LANES {
            terms[0][i] = rel[i].abs();
            terms[1][i] = d[i] * rel[i];
            terms[2][i] = d[i] * d[i];
            terms[3][i] = e[i];
            terms[4][i] = e[i] * e[i];
            terms[5][i] = e[i].abs();
        }
        for (acc, term) in self.acc.iter_mut().zip(&terms) {
            for i in 0..LANES {
                acc[i] += if valid[i] { term[i] } else { 0.0 };
            }
        }
    }

    /// Lanes summed in a fixed order.
    fn total(&self) -> Sums {
        let sum = |k: usize| {
            let whole = self.acc[k].iter().sum::<f64>();
            whole + self.part[k].iter().map(|&p| f64::from(p)).sum::<f64>()
        };
        let count = |k: usize| self.within[k].iter().map(|&c| u64::from(c)).sum::<u64>();
        Sums {
            abs_rel: sum(0),
            sq_rel: sum(1),
            sq: sum(2),
            e: sum(3),
            e_sq: sum(4),
            e_abs: sum(5),
            within: [count(0), count(1), count(2)],
        }
    }
}

/// One row of [`LANES`] gathered pixels, of which the first `len` exist, into
/// the lanes: what a pass does per row (a trait with inlined methods, not a
/// closure, so that the AVX2 build of [`chunked`] inlines it).
trait Chunk {
    type T: Copy;
    /// The value the missing pixels of a short last row take (harmless terms).
    const PAD: Self::T;
    fn add(&mut self, lanes: &mut Lanes, g: &[Self::T; LANES], p: &[Self::T; LANES], len: usize);
}

/// The pass over gathered pixels: a lane per position modulo [`LANES`], the
/// last row padded; blocks of 2^31 pixels keep the u32 counters from wrapping.
#[inline(always)]
fn chunked<C: Chunk>(gt: &[C::T], pred: &[C::T], chunk: &mut C) -> Sums {
    let mut total = Sums::default();
    for (gb, pb) in gt.chunks(1 << 31).zip(pred.chunks(1 << 31)) {
        let mut lanes = Lanes::new();
        let (gc, pc) = (gb.chunks_exact(LANES), pb.chunks_exact(LANES));
        let (gr, pr) = (gc.remainder(), pc.remainder());
        for (g, p) in gc.zip(pc) {
            chunk.add(&mut lanes, g.try_into().unwrap(), p.try_into().unwrap(), LANES);
        }
        let (mut g, mut p) = ([C::PAD; LANES], [C::PAD; LANES]);
        g[..gr.len()].copy_from_slice(gr);
        p[..pr.len()].copy_from_slice(pr);
        chunk.add(&mut lanes, &g, &p, gr.len());
        total.add(&lanes.total());
    }
    total
}

/// [`chunked`] compiled for AVX2: 8 float32 lanes per instruction instead of
/// 4, with identical results.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn chunked_avx2<C: Chunk>(gt: &[C::T], pred: &[C::T], chunk: &mut C) -> Sums {
    chunked(gt, pred, chunk)
}

/// [`chunked`], in its AVX2 build where the CPU has it.
fn run_pass<C: Chunk>(gt: &[C::T], pred: &[C::T], chunk: &mut C) -> Sums {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        return unsafe { chunked_avx2(gt, pred, chunk) };
    }
    chunked(gt, pred, chunk)
}

/// Float32 pixels as they are.
struct Plain32;

impl Chunk for Plain32 {
    type T = f32;
    const PAD: f32 = 1.0;
    #[inline(always)]
    fn add(&mut self, lanes: &mut Lanes, g: &[f32; LANES], p: &[f32; LANES], len: usize) {
        let mut valid = [false; LANES];
        for (i, v) in valid.iter_mut().enumerate() {
            *v = i < len;
        }
        lanes.add_f32(g, p, &valid);
    }
}

/// Float64 pixels as they are.
struct Plain64;

impl Chunk for Plain64 {
    type T = f64;
    const PAD: f64 = 1.0;
    #[inline(always)]
    fn add(&mut self, lanes: &mut Lanes, g: &[f64; LANES], p: &[f64; LANES], len: usize) {
        let mut valid = [false; LANES];
        for (i, v) in valid.iter_mut().enumerate() {
            *v = i < len;
        }
        lanes.add_f64(g, p, &valid);
    }
}

/// What one pixel of a float32 protocol without scaling goes through before
/// the metrics, so that masking, clipping and every sum run in one pass over
/// the crop: valid = `gt_min < g < gt_max`; the prediction is clipped to
/// `[min, max]` first (`clip_first`), NaN becomes `min` (`nan_to_min`), it is
/// clipped again (`clip_after`) and floored (`floor`).
#[derive(Clone, Copy, Debug)]
pub struct PixelRule {
    pub gt_min: f32,
    pub gt_max: f32,
    pub min: f32,
    pub max: f32,
    pub clip_first: bool,
    pub nan_to_min: bool,
    pub clip_after: bool,
    pub floor: Option<f32>,
}

impl PixelRule {
    /// `pred[pred < min] = min; pred[pred > max] = max` (NaN passes), as two
    /// selects one after the other: the same values (min < max), and a form
    /// LLVM turns into two vector blends, where the else-if chain became a
    /// compare and branch per lane.
    #[inline(always)]
    pub(crate) fn clip(&self, x: f32) -> f32 {
        let x = if x < self.min { self.min } else { x };
        if x > self.max {
            self.max
        } else {
            x
        }
    }
}

/// Finite, positive and not subnormal (a bit test, so that it vectorises):
/// the bits of such a float lie in [2^23, 255 * 2^23).
#[inline(always)]
fn positive_normal(x: f32) -> bool {
    x.to_bits().wrapping_sub(0x0080_0000) < 0x7f00_0000
}

/// The masked pass: rows of (ground truth, prediction) of equal length. `None`
/// when the image needs the general path: no valid pixel, or a valid pixel
/// whose prediction is NaN, not positive, infinite or subnormal (the general
/// path names the problem, or computes in f64).
#[inline(always)]
fn masked_body(rows: &[(&[f32], &[f32])], rule: &PixelRule) -> Option<(Sums, usize)> {
    let mut lanes = Lanes::new();
    let mut counts = MaskCounts::default();
    for (grow, prow) in rows {
        let (gc, pc) = (grow.chunks_exact(LANES), prow.chunks_exact(LANES));
        let (gr, pr) = (gc.remainder(), pc.remainder());
        for (g, p) in gc.zip(pc) {
            masked_chunk(
                &mut lanes,
                &mut counts,
                rule,
                g.try_into().unwrap(),
                p.try_into().unwrap(),
                LANES,
            );
        }
        let (mut g, mut p) = ([0.0f32; LANES], [1.0f32; LANES]);
        g[..gr.len()].copy_from_slice(gr);
        p[..pr.len()].copy_from_slice(pr);
        masked_chunk(&mut lanes, &mut counts, rule, &g, &p, gr.len());
    }
    let n: u64 = counts.valid.iter().map(|&c| u64::from(c)).sum();
    let bad: u32 = counts.anomalies.iter().sum();
    (n > 0 && bad == 0).then(|| (lanes.total(), n as usize))
}

#[derive(Default)]
struct MaskCounts {
    valid: [u32; LANES],
    /// Valid pixels the float32 pass cannot take (see `masked_body`).
    anomalies: [u32; LANES],
}

/// One row of [`LANES`] pixels of which the first `len` exist.
#[inline(always)]
fn masked_chunk(
    lanes: &mut Lanes,
    counts: &mut MaskCounts,
    rule: &PixelRule,
    g: &[f32; LANES],
    p: &[f32; LANES],
    len: usize,
) {
    // One loop per step, each a vector instruction or two (the flags are the
    // same for every pixel, so they are tested once per row, not per lane).
    let mut q = *p;
    if rule.clip_first {
        for x in &mut q {
            *x = rule.clip(*x);
        }
    }
    if rule.nan_to_min {
        for x in &mut q {
            *x = if x.is_nan() { rule.min } else { *x };
        }
    }
    if rule.clip_after {
        for x in &mut q {
            *x = rule.clip(*x);
        }
    }
    if let Some(f) = rule.floor {
        for x in &mut q {
            *x = x.max(f);
        }
    }
    let mut valid = [false; LANES];
    for i in 0..LANES {
        valid[i] = (i < len) & (g[i] > rule.gt_min) & (g[i] < rule.gt_max);
        counts.valid[i] += valid[i] as u32;
        counts.anomalies[i] += (valid[i] & !(positive_normal(q[i]) & positive_normal(g[i]))) as u32;
    }
    lanes.add_f32(g, &q, &valid);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn masked_avx2(rows: &[(&[f32], &[f32])], rule: &PixelRule) -> Option<(Sums, usize)> {
    masked_body(rows, rule)
}

/// The float32 suite (as [`Metrics::compute_f32`]) over the valid pixels of
/// `rows` under `rule`, in one pass without gathering them; with the count of
/// valid pixels. `None`: take the general path (see `masked_body`). At most
/// 2^32 pixels per lane, i.e. 34 G pixels per image.
pub fn masked_f32(rows: &[(&[f32], &[f32])], rule: &PixelRule) -> Option<(Metrics, usize)> {
    #[cfg(target_arch = "x86_64")]
    let sums = if has_avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        unsafe { masked_avx2(rows, rule) }
    } else {
        masked_body(rows, rule)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let sums = masked_body(rows, rule);
    let (sums, n) = sums?;
    let m = sums.finish(n);
    Some((
        Metrics {
            d1: m.d1,
            d2: m.d2,
            d3: m.d3,
            ..m.rounded_to_f32()
        },
        n,
    ))
}

/// What a gathered valid pixel's prediction goes through after the image's
/// fit, before the metrics: `x * scale + shift`; for a fitted disparity
/// `1 / max(x, 1e-3)`; then the clip to `clip` and the floor, where the
/// protocol has them. Float32 protocols do this in float32 (the scale and
/// shift rounded to f32 first, as numpy does with a float32 array), float64
/// ones in f64.
#[derive(Clone, Copy, Debug)]
pub struct Aligned {
    pub scale: f64,
    pub shift: f64,
    pub disparity: bool,
    pub clip: Option<(f64, f64)>,
    pub floor: Option<f64>,
}

impl Aligned {
    #[inline(always)]
    pub fn f32(&self, p: f32) -> f32 {
        let mut x = p * self.scale as f32 + self.shift as f32;
        if self.disparity {
            x = 1.0 / x.max(1e-3);
        }
        if let Some((lo, hi)) = self.clip {
            // pred[pred < lo] = lo; pred[pred > hi] = hi: NaN passes through.
            let (lo, hi) = (lo as f32, hi as f32);
            // Two selects in turn (lo < hi), which vectorise; see PixelRule::clip.
            x = if x < lo { lo } else { x };
            x = if x > hi { hi } else { x };
        }
        if let Some(f) = self.floor {
            x = x.max(f as f32);
        }
        x
    }

    #[inline(always)]
    pub fn f64(&self, p: f32) -> f64 {
        let mut x = f64::from(p) * self.scale + self.shift;
        if self.disparity {
            x = 1.0 / x.max(1e-3);
        }
        if let Some((lo, hi)) = self.clip {
            x = if x < lo { lo } else { x };
            x = if x > hi { hi } else { x };
        }
        if let Some(f) = self.floor {
            x = x.max(f);
        }
        x
    }
}

/// The metrics of gathered valid pixels under `align`, in one pass without
/// materialising the aligned prediction; `Err(v)` names a prediction that is
/// not finite and positive after the alignment (the metrics are undefined).
pub fn aligned(gt: &[f32], pred: &[f32], align: &Aligned, precision: Precision) -> Result<Metrics, f64> {
    assert_eq!(gt.len(), pred.len());
    assert!(!gt.is_empty(), "metrics need at least one valid pixel");
    if precision == Precision::Mixed {
        // The prediction is aligned and clipped in float32, as the float32
        // array it is; the terms then meet the float64 ground truth.
        let q: Vec<f32> = pred.iter().map(|&p| align.f32(p)).collect();
        if let Some(bad) = q.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(f64::from(*bad));
        }
        return Ok(accumulate_mixed(gt, &q).finish(gt.len()));
    }
    let sums = match precision {
        Precision::F32 => {
            let mut pass = Aligned32 {
                align: *align,
                anomalies: 0,
            };
            let sums = run_pass(gt, pred, &mut pass);
            (pass.anomalies == 0).then_some(sums)
        }
        Precision::F64 => {
            let mut pass = Aligned64 {
                align: *align,
                anomalies: 0,
            };
            let sums = run_pass(gt, pred, &mut pass);
            (pass.anomalies == 0).then_some(sums)
        }
        Precision::Mixed => unreachable!("handled above"),
    };
    if let Some(sums) = sums {
        let m = sums.finish(gt.len());
        return Ok(match precision {
            Precision::F32 => Metrics {
                d1: m.d1,
                d2: m.d2,
                d3: m.d3,
                ..m.rounded_to_f32()
            },
            Precision::F64 | Precision::Mixed => m,
        });
    }
    // Something is not a positive normal number: name a bad value, or (a
    // subnormal) take the general arithmetic on the materialised values.
    match precision {
        Precision::F32 => {
            let q: Vec<f32> = pred.iter().map(|&p| align.f32(p)).collect();
            if let Some(bad) = q.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(f64::from(*bad));
            }
            Ok(Metrics::compute_f32(gt, &q))
        }
        Precision::F64 | Precision::Mixed => {
            let q: Vec<f64> = pred.iter().map(|&p| align.f64(p)).collect();
            if let Some(bad) = q.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(*bad);
            }
            let g: Vec<f64> = gt.iter().map(|&v| f64::from(v)).collect();
            Ok(Metrics::compute(&g, &q, Precision::F64))
        }
    }
}

/// Gathered float32 pixels whose prediction goes through `align` in float32;
/// counts the aligned predictions that are not positive normal numbers.
struct Aligned32 {
    align: Aligned,
    anomalies: u32,
}

impl Chunk for Aligned32 {
    type T = f32;
    const PAD: f32 = 1.0;
    #[inline(always)]
    fn add(&mut self, lanes: &mut Lanes, g: &[f32; LANES], p: &[f32; LANES], len: usize) {
        let mut q = [0.0f32; LANES];
        let mut valid = [false; LANES];
        for i in 0..LANES {
            q[i] = self.align.f32(p[i]);
            valid[i] = i < len;
            self.anomalies += (valid[i] & !(positive_normal(q[i]) & positive_normal(g[i]))) as u32;
        }
        lanes.add_f32(g, &q, &valid);
    }
}

/// [`Aligned32`] with the alignment and the terms in float64.
struct Aligned64 {
    align: Aligned,
    anomalies: u32,
}

impl Chunk for Aligned64 {
    type T = f32;
    const PAD: f32 = 1.0;
    #[inline(always)]
    fn add(&mut self, lanes: &mut Lanes, g: &[f32; LANES], p: &[f32; LANES], len: usize) {
        let (mut g64, mut q) = ([0.0f64; LANES], [0.0f64; LANES]);
        let mut valid = [false; LANES];
        for i in 0..LANES {
            g64[i] = f64::from(g[i]);
            q[i] = self.align.f64(p[i]);
            valid[i] = i < len;
            self.anomalies += (valid[i] & !(q[i].is_finite() & (q[i] >= f64::MIN_POSITIVE))) as u32;
        }
        lanes.add_f64(&g64, &q, &valid);
    }
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Float32 terms. `ln_f32` needs normal inputs: a subnormal pixel (only an
/// unclipped, scaled prediction can be one) sends the image to the f64 pass.
fn accumulate_f32(gt: &[f32], pred: &[f32]) -> Metrics {
    let normal = |v: &[f32]| v.iter().all(|&x| positive_normal(x));
    if !(normal(gt) && normal(pred)) {
        let widen = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        return accumulate_f64(&widen(gt), &widen(pred));
    }
    run_pass(gt, pred, &mut Plain32).finish(gt.len())
}

fn accumulate_f64(gt: &[f64], pred: &[f64]) -> Metrics {
    run_pass(gt, pred, &mut Plain64).finish(gt.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_two_pixels() {
        // g = (1, 2), p = (2, 2): |g-p|/g = (1, 0); ratios (2, 1).
        let m = Metrics::compute(&[1.0, 2.0], &[2.0, 2.0], Precision::F64);
        assert!((m.abs_rel - 0.5).abs() < 1e-15);
        assert!((m.sq_rel - 0.5).abs() < 1e-15);
        assert!((m.rmse - (0.5f64).sqrt()).abs() < 1e-15);
        let l2 = 2f64.ln();
        assert!((m.rmse_log - (l2 * l2 / 2.0).sqrt()).abs() < 1e-15);
        assert!((m.log10 - 2f64.log10() / 2.0).abs() < 1e-15);
        // e = (ln 2, 0): mean(e^2) - mean(e)^2 = l2^2/2 - l2^2/4.
        assert!((m.silog - 100.0 * (l2 * l2 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!((m.d1, m.d2, m.d3), (0.5, 0.5, 0.5));
    }

    #[test]
    fn lanes_and_remainders_give_the_plain_sums() {
        // 8 lanes, 37 pixels (a remainder of 5): the fused pass against a
        // straightforward f64 loop over the same float32 terms.
        let g: Vec<f32> = (0..37).map(|i| 0.5 + i as f32 * 0.25).collect();
        let p: Vec<f32> = (0..37).map(|i| 0.7 + (i * 7 % 11) as f32 * 0.3).collect();
        let m = Metrics::compute_f32(&g, &p);
        let n = g.len() as f64;
        let (mut abs_rel, mut sq, mut e2, mut d1) = (0.0, 0.0, 0.0, 0usize);
        for (&g, &p) in g.iter().zip(&p) {
            let (g, p) = (f64::from(g), f64::from(p));
            abs_rel += (g - p).abs() / g;
            sq += (g - p) * (g - p);
            e2 += (p.ln() - g.ln()).powi(2);
            d1 += ((g / p).max(p / g) < 1.25) as usize;
        }
        assert!((m.abs_rel - abs_rel / n).abs() < 1e-6 * m.abs_rel);
        assert!((m.rmse - (sq / n).sqrt()).abs() < 1e-6 * m.rmse);
        assert!((m.rmse_log - (e2 / n).sqrt()).abs() < 1e-6 * m.rmse_log);
        assert_eq!(m.d1, d1 as f64 / n);
        // The baseline build of the same pass gives the same bits as the one
        // chosen at run time.
        assert_eq!(
            chunked(&g, &p, &mut Plain32).finish(g.len()).rmse_log,
            accumulate_f32(&g, &p).rmse_log
        );
    }

    #[test]
    fn the_masked_pass_equals_gathering_the_valid_pixels_first() {
        // 7 rows of 13 (a remainder of 5 per row), gt with holes and values
        // beyond the cap, predictions beyond the clip and NaN where gt is invalid.
        let (w, h) = (13usize, 7usize);
        let g: Vec<f32> = (0..w * h)
            .map(|i| match i % 9 {
                0 => 0.0,
                4 => 12.0,
                _ => 0.3 + (i * 37 % 101) as f32 * 0.09,
            })
            .collect();
        let p: Vec<f32> = (0..w * h)
            .map(|i| {
                if i % 9 == 0 {
                    f32::NAN
                } else {
                    (i * 53 % 97) as f32 * 0.11
                }
            })
            .collect();
        let rule = PixelRule {
            gt_min: 1e-3,
            gt_max: 10.0,
            min: 1e-3,
            max: 10.0,
            clip_first: true,
            nan_to_min: false,
            clip_after: false,
            floor: None,
        };
        let rows: Vec<(&[f32], &[f32])> = (0..h)
            .map(|r| (&g[r * w..(r + 1) * w], &p[r * w..(r + 1) * w]))
            .collect();
        let (masked, n) = masked_f32(&rows, &rule).expect("no anomalies");
        let (vg, vp): (Vec<f32>, Vec<f32>) = g
            .iter()
            .zip(&p)
            .filter(|(g, _)| **g > 1e-3 && **g < 10.0)
            .map(|(g, p)| (*g, p.clamp(1e-3, 10.0)))
            .unzip();
        assert_eq!(n, vg.len());
        let gathered = Metrics::compute_f32(&vg, &vp);
        assert_eq!(
            (masked.d1, masked.d2, masked.d3),
            (gathered.d1, gathered.d2, gathered.d3)
        );
        for (a, b) in masked.values().iter().zip(gathered.values()) {
            assert!((a - b).abs() <= 1e-6 * b.abs(), "{a} vs {b}");
        }
        // A NaN prediction at a valid pixel sends the image to the general path.
        let mut p2 = p.clone();
        p2[1] = f32::NAN;
        let rule_no_clip = PixelRule {
            clip_first: false,
            ..rule
        };
        let rows2: Vec<(&[f32], &[f32])> = (0..h)
            .map(|r| (&g[r * w..(r + 1) * w], &p2[r * w..(r + 1) * w]))
            .collect();
        assert!(masked_f32(&rows2, &rule_no_clip).is_none());
        // No valid pixel: the general path names it.
        let none: Vec<(&[f32], &[f32])> = vec![(&g[..1], &p[..1])];
        assert!(masked_f32(&none, &rule).is_none());
    }

    #[test]
    fn subnormal_predictions_take_the_f64_pass() {
        let m = Metrics::compute_f32(&[1.0, 1.0], &[1e-40, 1.0]);
        let expected = (f64::from(1e-40f32).ln().powi(2) / 2.0).sqrt() as f32 as f64;
        assert!((m.rmse_log - expected).abs() < 1e-6 * expected, "{}", m.rmse_log);
    }

    #[test]
    fn thresholds_are_strict() {
        // ratio exactly 1.25 does not count for d1.
        let m = Metrics::compute(&[1.0], &[1.25], Precision::F64);
        assert_eq!((m.d1, m.d2), (0.0, 1.0));
        let m = Metrics::compute(&[1.0], &[1.25], Precision::F32);
        assert_eq!((m.d1, m.d2), (0.0, 1.0));
    }
}
