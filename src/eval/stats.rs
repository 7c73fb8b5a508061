//! Uncertainty of a dataset figure: percentile bootstrap intervals over
//! images, and the paired sign-flip permutation test between two models.
//!
//! A dataset figure is the mean of per-image values (every protocol here
//! averages per image), so a replicate resamples the image list with
//! replacement and takes the mean again. The random stream is PCG-64 (MCG)
//! seeded with `seed`; index `k` of replicate `r` is the high half of
//! `next_u64() * n` (Lemire's multiply, whose bias at n < 2^32 is below
//! 2^-32). Everything runs on one thread in a fixed order, so the numbers do
//! not depend on `-j`.
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// The seed used when none is given.
pub const DEFAULT_SEED: u64 = 20221;

/// numpy's `percentile(values, q)` with the default linear interpolation, on
/// sorted values.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    assert!(!sorted.is_empty());
    let pos = q / 100.0 * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

fn draw(rng: &mut Pcg64Mcg, n: usize) -> usize {
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}

/// For each column of `rows` (one row per image), the percentile bootstrap
/// interval of the column mean: `replicates` resamples, central `ci` percent.
pub fn bootstrap_mean_ci<const K: usize>(
    rows: &[[f64; K]],
    replicates: usize,
    ci: f64,
    seed: u64,
) -> [(f64, f64); K] {
    assert!(!rows.is_empty() && replicates > 0);
    let n = rows.len();
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut means: Vec<[f64; K]> = Vec::with_capacity(replicates);
    for _ in 0..replicates {
        let mut sum = [0.0f64; K];
        for _ in 0..n {
            let row = &rows[draw(&mut rng, n)];
            for (s, v) in sum.iter_mut().zip(row) {
                *s += v;
            }
        }
        means.push(sum.map(|s| s / n as f64));
    }
    let tail = (100.0 - ci) / 2.0;
    std::array::from_fn(|k| {
        let mut col: Vec<f64> = means.iter().map(|m| m[k]).collect();
        col.sort_by(f64::total_cmp);
        (percentile(&col, tail), percentile(&col, 100.0 - tail))
    })
}

/// The percentile bootstrap interval of each of `K` statistics computed from
/// resampled items: each replicate draws `n` item indices with replacement
/// (the same stream as [`bootstrap_mean_ci`]) and hands them to `stat`. For
/// figures that are no plain per-image mean (the iBims-1 planes, pooled over
/// the drawn images). Replicates where a statistic is NaN are left out of its
/// interval; NaN where all are.
pub fn bootstrap_ci<const K: usize>(
    n: usize,
    replicates: usize,
    ci: f64,
    seed: u64,
    stat: impl Fn(&[usize]) -> [f64; K],
) -> [(f64, f64); K] {
    assert!(n > 0 && replicates > 0);
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut drawn = vec![0usize; n];
    let mut values: Vec<[f64; K]> = Vec::with_capacity(replicates);
    for _ in 0..replicates {
        for d in drawn.iter_mut() {
            *d = draw(&mut rng, n);
        }
        values.push(stat(&drawn));
    }
    let tail = (100.0 - ci) / 2.0;
    std::array::from_fn(|k| {
        let mut col: Vec<f64> = values.iter().map(|m| m[k]).filter(|v| !v.is_nan()).collect();
        if col.is_empty() {
            return (f64::NAN, f64::NAN);
        }
        col.sort_by(f64::total_cmp);
        (percentile(&col, tail), percentile(&col, 100.0 - tail))
    })
}

/// How the permutation p-value was obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PermutationKind {
    /// All 2^n sign patterns.
    Exact,
    /// `n` random sign patterns; p = (1 + hits) / (1 + n).
    Random,
}

/// Largest image count whose 2^n sign patterns are enumerated.
pub const MAX_EXACT_IMAGES: usize = 20;

/// Two-sided paired sign-flip permutation test of mean(d) = 0, d = b - a per
/// image: the share of sign patterns whose |mean| reaches the observed one.
/// Exact for up to [`MAX_EXACT_IMAGES`] images, else `random` patterns.
pub fn sign_flip_p(d: &[f64], random: usize, seed: u64) -> (f64, PermutationKind) {
    assert!(!d.is_empty());
    let observed = d.iter().sum::<f64>().abs();
    // Patterns that tie the observed sum up to rounding count as reaching it.
    let tol = 1e-9 * d.iter().map(|v| v.abs()).sum::<f64>();
    let reaches = |s: f64| s.abs() >= observed - tol;
    if d.len() <= MAX_EXACT_IMAGES {
        let n = d.len();
        let hits = (0u64..1 << n)
            .filter(|mask| {
                let s: f64 = d
                    .iter()
                    .enumerate()
                    .map(|(i, v)| if mask >> i & 1 == 1 { -v } else { *v })
                    .sum();
                reaches(s)
            })
            .count();
        return (hits as f64 / (1u64 << n) as f64, PermutationKind::Exact);
    }
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut hits = 0usize;
    for _ in 0..random {
        let mut s = 0.0;
        let mut bits = 0u64;
        for (i, v) in d.iter().enumerate() {
            if i % 64 == 0 {
                bits = rng.next_u64();
            }
            s += if bits >> (i % 64) & 1 == 1 { -v } else { *v };
        }
        hits += reaches(s) as usize;
    }
    ((1 + hits) as f64 / (1 + random) as f64, PermutationKind::Random)
}

/// How many paired differences d = b - a favour B: d < 0 where lower is
/// better (the errors), d > 0 where higher is (the delta accuracies).
pub fn wins(d: &[f64], lower_is_better: bool) -> usize {
    d.iter()
        .filter(|&&x| if lower_is_better { x < 0.0 } else { x > 0.0 })
        .count()
}

/// The paired bootstrap interval of mean(b) - mean(a): images resampled
/// together, `replicates` times, central `ci` percent.
pub fn paired_diff_ci(d: &[f64], replicates: usize, ci: f64, seed: u64) -> (f64, f64) {
    let rows: Vec<[f64; 1]> = d.iter().map(|&v| [v]).collect();
    bootstrap_mean_ci(&rows, replicates, ci, seed)[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_matches_numpy_linear() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 100.0), 4.0);
        assert_eq!(percentile(&v, 50.0), 2.5);
        // np.percentile([1, 2, 3, 4], 2.5) == 1.075
        assert!((percentile(&v, 2.5) - 1.075).abs() < 1e-12);
    }

    /// The general bootstrap draws the same stream: with the mean as its
    /// statistic it gives the mean bootstrap's intervals.
    #[test]
    fn bootstrap_ci_of_the_mean_is_bootstrap_mean_ci() {
        let rows: Vec<[f64; 2]> = (0..37)
            .map(|i| [(i * 7 % 11) as f64, (i as f64).sqrt()])
            .collect();
        let general = bootstrap_ci(rows.len(), 300, 90.0, 5, |drawn| {
            let mut s = [0.0; 2];
            for &i in drawn {
                s[0] += rows[i][0];
                s[1] += rows[i][1];
            }
            s.map(|v| v / drawn.len() as f64)
        });
        assert_eq!(general, bootstrap_mean_ci(&rows, 300, 90.0, 5));
        let nan = bootstrap_ci(3, 10, 95.0, 1, |_| [f64::NAN]);
        assert!(nan[0].0.is_nan() && nan[0].1.is_nan());
    }

    #[test]
    fn a_constant_column_has_a_collapsed_interval() {
        let rows = vec![[0.25f64, 1.0]; 30];
        let ci = bootstrap_mean_ci(&rows, 200, 95.0, 1);
        assert_eq!(ci, [(0.25, 0.25), (1.0, 1.0)]);
    }

    #[test]
    fn identical_predictions_give_p_one() {
        assert_eq!(sign_flip_p(&[0.0; 5], 100, 1), (1.0, PermutationKind::Exact));
        assert_eq!(sign_flip_p(&[0.0; 50], 100, 1).0, 1.0);
    }

    #[test]
    fn exact_distribution_enumerated_by_hand() {
        // d = [1, 2, 3]: the 8 sign patterns give |sum| 6, 4, 2, 0, 0, 2, 4, 6.
        // Observed 6: 2 of 8 reach it. Observed |1 - 2 + 3| = 2 for d = [1, -2, 3]:
        // |sum| over patterns is {6, 4, 2, 0, 0, 2, 4, 6} too, and 6 of 8 reach 2.
        assert_eq!(sign_flip_p(&[1.0, 2.0, 3.0], 0, 0).0, 0.25);
        assert_eq!(sign_flip_p(&[1.0, -2.0, 3.0], 0, 0).0, 0.75);
        // Four equal positive differences: only the all-plus and all-minus patterns.
        assert_eq!(sign_flip_p(&[0.5; 4], 0, 0).0, 2.0 / 16.0);
    }

    #[test]
    fn random_flips_approach_the_exact_value() {
        // 22 images (past the exact limit): compare with the exact count computed here.
        let d: Vec<f64> = (0..22).map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.3).collect();
        let observed = d.iter().sum::<f64>().abs();
        let exact = (0u64..1 << 22)
            .step_by(1)
            .filter(|m| {
                let s: f64 = d
                    .iter()
                    .enumerate()
                    .map(|(i, v)| if m >> i & 1 == 1 { -v } else { *v })
                    .sum();
                s.abs() >= observed - 1e-9
            })
            .count() as f64
            / (1u64 << 22) as f64;
        let (p, kind) = sign_flip_p(&d, 20000, 7);
        assert_eq!(kind, PermutationKind::Random);
        assert!((p - exact).abs() < 0.01, "{p} vs {exact}");
    }

    #[test]
    fn the_interval_is_deterministic_and_covers_the_mean() {
        let rows: Vec<[f64; 1]> = (0..200).map(|i| [((i * 37) % 101) as f64 / 100.0]).collect();
        let a = bootstrap_mean_ci(&rows, 1000, 95.0, 3);
        assert_eq!(a, bootstrap_mean_ci(&rows, 1000, 95.0, 3));
        let mean = rows.iter().map(|r| r[0]).sum::<f64>() / 200.0;
        let (lo, hi) = a[0];
        assert!(lo < mean && mean < hi);
        // The normal approximation: mean +- 1.96 sd / sqrt(n), within 10%.
        let sd = (rows.iter().map(|r| (r[0] - mean).powi(2)).sum::<f64>() / 200.0).sqrt();
        let half = 1.96 * sd / 200f64.sqrt();
        assert!(
            ((hi - lo) / 2.0 - half).abs() < 0.1 * half,
            "{lo} {hi} vs +-{half}"
        );
    }
}
