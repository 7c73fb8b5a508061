//! The script's per-image errors over the valid pixels: the global errors
//! (`compute_global_errors`) and the directed depth errors
//! (`compute_directed_depth_error`), in the work dtype and numpy's order.
use super::numpy::{mean, Real};

/// rel, sq_rel, rms, log10, thr1, thr2, thr3 of one image, as the script
/// stores them (float32), and dde_0, dde_m, dde_p.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GlobalErrors {
    pub rel: f32,
    pub sq_rel: f32,
    pub rms: f32,
    /// NaN where a prediction is negative (its log10 is NaN).
    pub log10: f32,
    pub thr: [f32; 3],
    pub dde_0: f32,
    pub dde_m: f32,
    pub dde_p: f32,
}

/// The reference plane of the directed depth error: the fronto-parallel
/// plane at 3 m z-depth (the script's argument `3.0`).
pub const DDE_PLANE_M: f64 = 3.0;

/// The errors of the `n = gt.len()` valid pixels (gt and pred gathered in
/// row-major order, both non-zero). Every elementwise operation is in `T`,
/// every mean is numpy's pairwise mean in `T`; the threshold and DDE fractions
/// are exact counts divided in float64.
pub fn global_errors<T: Real>(gt: &[T], pred: &[T]) -> GlobalErrors {
    assert_eq!(gt.len(), pred.len());
    assert!(!gt.is_empty(), "no valid pixel");
    let n = gt.len();
    let (g, p) = (|i: usize| gt[i], |i: usize| pred[i]);
    // thresh = np.maximum(gt / pred, pred / gt); the limits 1.25, 1.25^2 and
    // 1.25^3 are exact in float32. A negative prediction gives a negative
    // ratio, which counts as within every threshold (the script's quirk).
    let limits = [1.25, 1.5625, 1.953125].map(T::from_f64);
    let mut within = [0usize; 3];
    for i in 0..n {
        let (a, b) = (g(i) / p(i), p(i) / g(i));
        let t = if a >= b { a } else { b };
        for (k, lim) in limits.iter().enumerate() {
            within[k] += (t < *lim) as usize;
        }
    }
    let fraction = |count: usize| (count as f64 / n as f64) as f32;
    let sq = |i: usize| {
        let d = g(i) - p(i);
        d * d
    };
    let rms = mean(n, &sq).sqrt();
    let log10 = mean(n, &|i| (g(i).log10() - p(i).log10()).abs());
    let rel = mean(n, &|i| (g(i) - p(i)).abs() / g(i));
    let sq_rel = mean(n, &|i| sq(i) / g(i));

    // DDE: 1 = nearer than (or on) the plane, 0 = farther; no tolerance band.
    let plane = T::from_f64(DDE_PLANE_M);
    let (mut same, mut in_front, mut behind) = (0usize, 0usize, 0usize);
    for i in 0..n {
        let (near_g, near_p) = (g(i) <= plane, p(i) <= plane);
        same += (near_g == near_p) as usize;
        // pred - gt == 1: predicted in front of the plane, truly behind it.
        in_front += (near_p && !near_g) as usize;
        behind += (!near_p && near_g) as usize;
    }
    GlobalErrors {
        rel: rel.to_f64() as f32,
        sq_rel: sq_rel.to_f64() as f32,
        rms: rms.to_f64() as f32,
        log10: log10.to_f64() as f32,
        thr: within.map(fraction),
        dde_0: fraction(same),
        dde_m: fraction(in_front),
        dde_p: fraction(behind),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_prediction_scores_zero_error() {
        let g = vec![1.5f32, 2.5, 3.5, 4.0];
        let e = global_errors(&g, &g);
        assert_eq!((e.rel, e.sq_rel, e.rms, e.log10), (0.0, 0.0, 0.0, 0.0));
        assert_eq!(e.thr, [1.0; 3]);
        assert_eq!((e.dde_0, e.dde_m, e.dde_p), (1.0, 0.0, 0.0));
    }

    #[test]
    fn directed_errors_split_by_the_3_m_plane() {
        // gt near/far vs pred: (2 -> 4): behind (dde_p), (4 -> 2): in front
        // (dde_m), (3 -> 3): on the plane counts as near, same side.
        let g = [2.0f64, 4.0, 3.0, 5.0];
        let p = [4.0f64, 2.0, 3.0, 6.0];
        let e = global_errors(&g, &p);
        assert_eq!((e.dde_0, e.dde_m, e.dde_p), (0.5, 0.25, 0.25));
    }

    #[test]
    fn negative_prediction_counts_as_accurate_and_makes_log10_nan() {
        let g = [2.0f32, 2.0];
        let p = [-0.5f32, 2.0];
        let e = global_errors(&g, &p);
        assert_eq!(e.thr, [1.0; 3]);
        assert!(e.log10.is_nan());
        assert!(e.rel > 0.0 && e.rms > 0.0);
        assert_eq!(e.dde_0, 1.0); // both near
    }
}
