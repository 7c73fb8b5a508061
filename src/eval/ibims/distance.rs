//! Exact Euclidean distance transform, as `scipy.ndimage.distance_transform_edt` gives it.
//!
//! The iBims-1 DBE measures, for every pixel, the distance to the nearest edge pixel
//! (`distance_transform_edt(1 - edges)`). scipy's value is the square root of an integer
//! sum of squared pixel offsets to the nearest feature, so computing the squared distance
//! exactly in integers (Meijster, Roerdink and Hesselink's two-pass algorithm: a column
//! scan, then the lower envelope of parabolas along each row) and taking one f64 `sqrt`
//! gives scipy's numbers bit for bit.
//!
//! Quirk kept: with no feature pixel at all, scipy's feature transform never writes its
//! index array, which stays (-1, 0) from its initialisation with the first coordinate
//! marked "none"; every pixel (i, j) then gets `sqrt((i + 1)^2 + j^2)`, the distance to
//! the virtual pixel one row above the top-left corner. [`distance_to_nearest`] returns
//! the same. (The iBims-1 script never reaches this case: an empty edge map takes its
//! "no edge" branch first.)

/// scipy.ndimage.distance_transform_edt of (features == false): for every pixel the
/// Euclidean distance in pixels to the nearest `true` pixel of `features` (0 on them),
/// row-major.
///
/// When `features` has no `true` pixel, scipy (1.17, and every version with the same
/// feature transform) returns the distance to the virtual pixel (-1, 0),
/// `sqrt((i + 1)^2 + j^2)`, and so does this.
///
/// # Panics
///
/// If `features.len() != height * width`.
pub fn distance_to_nearest(features: &[bool], height: usize, width: usize) -> Vec<f64> {
    let mut out = vec![0.0; features.len()];
    transform(features, height, width, &mut out, |d2| (d2 as f64).sqrt());
    out
}

/// The exact squared distances behind [`distance_to_nearest`] (same layout and
/// no-feature rule), as integers.
pub fn squared_distance_to_nearest(features: &[bool], height: usize, width: usize) -> Vec<u64> {
    let mut out = vec![0; features.len()];
    transform(features, height, width, &mut out, |d2| d2);
    out
}

/// Writes `emit(squared distance)` for every pixel into `out`.
fn transform<T>(features: &[bool], height: usize, width: usize, out: &mut [T], emit: impl Fn(u64) -> T) {
    assert_eq!(
        features.len(),
        height * width,
        "distance transform: the mask has {} pixels, not {height} x {width}",
        features.len()
    );
    let (h, w) = (height, width);
    if !features.contains(&true) {
        // scipy's untouched feature index (-1, 0), see the module comment.
        for (p, o) in out.iter_mut().enumerate() {
            let (i, j) = ((p / w) as u64 + 1, (p % w) as u64);
            *o = emit(i * i + j * j);
        }
        return;
    }
    // Pass 1: g = distance to the nearest feature in the same column, `NONE` if the column
    // has none. Row by row in both directions, so the inner loops run along memory.
    const NONE: u32 = u32::MAX;
    let mut g = vec![NONE; h * w];
    for (gv, &f) in g[..w].iter_mut().zip(&features[..w]) {
        if f {
            *gv = 0;
        }
    }
    for i in 1..h {
        let (above, rest) = g.split_at_mut(i * w);
        let above = &above[(i - 1) * w..];
        for ((c, &a), &f) in rest[..w].iter_mut().zip(above).zip(&features[i * w..(i + 1) * w]) {
            *c = if f { 0 } else { a.saturating_add(1) };
        }
    }
    for i in (0..h.saturating_sub(1)).rev() {
        let (head, below) = g.split_at_mut((i + 1) * w);
        for (c, &b) in head[i * w..].iter_mut().zip(&below[..w]) {
            *c = (*c).min(b.saturating_add(1));
        }
    }

    // Pass 2: per row, the lower envelope of the parabolas (x - u)^2 + g(u)^2 over the
    // columns u that have a feature (at least one does, since some pixel is a feature),
    // as Felzenszwalb and Huttenlocher build it. The breakpoints are exact fractions
    // num / den, compared by cross-multiplication: no rounding decides the envelope.
    // The envelope, struct of arrays: site u, g(u)^2, g(u)^2 + u^2 (the intersection's
    // numerator term), and the breakpoint where the entry starts to be the minimum
    // (den > 0; entry 0 starts at minus infinity).
    let mut site = vec![0_i64; w];
    let mut fsite = vec![0_i64; w];
    let mut key = vec![0_i64; w];
    let mut znum = vec![0_i64; w];
    let mut zden = vec![0_i64; w];
    let mut start = vec![0_usize; w + 1];
    for i in 0..h {
        let grow = &g[i * w..(i + 1) * w];
        let mut len = 0;
        for (u, &gu) in grow.iter().enumerate() {
            if gu == NONE {
                continue;
            }
            let (u, fu) = (u as i64, gu as i64 * gu as i64);
            let ku = fu + u * u;
            // Drop the tops of the envelope that u beats from where they start.
            while len > 0 {
                let (num, den) = (ku - key[len - 1], 2 * (u - site[len - 1]));
                if len > 1 && num * zden[len - 1] <= znum[len - 1] * den {
                    len -= 1;
                } else {
                    znum[len] = num;
                    zden[len] = den;
                    break;
                }
            }
            site[len] = u;
            fsite[len] = fu;
            key[len] = ku;
            len += 1;
        }
        // The first pixel of each entry's run: ceil(num / den), clamped to 0..=w. In
        // double, exact here: num and den are integers below 2^53, and a quotient below
        // w that is not an integer lies at least 1/den >= 1/(2w) from one, far more
        // than its rounding error.
        start[0] = 0;
        for k in 1..len {
            let q = (znum[k] as f64 / zden[k] as f64).ceil();
            start[k] = q.clamp(0.0, w as f64) as usize;
        }
        start[len] = w;
        let orow = &mut out[i * w..(i + 1) * w];
        for k in 0..len {
            let (v, fv) = (site[k], fsite[k]);
            let (from, to) = (start[k], start[k + 1].max(start[k]));
            for (x, o) in orow[from..to].iter_mut().enumerate() {
                let dx = (from + x) as i64 - v;
                *o = emit((dx * dx + fv) as u64);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition: the minimum over all feature pixels, or scipy's (-1, 0) when none.
    fn brute_force(features: &[bool], h: usize, w: usize) -> Vec<u64> {
        let pts: Vec<(i64, i64)> = (0..h * w)
            .filter(|&p| features[p])
            .map(|p| ((p / w) as i64, (p % w) as i64))
            .collect();
        let pts = if pts.is_empty() { vec![(-1, 0)] } else { pts };
        (0..h * w)
            .map(|p| {
                let (i, j) = ((p / w) as i64, (p % w) as i64);
                pts.iter()
                    .map(|&(a, b)| ((i - a) * (i - a) + (j - b) * (j - b)) as u64)
                    .min()
                    .unwrap()
            })
            .collect()
    }

    /// A small xorshift stream: the tests need varied masks, not a statistical generator.
    fn masks(seed: u64) -> impl FnMut(usize, u32) -> Vec<bool> {
        let mut s = seed;
        move |n, per_mille| {
            (0..n)
                .map(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    (s % 1000) < per_mille as u64
                })
                .collect()
        }
    }

    #[test]
    fn matches_brute_force_on_random_masks() {
        let mut next = masks(0x9E37_79B9_7F4A_7C15);
        for (h, w) in [(1, 1), (1, 9), (9, 1), (2, 3), (7, 7), (13, 31), (40, 17)] {
            for per_mille in [0, 2, 20, 150, 500, 1000] {
                for _ in 0..4 {
                    let f = next(h * w, per_mille);
                    let got = squared_distance_to_nearest(&f, h, w);
                    assert_eq!(got, brute_force(&f, h, w), "{h}x{w} at {per_mille}/1000: {f:?}");
                    let d = distance_to_nearest(&f, h, w);
                    assert!(d.iter().zip(&got).all(|(&d, &s)| d == (s as f64).sqrt()));
                }
            }
        }
    }

    #[test]
    fn full_and_empty_masks() {
        let (h, w) = (6, 8);
        assert!(distance_to_nearest(&vec![true; h * w], h, w)
            .iter()
            .all(|&d| d == 0.0));
        // scipy.ndimage.distance_transform_edt(np.ones((6, 8))): distance to (-1, 0).
        let d = distance_to_nearest(&vec![false; h * w], h, w);
        assert_eq!(d[0], 1.0);
        assert_eq!(d[1], 2f64.sqrt());
        assert_eq!(d[w], 2.0);
        assert_eq!(d[h * w - 1], ((h * h + (w - 1) * (w - 1)) as f64).sqrt());
        assert!(distance_to_nearest(&[], 0, 0).is_empty());
        assert!(distance_to_nearest(&[], 0, 5).is_empty());
    }

    #[test]
    fn symmetric_under_flips_and_transposition() {
        let mut next = masks(12345);
        let (h, w) = (23, 37);
        for per_mille in [3, 30, 300] {
            let f = next(h * w, per_mille);
            let d = squared_distance_to_nearest(&f, h, w);
            let flip_rows: Vec<bool> = (0..h * w).map(|p| f[(h - 1 - p / w) * w + p % w]).collect();
            let flip_cols: Vec<bool> = (0..h * w).map(|p| f[(p / w) * w + (w - 1 - p % w)]).collect();
            let transposed: Vec<bool> = (0..h * w).map(|p| f[(p % h) * w + p / h]).collect();
            let dr = squared_distance_to_nearest(&flip_rows, h, w);
            let dc = squared_distance_to_nearest(&flip_cols, h, w);
            let dt = squared_distance_to_nearest(&transposed, w, h);
            for (p, &dp) in d.iter().enumerate() {
                let (i, j) = (p / w, p % w);
                assert_eq!(dp, dr[(h - 1 - i) * w + j]);
                assert_eq!(dp, dc[i * w + (w - 1 - j)]);
                assert_eq!(dp, dt[j * h + i]);
            }
        }
    }

    #[test]
    fn a_single_pixel_gives_exact_radii() {
        let (h, w) = (21, 21);
        let mut f = vec![false; h * w];
        f[10 * w + 10] = true;
        let d = distance_to_nearest(&f, h, w);
        assert_eq!(d[10 * w + 10], 0.0);
        assert_eq!(d[10 * w + 13], 3.0);
        assert_eq!(d[14 * w + 13], 5.0);
        assert_eq!(d[0], 200f64.sqrt());
    }
}
