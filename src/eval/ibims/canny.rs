//! scikit-image's Canny edge detector, bit for bit, as the iBims-1 script calls it.
//!
//! [`canny`] reproduces `skimage.feature.canny(image, sigma, low_threshold, high_threshold)`
//! (scikit-image 0.20 to 0.26, the same code throughout) with `mode='constant'`, `cval=0`
//! and no mask, for a float32 image, with scipy.ndimage's arithmetic underneath:
//!
//! 1. Smoothing with bleed-over correction: `S = G(x) / (G(1) + eps32)`, where `G` is
//!    `scipy.ndimage.gaussian_filter` (radius `int(4 sigma + 0.5)`, zero padding, axis 0
//!    then axis 1, each 1-D pass accumulated in double in scipy's symmetric-kernel order
//!    and stored as float32) and `G(1)` the same filter of an all-ones image.
//! 2. `scipy.ndimage.sobel` along both axes (mirror-half-sample borders, each 1-D pass in
//!    double, stored as float32) and the float32 magnitude `sqrt(i*i + j*j)`.
//! 3. scikit-image's bilinear non-maximum suppression (its four cases, float32 weights, the
//!    interpolation in mixed float/double as its C code does it) on the pixels off the
//!    1-pixel image border whose magnitude is `>= low`.
//! 4. Hysteresis: an 8-connected component of the surviving pixels is kept when one of its
//!    pixels has magnitude `>= high`.
//!
//! [`ibims_edges`] adds the iBims-1 v0.9 script's normalisation in front (its DBE input).
//!
//! Quirks kept on purpose, because the reference scores depend on them:
//! - NaN propagates: a NaN pixel makes the smoothed image NaN within the Gaussian's radius
//!   (6 px for sigma sqrt 2) and the gradient within one more pixel, and a NaN magnitude
//!   fails every comparison, so no edge is found within ~7 px of a hole. An all-NaN image
//!   (a constant prediction after normalisation) has no edge at all.
//! - The thresholds are absolute on the gradient of the min-max normalised prediction, so
//!   a step is only seeded when it is about 10 % of the whole prediction's range (5 % to
//!   continue an edge), however sharp it is.
//!
//! Which arithmetic details matter (ties in the non-maximum suppression): computing the
//! Gaussian in float64 instead of storing each pass as float32 changes maps; the order of
//! the double accumulation is scipy's (`in[0] w[0]`, then the outermost pair first).

/// scipy's `truncate` default in `gaussian_filter`.
const TRUNCATE: f64 = 4.0;

/// The iBims-1 script's Canny parameters (v0.9: `sigma=np.sqrt(2)`, 0.1, 0.2).
const IBIMS_SIGMA: f64 = std::f64::consts::SQRT_2;
const IBIMS_LOW: f32 = 0.1;
const IBIMS_HIGH: f32 = 0.2;

/// skimage.feature.canny(image, sigma, low, high) with mode='constant', cval=0, no mask,
/// for a float32 row-major image; NaN allowed (propagates as skimage's does).
///
/// Returns the edge map, row-major, `true` = edge. The 1-pixel image border is never an
/// edge, so an image with fewer than 3 rows or columns has none.
///
/// # Panics
///
/// If `image.len() != height * width`, `sigma` is negative or NaN, or `high < low`
/// (scikit-image raises a `ValueError` for the last two).
pub fn canny(image: &[f32], height: usize, width: usize, sigma: f64, low: f32, high: f32) -> Vec<bool> {
    assert_eq!(
        image.len(),
        height * width,
        "canny: the image has {} pixels, not {height} x {width}",
        image.len()
    );
    assert!(sigma >= 0.0, "canny: sigma must be non-negative, got {sigma}");
    assert!(
        !(high < low),
        "canny: low threshold {low} above the high threshold {high}"
    );
    let n = height * width;
    if height < 3 || width < 3 {
        return vec![false; n];
    }
    let weights = gaussian_half_kernel(sigma);
    let smoothed = smooth_with_bleed_over(image, height, width, &weights);
    let (isobel, jsobel, magnitude) = sobel_gradients(&smoothed, height, width);
    drop(smoothed);
    // The Cython NMS takes the low threshold as a C float and nudges an exact 0 up, so
    // that a zero magnitude is never an edge.
    let low = if low == 0.0 { 1e-14_f32 } else { low };
    let mut state = non_maximum_suppression(&isobel, &jsobel, &magnitude, height, width, low, high);
    hysteresis(&mut state, width);
    state.into_iter().map(|s| s == EDGE).collect()
}

/// The iBims-1 script's DBE input: prediction -> float32, 0 (and NaN) -> NaN, minus the
/// nanmin, divided by the nanmax (all float32), then canny(sigma=sqrt(2) as np.sqrt(2),
/// 0.1, 0.2). Takes the prediction already as f32 (a float64 prediction is rounded by the
/// caller).
///
/// The script turns NaN into 0 when it loads the prediction and 0 back into NaN here, so
/// both are "no prediction". A constant prediction normalises to 0/0 = NaN everywhere and
/// an all-missing one stays NaN: either has no edge.
pub fn ibims_edges(pred: &[f32], height: usize, width: usize) -> Vec<bool> {
    // np.nanmin / np.nanmax: `f32::min` and `max` return the other operand when one is
    // NaN, so starting from NaN they give NaN only when every value is NaN (then
    // everything stays NaN). No zero is left to make the sign of 0 matter for the min,
    // and x - min is never -0 for the max.
    let mut min = f32::NAN;
    let mut x: Vec<f32> = pred
        .iter()
        .map(|&v| {
            let v = if v == 0.0 { f32::NAN } else { v };
            min = min.min(v);
            v
        })
        .collect();
    let mut max = f32::NAN;
    for v in &mut x {
        *v -= min;
        max = max.max(*v);
    }
    for v in &mut x {
        *v /= max;
    }
    canny(&x, height, width, IBIMS_SIGMA, IBIMS_LOW, IBIMS_HIGH)
}

/// scipy's `_gaussian_kernel1d(sigma, 0, radius)`, from the centre out: `w[k]` is the
/// weight at offset `±k`. In float64 as numpy computes it: `exp(-0.5 / (sigma*sigma) * x^2)`
/// over x = -r..r, divided by its numpy (pairwise) sum.
fn gaussian_half_kernel(sigma: f64) -> Vec<f64> {
    // gaussian_filter skips an axis whose sigma is <= 1e-15: the identity, which a
    // one-tap kernel of weight 1 reproduces exactly.
    if sigma <= 1e-15 {
        return vec![1.0];
    }
    let radius = (TRUNCATE * sigma + 0.5) as i64;
    let sigma2 = sigma * sigma;
    let factor = -0.5 / sigma2;
    let phi: Vec<f64> = (-radius..=radius)
        .map(|x| (factor * (x * x) as f64).exp())
        .collect();
    let sum = numpy_pairwise_sum(&phi);
    phi[radius as usize..].iter().map(|p| p / sum).collect()
}

/// numpy's float64 `add.reduce` of a contiguous array (pairwise_sum in loops_utils):
/// sequential under 8 values, 8 interleaved accumulators in blocks up to 128, halves split
/// at a multiple of 8 above.
fn numpy_pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        // The reduction starts from the identity 0 (-0.0 + 0.0 is +0.0, as in numpy).
        let mut res = 0.0;
        for &v in a {
            res += v;
        }
        res
    } else if n <= 128 {
        let mut r = [0.0_f64; 8];
        r.copy_from_slice(&a[..8]);
        let full = n - n % 8;
        let mut i = 8;
        while i < full {
            for (k, acc) in r.iter_mut().enumerate() {
                *acc += a[i + k];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &v in &a[full..] {
            res += v;
        }
        res
    } else {
        let half = (n / 2) - (n / 2) % 8;
        numpy_pairwise_sum(&a[..half]) + numpy_pairwise_sum(&a[half..])
    }
}

/// `S = G(x) / (G(1) + eps32)`, row by row: the axis-0 pass of row i, stored as float32,
/// goes straight into the axis-1 pass, so no intermediate image is kept.
fn smooth_with_bleed_over(x: &[f32], h: usize, w: usize, weights: &[f64]) -> Vec<f32> {
    let r = weights.len() - 1;
    // The input rows i-r..=i+r converted to double once each, in a ring indexed by row
    // modulo 2r+1; rows outside the image are zeros (mode 'constant', cval 0).
    let span = 2 * r + 1;
    let mut ring = vec![0.0_f64; span * w];
    let load = |ring: &mut [f64], k: isize| {
        let slot = k.rem_euclid(span as isize) as usize;
        let dst = &mut ring[slot * w..(slot + 1) * w];
        if k >= 0 && (k as usize) < h {
            let k = k as usize;
            for (d, &v) in dst.iter_mut().zip(&x[k * w..(k + 1) * w]) {
                *d = v as f64;
            }
        } else {
            dst.fill(0.0);
        }
    };
    for k in -(r as isize)..=(r as isize) {
        load(&mut ring, k);
    }
    // The axis-0 accumulator, the zero-padded double line of the axis-1 pass and its
    // accumulator.
    let mut acc0 = vec![0.0_f64; w];
    let mut line = vec![0.0_f64; w + 2 * r];
    let mut acc1 = vec![0.0_f64; w];
    let mut out = vec![0.0_f32; h * w];
    // G(1) depends on the row only through its axis-0 value (one of at most 2r + 1
    // distinct ones), so its row is recomputed only when that value changes.
    let mut bleed_key: Option<u32> = None;
    let mut bleed = vec![0.0_f32; w];
    for i in 0..h {
        if i > 0 {
            // Row i+r enters the ring in the slot row i-r-1 leaves.
            load(&mut ring, (i + r) as isize);
        }
        let slot = |k: isize| {
            let s = k.rem_euclid(span as isize) as usize;
            &ring[s * w..(s + 1) * w]
        };
        for (a, &c) in acc0.iter_mut().zip(slot(i as isize)) {
            *a = c * weights[0];
        }
        for k in (1..=r).rev() {
            let (up, down, wk) = (slot(i as isize - k as isize), slot((i + k) as isize), weights[k]);
            for ((a, &u), &d) in acc0.iter_mut().zip(up).zip(down) {
                *a += (u + d) * wk;
            }
        }
        for (l, &a) in line[r..r + w].iter_mut().zip(&acc0) {
            *l = (a as f32) as f64;
        }
        let out_row = &mut out[i * w..(i + 1) * w];
        correlate_symmetric_line(&line, weights, &mut acc1, out_row);

        let ones_axis0 = ones_axis0(i, h, weights);
        if bleed_key != Some(ones_axis0.to_bits()) {
            bleed_key = Some(ones_axis0.to_bits());
            let mut ones_line = vec![0.0_f64; w + 2 * r];
            ones_line[r..r + w].fill(ones_axis0 as f64);
            correlate_symmetric_line(&ones_line, weights, &mut acc1, &mut bleed);
            for b in &mut bleed {
                *b += f32::EPSILON;
            }
        }
        for (o, &b) in out_row.iter_mut().zip(&bleed) {
            *o /= b;
        }
    }
    out
}

/// The axis-0 Gaussian of an all-ones image at row i (zero padding), as float32.
fn ones_axis0(i: usize, h: usize, weights: &[f64]) -> f32 {
    let inside = |k: isize| if k >= 0 && (k as usize) < h { 1.0_f64 } else { 0.0 };
    let mut acc = weights[0];
    for k in (1..weights.len()).rev() {
        acc += (inside(i as isize - k as isize) + inside(i as isize + k as isize)) * weights[k];
    }
    acc as f32
}

/// NI_Correlate1D for a symmetric odd kernel on one padded double line:
/// `out[l] = in[l] w[0] + sum over k = r..1 of (in[l-k] + in[l+k]) w[k]`, stored as float32.
/// `line` holds the row with `r` padding values on each side; `acc` is scratch of the
/// row's width. Accumulating tap by tap over the whole line keeps scipy's per-output
/// order and lets the compiler vectorise across outputs.
fn correlate_symmetric_line(line: &[f64], weights: &[f64], acc: &mut [f64], out: &mut [f32]) {
    let r = weights.len() - 1;
    let w = out.len();
    for (a, &c) in acc.iter_mut().zip(&line[r..r + w]) {
        *a = c * weights[0];
    }
    for k in (1..=r).rev() {
        let wk = weights[k];
        for ((a, &p), &q) in acc
            .iter_mut()
            .zip(&line[r - k..r - k + w])
            .zip(&line[r + k..r + k + w])
        {
            *a += (p + q) * wk;
        }
    }
    for (o, &a) in out.iter_mut().zip(&*acc) {
        *o = a as f32;
    }
}

/// `[-1, 0, 1]` in NI_Correlate1D's antisymmetric form: `in[0]*0 + (in[-1] - in[+1]) * -1`
/// in double, stored as float32. The `in[0]*0` term is kept: it turns an infinite centre
/// into NaN, as scipy does. (Multiplying by -1 is an exact negation.)
#[inline(always)]
fn diff(prev: f32, centre: f32, next: f32) -> f32 {
    (centre as f64 * 0.0 + -(prev as f64 - next as f64)) as f32
}

/// `[1, 2, 1]`: `in[0]*2 + (in[-1] + in[+1])`, in double, stored as float32.
#[inline(always)]
fn smooth121(prev: f32, centre: f32, next: f32) -> f32 {
    (centre as f64 * 2.0 + (prev as f64 + next as f64) * 1.0) as f32
}

/// `op` along one row (length >= 2) with scipy's `reflect` (mirror half-sample) borders,
/// d c b a | a b c d: the neighbour outside each end is the end pixel itself.
#[inline(always)]
fn along_row(src: &[f32], dst: &mut [f32], op: impl Fn(f32, f32, f32) -> f32) {
    let w = src.len();
    dst[0] = op(src[0], src[0], src[1]);
    for (((d, &p), &c), &n) in dst[1..w - 1]
        .iter_mut()
        .zip(&src[..w - 2])
        .zip(&src[1..w - 1])
        .zip(&src[2..])
    {
        *d = op(p, c, n);
    }
    dst[w - 1] = op(src[w - 2], src[w - 1], src[w - 1]);
}

/// `op` across three rows, element by element.
#[inline(always)]
fn across_rows(up: &[f32], centre: &[f32], down: &[f32], dst: &mut [f32], op: impl Fn(f32, f32, f32) -> f32) {
    for (((d, &p), &c), &n) in dst.iter_mut().zip(up).zip(centre).zip(down) {
        *d = op(p, c, n);
    }
}

/// `isobel = sobel(S, axis=0)`, `jsobel = sobel(S, axis=1)` (each: the `[-1, 0, 1]` pass
/// along its axis, then `[1, 2, 1]` along the other, mirror borders) and the float32
/// magnitude `sqrt(isobel*isobel + jsobel*jsobel)`, row by row with a ring of three
/// axis-1 difference rows.
fn sobel_gradients(s: &[f32], h: usize, w: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut isobel = vec![0.0_f32; h * w];
    let mut jsobel = vec![0.0_f32; h * w];
    let mut magnitude = vec![0.0_f32; h * w];
    let row = |k: usize| &s[k * w..(k + 1) * w];
    // The mirrored row index: row -1 is row 0, row h is row h-1.
    let mirror = |k: isize| k.clamp(0, h as isize - 1) as usize;
    // dx[t] holds the axis-1 difference of row mirror(i - 1 + t).
    let mut dx = [vec![0.0_f32; w], vec![0.0_f32; w], vec![0.0_f32; w]];
    along_row(row(mirror(-1)), &mut dx[0], diff);
    along_row(row(0), &mut dx[1], diff);
    along_row(row(mirror(1)), &mut dx[2], diff);
    let mut dy = vec![0.0_f32; w];
    for i in 0..h {
        if i > 0 {
            dx.rotate_left(1);
            along_row(row(mirror(i as isize + 1)), &mut dx[2], diff);
        }
        let (up, centre, down) = (row(mirror(i as isize - 1)), row(i), row(mirror(i as isize + 1)));
        across_rows(up, centre, down, &mut dy, diff);
        let (irow, jrow) = (&mut isobel[i * w..(i + 1) * w], &mut jsobel[i * w..(i + 1) * w]);
        along_row(&dy, irow, smooth121);
        across_rows(&dx[0], &dx[1], &dx[2], jrow, smooth121);
        // numpy: magnitude = isobel*isobel; magnitude += jsobel*jsobel; sqrt, in float32.
        for ((m, &iv), &jv) in magnitude[i * w..(i + 1) * w].iter_mut().zip(&*irow).zip(&*jrow) {
            *m = (iv * iv + jv * jv).sqrt();
        }
    }
    (isobel, jsobel, magnitude)
}

/// Pixel states of the suppression and hysteresis.
const NONE: u8 = 0;
/// Survived the suppression with `low <= m < high`.
const WEAK: u8 = 1;
/// Survived with `m >= high`, not yet traced.
const STRONG: u8 = 2;
/// Part of a component that holds a strong pixel.
const EDGE: u8 = 3;

/// scikit-image's `_nonmaximum_suppression_bilinear` plus the high-threshold test.
fn non_maximum_suppression(
    isobel: &[f32],
    jsobel: &[f32],
    magnitude: &[f32],
    h: usize,
    w: usize,
    low: f32,
    high: f32,
) -> Vec<u8> {
    let mut state = vec![NONE; h * w];
    let wi = w as isize;
    for x in 1..h - 1 {
        for y in 1..w - 1 {
            let p = x * w + y;
            let m = magnitude[p];
            if !(m >= low) {
                continue;
            }
            let (iv, jv) = (isobel[p], jsobel[p]);
            let (is_down, is_up, is_left, is_right) = (iv <= 0.0, iv >= 0.0, jv <= 0.0, jv >= 0.0);
            let cond1 = (is_up && is_right) || (is_down && is_left);
            let cond2 = (is_down && is_right) || (is_up && is_left);
            if !cond1 && !cond2 {
                continue;
            }
            let (ai, aj) = (iv.abs(), jv.abs());
            // (weight, first pair's near and far offsets, second pair's) in flat indices.
            let (wt, n11, n12, n21, n22) = if cond1 {
                if ai > aj {
                    (aj / ai, wi, wi + 1, -wi, -wi - 1)
                } else {
                    (ai / aj, 1, wi + 1, -1, -wi - 1)
                }
            } else if ai < aj {
                (ai / aj, 1, -wi + 1, -1, wi - 1)
            } else {
                (aj / ai, -wi, -wi + 1, wi, wi - 1)
            };
            let at = |o: isize| magnitude[(p as isize + o) as usize];
            // The C code: `n2 * w` in float, `(1.0 - w)` and the sum in double.
            let one_minus = 1.0 - wt as f64;
            let m64 = m as f64;
            if ((at(n12) * wt) as f64 + at(n11) as f64 * one_minus) <= m64
                && ((at(n22) * wt) as f64 + at(n21) as f64 * one_minus) <= m64
            {
                // NumPy 2 compares the float32 magnitudes with the threshold in float32.
                state[p] = if m >= high { STRONG } else { WEAK };
            }
        }
    }
    state
}

/// Keeps the 8-connected components of surviving pixels that hold a strong one: a flood
/// from each untraced strong pixel. Border pixels never survive, so every neighbour of a
/// surviving pixel is inside the image.
fn hysteresis(state: &mut [u8], w: usize) {
    let wi = w as isize;
    let offsets = [-wi - 1, -wi, -wi + 1, -1, 1, wi - 1, wi, wi + 1];
    let mut stack: Vec<usize> = Vec::new();
    for start in 0..state.len() {
        if state[start] != STRONG {
            continue;
        }
        state[start] = EDGE;
        stack.push(start);
        while let Some(p) = stack.pop() {
            for &o in &offsets {
                let q = (p as isize + o) as usize;
                if state[q] == WEAK || state[q] == STRONG {
                    state[q] = EDGE;
                    stack.push(q);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// numpy's kernel for sigma = np.sqrt(2) (scipy 1.17, numpy 2.4), centre out.
    const NUMPY_KERNEL_SQRT2: [u64; 7] = [
        0x3FD20DDA95816920,
        0x3FCC1F01BCB289D4,
        0x3FBA9123D97534B8,
        0x3F9E723CAAA3B258,
        0x3F7529BDBE3B0C9E,
        0x3F41D834AC82E189,
        0x3F024091EA11EBDE,
    ];

    #[test]
    fn the_kernel_is_numpys_to_the_bit() {
        assert_eq!(IBIMS_SIGMA, 2f64.sqrt());
        let k = gaussian_half_kernel(IBIMS_SIGMA);
        let bits: Vec<u64> = k.iter().map(|v| v.to_bits()).collect();
        assert_eq!(bits, NUMPY_KERNEL_SQRT2);
        assert_eq!(gaussian_half_kernel(1.0).len(), 5);
        assert_eq!(gaussian_half_kernel(0.0), vec![1.0]);
    }

    #[test]
    fn pairwise_sum_matches_the_blocked_order() {
        // Ones after 1e16 are lost one by one (ties to even) but survive in pairs; the
        // expected values are numpy 2.4's np.sum of the same arrays.
        let mut a = vec![1.0_f64; 20];
        a[0] = 1e16;
        assert_eq!(a.iter().fold(0.0, |s, v| s + v), 1e16);
        assert_eq!(numpy_pairwise_sum(&a), 1e16 + 16.0);
        let mut a = vec![1.0_f64; 300];
        a[0] = 1e16;
        a[150] = 3e16;
        assert_eq!(numpy_pairwise_sum(&a), 4e16 + 280.0);
    }

    fn step_image(h: usize, w: usize, col: usize) -> Vec<f32> {
        (0..h * w).map(|p| if p % w >= col { 1.0 } else { 0.0 }).collect()
    }

    #[test]
    fn a_vertical_step_gives_one_vertical_line() {
        let (h, w) = (32, 40);
        let e = canny(&step_image(h, w, 20), h, w, IBIMS_SIGMA, 0.1, 0.2);
        for i in 0..h {
            let cols: Vec<usize> = (0..w).filter(|&j| e[i * w + j]).collect();
            if i == 0 || i == h - 1 {
                assert!(cols.is_empty(), "row {i}: border pixels are never edges");
            } else {
                // Columns 19 and 20 have equal magnitude; the suppression keeps both or one.
                assert!(
                    !cols.is_empty() && cols.iter().all(|&j| j == 19 || j == 20),
                    "row {i}: {cols:?}"
                );
            }
        }
    }

    #[test]
    fn constant_and_all_nan_images_have_no_edge() {
        let (h, w) = (20, 25);
        assert!(!canny(&vec![0.7; h * w], h, w, IBIMS_SIGMA, 0.1, 0.2).contains(&true));
        assert!(!canny(&vec![f32::NAN; h * w], h, w, IBIMS_SIGMA, 0.1, 0.2).contains(&true));
        // A constant prediction normalises to 0/0; an all-missing one stays NaN.
        assert!(!ibims_edges(&vec![2.5; h * w], h, w).contains(&true));
        assert!(!ibims_edges(&vec![0.0; h * w], h, w).contains(&true));
    }

    #[test]
    fn the_bleed_over_division_undoes_the_zero_padding() {
        // The bleed-over division undoes the padding's darkening, so a constant image has
        // no edge (tested above); without the division its border would be one.
        let (h, w) = (20, 25);
        let s = smooth_with_bleed_over(&vec![0.7; h * w], h, w, &gaussian_half_kernel(IBIMS_SIGMA));
        assert!(s.iter().all(|&v| (v - 0.7).abs() < 1e-6), "{s:?}");
    }

    #[test]
    fn a_nan_hole_suppresses_edges_near_it() {
        let (h, w) = (40, 60);
        let mut img = step_image(h, w, 30);
        // A NaN pixel 5 columns from the step kills the edge in the rows around it.
        img[20 * w + 25] = f32::NAN;
        let e = canny(&img, h, w, IBIMS_SIGMA, 0.1, 0.2);
        for i in 14..=26 {
            assert!(
                !(0..w).any(|j| e[i * w + j]),
                "row {i} has an edge next to the hole"
            );
        }
        assert!(
            (0..w).any(|j| e[5 * w + j]),
            "far from the hole the step is found"
        );
    }

    #[test]
    fn hysteresis_keeps_weak_pixels_only_when_connected_to_a_strong_one() {
        // Two vertical ridges of magnitude 0.15 (between the thresholds 0.1 and 0.2) with a
        // horizontal gradient; the right one has a single strong pixel in its middle.
        let (h, w) = (20, 30);
        let isobel = vec![0.0_f32; h * w];
        let mut magnitude = vec![0.05_f32; h * w];
        for i in 2..18 {
            magnitude[i * w + 10] = 0.15;
            magnitude[i * w + 20] = 0.15;
        }
        magnitude[10 * w + 20] = 0.3;
        let jsobel = magnitude.clone();
        let mut state = non_maximum_suppression(&isobel, &jsobel, &magnitude, h, w, 0.1, 0.2);
        let survived = |state: &[u8], col: usize| (0..h).filter(|&i| state[i * w + col] != NONE).count();
        assert_eq!((survived(&state, 10), survived(&state, 20)), (16, 16));
        assert_eq!(state.iter().filter(|&&s| s == STRONG).count(), 1);
        hysteresis(&mut state, w);
        let edges = |col: usize| (0..h).filter(|&i| state[i * w + col] == EDGE).count();
        assert_eq!(edges(10), 0, "the isolated weak ridge is dropped");
        assert_eq!(
            edges(20),
            16,
            "the weak ridge holding a strong pixel is kept whole"
        );
        assert_eq!(state.iter().filter(|&&s| s == EDGE).count(), 16);
    }

    #[test]
    fn a_weak_step_needs_the_high_threshold_below_its_magnitude() {
        // Steps of 1.0 (peak magnitude ~2.0) at column 20 and 0.1 (~0.2) at column 60.
        let (h, w) = (40, 80);
        let img: Vec<f32> = (0..h * w)
            .map(|p| {
                let j = p % w;
                (if j >= 20 { 1.0 } else { 0.0 }) + (if j >= 60 { 0.1 } else { 0.0 })
            })
            .collect();
        let edge_rows = |e: &[bool], cols: std::ops::Range<usize>| -> usize {
            (0..h).filter(|&i| cols.clone().any(|j| e[i * w + j])).count()
        };
        let e = canny(&img, h, w, IBIMS_SIGMA, 0.15, 0.5);
        assert_eq!((edge_rows(&e, 15..25), edge_rows(&e, 55..65)), (h - 2, 0));
        let e = canny(&img, h, w, IBIMS_SIGMA, 0.05, 0.15);
        assert_eq!((edge_rows(&e, 15..25), edge_rows(&e, 55..65)), (h - 2, h - 2));
        let e = canny(&img, h, w, IBIMS_SIGMA, 2.5, 3.0);
        assert!(!e.contains(&true));
    }

    #[test]
    fn tiny_images_have_no_edge() {
        for (h, w) in [(0, 0), (1, 5), (2, 2), (5, 2)] {
            assert_eq!(canny(&vec![1.0; h * w], h, w, 1.0, 0.1, 0.2), vec![false; h * w]);
        }
    }

    #[test]
    fn thresholds_are_relative_to_the_normalised_range() {
        // The same step is an edge alone, and none when a far brighter pixel sets the range.
        let (h, w) = (30, 40);
        let mut pred: Vec<f32> = step_image(h, w, 20).iter().map(|v| 1.0 + v * 0.2).collect();
        assert!(ibims_edges(&pred, h, w).contains(&true));
        pred[0] = 100.0;
        let e = ibims_edges(&pred, h, w);
        assert!(!(2..h).any(|i| (10..30).any(|j| e[i * w + j])));
    }
}
