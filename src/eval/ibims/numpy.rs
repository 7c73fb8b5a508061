//! numpy's arithmetic where the iBims-1 script's results depend on it: the
//! work dtype (float32 or float64, whichever numpy's promotion picks), its
//! pairwise summation order, and `np.mean` / `np.nanmean` built on it.
//!
//! With float32 inputs the script's global errors are float32 sums of up to
//! 307 200 terms; the same formulas summed in another order (or in float64)
//! differ from the script by 1-19 float32 ulps on about a third of the values.
//! Summing in numpy's order makes them bit-exact.
use std::fmt::Debug;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A float dtype the script's arrays can have: numpy's float32 or float64.
pub trait Real:
    Copy
    + Debug
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Send
    + Sync
{
    const ZERO: Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    fn abs(self) -> Self;
    fn sqrt(self) -> Self;
    /// numpy's `log10` of this dtype (float32: the C library's `log10f`).
    fn log10(self) -> Self;
    fn is_nan(self) -> bool;
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn abs(self) -> Self {
        f32::abs(self)
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    fn log10(self) -> Self {
        f32::log10(self)
    }
    fn is_nan(self) -> bool {
        f32::is_nan(self)
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn abs(self) -> Self {
        f64::abs(self)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn log10(self) -> Self {
        f64::log10(self)
    }
    fn is_nan(self) -> bool {
        f64::is_nan(self)
    }
}

/// numpy's block size of its pairwise summation (`PW_BLOCKSIZE`).
const BLOCK: usize = 128;

/// `np.add.reduce` of the `n` values `term(0..n)`, in numpy's order: fewer
/// than 8 terms one by one; up to 128 with 8 interleaved accumulators combined
/// as ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), the remainder added
/// one by one; more split in two halves at a multiple of 8, recursively.
/// Terms are computed on the fly, so no temporary array is made.
pub fn pairwise_sum<T: Real>(n: usize, term: &impl Fn(usize) -> T) -> T {
    // The reduction starts from the identity 0, then adds the pairwise sum.
    T::ZERO + pairwise(0, n, term)
}

fn pairwise<T: Real>(start: usize, n: usize, term: &impl Fn(usize) -> T) -> T {
    if n < 8 {
        let mut res = -T::ZERO;
        for i in start..start + n {
            res = res + term(i);
        }
        res
    } else if n <= BLOCK {
        let mut r: [T; 8] = std::array::from_fn(|k| term(start + k));
        let whole = n - n % 8;
        let mut i = 8;
        while i < whole {
            for (k, acc) in r.iter_mut().enumerate() {
                *acc = *acc + term(start + i + k);
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for j in whole..n {
            res = res + term(start + j);
        }
        res
    } else {
        let half = n / 2;
        let half = half - half % 8;
        pairwise(start, half, term) + pairwise(start + half, n - half, term)
    }
}

/// `np.mean` of `n` terms in their dtype: the pairwise sum divided by the
/// count (float32: correctly rounded, as a float64 division rounded would be).
pub fn mean<T: Real>(n: usize, term: &impl Fn(usize) -> T) -> T {
    T::from_f64(pairwise_sum(n, term).to_f64() / n as f64)
}

/// `np.nanmean` of an array: NaN replaced by 0, the whole array summed
/// pairwise (so the zeros keep their places in the summation tree), divided
/// by the number of non-NaN values in float64 and rounded to the dtype.
/// `None` where every value is NaN (numpy warns and gives nan).
pub fn nanmean<T: Real>(values: &[T]) -> Option<T> {
    let count = values.iter().filter(|v| !v.is_nan()).count();
    if count == 0 {
        return None;
    }
    let sum = pairwise_sum(values.len(), &|i| {
        let v = values[i];
        if v.is_nan() {
            T::ZERO
        } else {
            v
        }
    });
    Some(T::from_f64(sum.to_f64() / count as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pairwise tree against a plain left-to-right sum: they agree exactly
    /// on integers (no rounding), and the tree is more accurate on floats.
    #[test]
    fn pairwise_sum_is_exact_on_integers_and_closer_than_sequential() {
        for n in [0usize, 1, 7, 8, 9, 127, 128, 129, 1000, 4099] {
            let ints = pairwise_sum(n, &|i| (i % 97) as f32);
            let exact: u64 = (0..n as u64).map(|i| i % 97).sum();
            assert_eq!(ints as u64, exact, "n = {n}");
        }
        let n = 300_000;
        let term = |i: usize| 0.1f32 + (i % 13) as f32 * 1e-3;
        let exact: f64 = (0..n).map(|i| term(i) as f64).sum();
        let tree = pairwise_sum(n, &term) as f64;
        let seq: f32 = (0..n).map(term).sum();
        assert!((tree - exact).abs() < (seq as f64 - exact).abs() / 10.0);
    }

    /// Order matters in float32: the tree gives a different (numpy's) result
    /// than a sequential sum on a case built to show it.
    #[test]
    fn pairwise_order_differs_from_sequential_in_float32() {
        let v: Vec<f32> = vec![0.1; 100_000];
        let seq: f32 = v.iter().sum();
        assert_ne!(pairwise_sum(v.len(), &|i| v[i]), seq);
    }

    #[test]
    fn nanmean_skips_nan_and_is_none_when_all_are() {
        assert_eq!(nanmean(&[1.0f32, f32::NAN, 3.0]), Some(2.0));
        assert_eq!(nanmean(&[f32::NAN, f32::NAN]), None);
        assert_eq!(nanmean::<f64>(&[]), None);
    }
}
