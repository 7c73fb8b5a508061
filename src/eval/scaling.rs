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
}

impl Sample for f32 {
    fn total_cmp(&self, other: &Self) -> std::cmp::Ordering {
        f32::total_cmp(self, other)
    }
}

impl Sample for f64 {
    fn total_cmp(&self, other: &Self) -> std::cmp::Ordering {
        f64::total_cmp(self, other)
    }
}

/// numpy's median: the middle value, or the mean of the two middle values.
pub fn median<T: Sample>(values: &[T]) -> Option<f64> {
    if values.is_empty() || values.iter().any(|v| (*v).into().is_nan()) {
        return None;
    }
    let mut v = values.to_vec();
    let n = v.len();
    let (_, &mut hi, _) = v.select_nth_unstable_by(n / 2, |a, b| a.total_cmp(b));
    let hi: f64 = hi.into();
    if n % 2 == 1 {
        Some(hi)
    } else {
        let lo = v[..n / 2]
            .iter()
            .map(|&x| x.into())
            .fold(f64::NEG_INFINITY, f64::max);
        Some((lo + hi) / 2.0)
    }
}

pub fn mean<T: Sample>(values: &[T]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().map(|&v| v.into()).sum::<f64>() / values.len() as f64)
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
    fn lstsq_recovers_an_affine_map() {
        let pred = [1.0, 2.0, 3.0, 5.0];
        let gt: Vec<f64> = pred.iter().map(|p| 2.5 * p - 0.75).collect();
        let (s, t) = Scaling::Lstsq.fit(&gt, &pred).unwrap();
        assert!((s - 2.5).abs() < 1e-12 && (t + 0.75).abs() < 1e-12);
        assert_eq!(Scaling::Lstsq.fit(&[1.0, 2.0], &[3.0, 3.0]), None);
    }
}
