//! The standard depth metric suite, on the valid pixels of one image.
//!
//! Formulas (g = ground truth, p = prediction, means over valid pixels):
//! `abs_rel = mean(|g-p|/g)`, `sq_rel = mean((g-p)^2/g)`, `rmse = sqrt(mean((g-p)^2))`,
//! `rmse_log = sqrt(mean((ln g - ln p)^2))`, `log10 = mean(|log10 p - log10 g|)`,
//! `silog = 100 sqrt(mean(e^2) - mean(e)^2)` with `e = ln p - ln g`,
//! `dk = fraction of max(g/p, p/g) < 1.25^k`.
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
        let m = accumulate(gt, pred);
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
            Precision::F64 => accumulate(gt, pred),
        }
    }
}

/// Per-pixel arithmetic in `T` (divisions, differences, thresholds), sums in
/// f64 (the reference's pairwise float32 sums differ from these by ~1e-7
/// relative). Logarithms come from [`ln`], computed in f64 on the same values.
trait Real: Copy + PartialOrd + std::ops::Sub<Output = Self> + std::ops::Div<Output = Self> {
    fn abs(self) -> Self;
    fn f64(self) -> f64;
    fn threshold(k: i32) -> Self;
}

impl Real for f32 {
    fn abs(self) -> Self {
        f32::abs(self)
    }
    fn f64(self) -> f64 {
        self as f64
    }
    fn threshold(k: i32) -> Self {
        1.25f32.powi(k)
    }
}

impl Real for f64 {
    fn abs(self) -> Self {
        f64::abs(self)
    }
    fn f64(self) -> f64 {
        self
    }
    fn threshold(k: i32) -> Self {
        1.25f64.powi(k)
    }
}

fn accumulate<T: Real>(gt: &[T], pred: &[T]) -> Metrics {
    let (t1, t2, t3) = (T::threshold(1), T::threshold(2), T::threshold(3));
    let log_g: Vec<f64> = gt.iter().map(|g| ln(g.f64())).collect();
    let log_p: Vec<f64> = pred.iter().map(|p| ln(p.f64())).collect();
    let (mut abs_rel, mut sq_rel, mut sq) = (0.0, 0.0, 0.0);
    let (mut c1, mut c2, mut c3) = (0usize, 0usize, 0usize);
    for (&g, &p) in gt.iter().zip(pred) {
        let ratio = {
            let (a, b) = (g / p, p / g);
            if a > b {
                a
            } else {
                b
            }
        };
        c1 += (ratio < t1) as usize;
        c2 += (ratio < t2) as usize;
        c3 += (ratio < t3) as usize;
        let diff = (g - p).f64();
        let gf = g.f64();
        abs_rel += (g - p).abs().f64() / gf;
        sq_rel += diff * diff / gf;
        sq += diff * diff;
    }
    // e = ln p - ln g; log10 p - log10 g = e / ln 10.
    let (mut e_sum, mut e_sq, mut e_abs) = (0.0, 0.0, 0.0);
    for (lg, lp) in log_g.iter().zip(&log_p) {
        let e = lp - lg;
        e_sum += e;
        e_sq += e * e;
        e_abs += e.abs();
    }
    let n = gt.len() as f64;
    let mean_e = e_sum / n;
    Metrics {
        abs_rel: abs_rel / n,
        sq_rel: sq_rel / n,
        rmse: (sq / n).sqrt(),
        rmse_log: (e_sq / n).sqrt(),
        log10: e_abs / n * std::f64::consts::LOG10_E,
        // A perfect prediction gives 0 - 0; rounding must not turn it into NaN.
        silog: 100.0 * (e_sq / n - mean_e * mean_e).max(0.0).sqrt(),
        d1: c1 as f64 / n,
        d2: c2 as f64 / n,
        d3: c3 as f64 / n,
    }
}

/// Natural logarithm of a positive, finite, normal f64, branch-free so that
/// loops over it vectorize (libm's `ln` is a call per pixel and was half of
/// the scoring time). x = 2^k * m with m in [sqrt(1/2), sqrt(2)); ln m =
/// 2 atanh(s), s = (m-1)/(m+1), |s| < 0.172, summed to s^21: relative error
/// below 1e-15, far inside what any metric can show.
#[inline]
pub fn ln(x: f64) -> f64 {
    const SQRT2: f64 = std::f64::consts::SQRT_2;
    // The exponent as an f64 through the 2^52 trick (integer-to-float
    // conversions of 64-bit lanes do not vectorize on x86-64 without AVX-512).
    const TWO52: f64 = 4_503_599_627_370_496.0;
    let bits = x.to_bits();
    let exp_field = f64::from_bits((bits >> 52) | TWO52.to_bits()) - TWO52;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m >= SQRT2;
    m = if big { m * 0.5 } else { m };
    let k = exp_field - 1023.0 + if big { 1.0 } else { 0.0 };
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let mut poly = 1.0 / 21.0;
    for c in [19.0, 17.0, 15.0, 13.0, 11.0, 9.0, 7.0, 5.0, 3.0, 1.0] {
        poly = poly * s2 + 1.0 / c;
    }
    2.0 * s * poly + k * std::f64::consts::LN_2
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
    fn ln_matches_std_to_1e_15() {
        let mut worst = 0.0f64;
        let mut x = 1e-7;
        while x < 1e5 {
            for y in [x, x * 1.000_123_4, f64::from(x as f32)] {
                let (a, b) = (ln(y), y.ln());
                worst = worst.max((a - b).abs() / b.abs().max(1e-300).max(1e-12_f64.max(b.abs())));
                assert!(
                    (a - b).abs() <= 1e-15 * b.abs().max(1.0),
                    "ln({y}) = {a}, std {b}"
                );
            }
            x *= 1.37;
        }
        assert_eq!(ln(1.0), 0.0);
        assert!(worst < 1e-14);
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
