//! The logarithms the metrics take, fast and to the reference's precision: every
//! log error needs one per pixel, and the float32 protocols must round as numpy's
//! float32 `np.log` does.

/// Natural logarithm of a positive, normal, finite f32, in f32, branch-free so
/// that it vectorises: Cephes' `logf` (x = 2^k m, m in [sqrt(1/2), sqrt(2)),
/// a degree-9 polynomial in m - 1, ln 2 split in two parts); within 1 ulp of
/// the correctly rounded value on the depths metrics see, like numpy's own
/// float32 `np.log`, which is what the float32 reference code calls.
///
/// The polynomial's Horner steps are fused multiply-adds: they form one
/// dependency chain, which FMA shortens by half (a third of the float32
/// scoring time). The hot loops that call this are compiled with FMA (their
/// AVX2 builds); anywhere else `mul_add` is libm's `fmaf`, correctly rounded
/// too, so every build gives the same values, only slower.
#[inline(always)]
pub fn ln_f32(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut k = ((bits >> 23) as i32 - 126) as f32;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000); // in [0.5, 1)
    let small = m < std::f32::consts::FRAC_1_SQRT_2;
    k -= if small { 1.0 } else { 0.0 };
    let x = if small { m + m } else { m } - 1.0;
    let z = x * x;
    let mut y = 0.070_376_836f32;
    for c in [
        -0.115_146_1,
        0.116_769_984,
        -0.124_201_41,
        0.142_493_23,
        -0.166_680_57,
        0.200_007_14,
        -0.249_999_94,
        0.333_333_3,
    ] {
        y = y.mul_add(x, c);
    }
    y = y * x * z;
    y += -0.000_212_194_44 * k;
    y += -0.5 * z;
    x + y + 0.693_359_4 * k
}

/// Natural logarithm of a positive, finite, normal f64, branch-free so that
/// loops over it vectorize (libm's `ln` is a call per pixel and was half of
/// the scoring time). x = 2^k * m with m in [sqrt(1/2), sqrt(2)); ln m =
/// 2 atanh(s), s = (m-1)/(m+1), |s| < 0.172, by a minimax polynomial in s^2:
/// relative error below 1e-15, far inside what any metric can show. The polynomial's steps
/// are fused multiply-adds, as in [`ln_f32`] (and for the same reason, always
/// inlined into the AVX2+FMA builds of the loops).
#[inline(always)]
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
    let z = s * s;
    // 2 atanh(s) = 2s + s R(z), R(z) = 2z/3 + 2z^2/5 + ...: fdlibm's minimax
    // fit of R on |s| < 0.1716 (e_log.c's Lg1..Lg7, error below 2^-58.45; these literals are its
    // bit patterns 0x3FE5555555555593 .. 0x3FC2F112DF3E5244 exactly),
    // seven terms where the plain series needs ten for the same precision.
    let mut r: f64 = 0.147_981_986_051_165_86;
    for c in [
        0.153_138_376_992_093_73,
        0.181_835_721_616_180_5,
        0.222_221_984_321_497_84,
        0.285_714_287_436_623_9,
        0.399_999_999_994_094_2,
        0.666_666_666_666_673_5,
    ] {
        r = r.mul_add(z, c);
    }
    let two_s = s + s;
    (s * z).mul_add(r, two_s) + k * std::f64::consts::LN_2
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn ln_is_within_two_ulps_of_std_over_the_depths_and_ratios() {
        // A million points from 1e-3 to 1e3 (depths and p/g ratios); where
        // |ln x| < 1e-3 the ulp shrinks without bound, and the absolute bound
        // of the test above applies. (The earlier series reached 3 ulps.)
        let (mut x, mut worst) = (1e-3f64, 0u64);
        while x < 1e3 {
            let (a, b) = (ln(x), x.ln());
            if b.abs() > 1e-3 {
                worst = worst.max((a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs());
            }
            x *= 1.000_013_7;
        }
        assert!(worst <= 2, "ln is off by {worst} ulp");
    }

    #[test]
    fn ln_f32_is_within_one_ulp_of_the_rounded_value() {
        // Every 97th float32 from 1e-4 to 1e6 (depths, ratios and scaled
        // predictions live there), against ln in f64 rounded to f32.
        let (mut x, mut worst) = (1e-4f32, 0u32);
        while x < 1e6 {
            let (ours, exact) = (ln_f32(x), (f64::from(x)).ln() as f32);
            let ulps = (ours.to_bits() as i64 - exact.to_bits() as i64).unsigned_abs() as u32;
            // Around ln = 0 the ulp shrinks without bound; compare absolutely there.
            if (ours - exact).abs() > 1e-7 {
                worst = worst.max(ulps);
            }
            x = f32::from_bits(x.to_bits() + 97);
        }
        assert!(worst <= 1, "ln_f32 is off by {worst} ulp");
        assert_eq!(ln_f32(1.0), 0.0);
    }
}
