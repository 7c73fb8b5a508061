//! The linear system of the colorization fill, built exactly as the toolbox's
//! `fill_depth_colorization.m` builds it (see `shared/golden/README.md`, "inpaint").
//!
//! The matrix is stored as a 9-point stencil: for pixel `p`, `coef[9p + k]` for
//! `k in 0..8` is the entry `A[p, neighbour_k(p)]` (0 where the neighbour is outside the
//! image) and `coef[9p + 8]` is the diagonal `A[p, p]`.

use rayon::prelude::*;

use super::{DepthSample, FillError, FillOptions};

/// The 8 neighbour offsets `(drow, dcol)`, in the order the toolbox's window loop visits
/// them (rows outer, columns inner, the centre skipped). `NEIGHBOURS[7 - k]` is the
/// opposite direction of `NEIGHBOURS[k]`.
pub(crate) const NEIGHBOURS: [(isize, isize); 8] = [
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, -1),
    (0, 1),
    (1, -1),
    (1, 0),
    (1, 1),
];

/// Stencil slot of the diagonal entry.
pub(crate) const DIAG: usize = 8;

/// MATLAB `rgb2gray` weights (the first row of the inverse NTSC transform, as MATLAB
/// rounds it). Not Rec.601/709.
pub const RGB2GRAY: [f64; 3] = [0.298936021293775, 0.587043074451121, 0.114020904255103];

/// The sparse system `A x = b` of the fill for one frame, in normalised depth units
/// (the solution times [`scale`](Self::scale) is the filled depth in metres).
///
/// Exposed so that callers (and tests) can inspect the exact matrix the toolbox would
/// build, e.g. to solve it with another solver or to check a residual.
#[derive(Clone, Debug)]
pub struct ColorizationSystem {
    pub(crate) width: usize,
    pub(crate) height: usize,
    /// 9 stencil entries per pixel, see the module docs.
    pub(crate) coef: Vec<f64>,
    pub(crate) rhs: Vec<f64>,
    pub(crate) known: Vec<bool>,
    /// `maxImgAbsDepth`: the largest known depth, in metres.
    pub(crate) scale: f64,
}

/// Whether the toolbox treats this depth as "no measurement". The toolbox's rule is
/// `depth == 0 | depth == 10`; non-finite values (which the toolbox would let poison the
/// whole solve) are treated as missing too.
///
/// Quirk kept (NYU toolbox `fill_depth_colorization.m`, `imgIsNoise`): exactly 10 m is
/// missing, NYU's clamp value; on KITTI (1/256 m) 2560 is a real 10 m measurement, and
/// only `keep_ten_metres` ([`super::FillOptions::keep_ten_metres`]) keeps it.
#[inline]
pub(crate) fn is_missing(d: f64, keep_ten_metres: bool) -> bool {
    d == 0.0 || (d == 10.0 && !keep_ten_metres) || !d.is_finite()
}

/// MATLAB `rgb2gray` of an interleaved 8-bit RGB pixel, on `rgb / 255` in f64.
#[inline]
pub(crate) fn gray_of(px: &[u8]) -> f64 {
    (px[0] as f64 / 255.0) * RGB2GRAY[0]
        + (px[1] as f64 / 255.0) * RGB2GRAY[1]
        + (px[2] as f64 / 255.0) * RGB2GRAY[2]
}

/// The toolbox's affinity weights of one pixel: `g[..n]` are the neighbour grays (in
/// window order), `gc` the centre gray. Writes the normalised weights into `w[..n]`.
///
/// `c_var` is the population variance of the neighbours *and* the centre (MATLAB
/// `mean((gvals(1:nWin+1) - mean(gvals(1:nWin+1))).^2)`), `csig = 0.6 c_var`, floored
/// first by `-mgv / ln 0.01` (so that the closest neighbour gets a weight of at least
/// 0.01 before normalisation) and then by `2e-6`.
pub(crate) fn window_weights(g: &[f64], gc: f64, w: &mut [f64]) {
    let n = g.len();
    if n == 0 {
        return; // 1x1 image: the toolbox's row is the diagonal alone
    }
    let cnt = (n + 1) as f64;
    let mean = (g.iter().sum::<f64>() + gc) / cnt;
    let c_var = (g.iter().map(|&v| (v - mean) * (v - mean)).sum::<f64>() + (gc - mean) * (gc - mean)) / cnt;
    let mut csig = c_var * 0.6;
    let mgv = g
        .iter()
        .map(|&v| (v - gc) * (v - gc))
        .fold(f64::INFINITY, f64::min);
    let mgv_floor = -mgv / 0.01f64.ln();
    if csig < mgv_floor {
        csig = mgv_floor;
    }
    if csig < 0.000002 {
        csig = 0.000002;
    }
    let mut sum = 0.0;
    for (wk, &v) in w.iter_mut().zip(g) {
        *wk = (-(v - gc) * (v - gc) / csig).exp();
        sum += *wk;
    }
    for wk in &mut w[..n] {
        *wk /= sum;
    }
}

impl ColorizationSystem {
    /// Builds the toolbox's system for one frame.
    ///
    /// `rgb` is `height * width * 3` interleaved 8-bit RGB, row-major; `depth_m` is
    /// `height * width` depths in metres, row-major (0, 10 and non-finite = missing).
    pub fn new<D: DepthSample>(
        rgb: &[u8],
        depth_m: &[D],
        width: usize,
        height: usize,
        opts: &FillOptions,
    ) -> Result<Self, FillError> {
        Self::build(rgb, depth_m, width, height, opts, true)
    }

    /// [`new`](Self::new), with the per-row work on rayon (`parallel`) or on this thread.
    pub(crate) fn build<D: DepthSample>(
        rgb: &[u8],
        depth_m: &[D],
        width: usize,
        height: usize,
        opts: &FillOptions,
        parallel: bool,
    ) -> Result<Self, FillError> {
        super::check_dims(width, height)?;
        let n = width * height;
        if rgb.len() != 3 * n {
            return Err(FillError::SizeMismatch {
                what: "rgb",
                expected: 3 * n,
                got: rgb.len(),
            });
        }
        if depth_m.len() != n {
            return Err(FillError::SizeMismatch {
                what: "depth",
                expected: n,
                got: depth_m.len(),
            });
        }
        if !(opts.alpha.is_finite() && opts.alpha > 0.0) {
            return Err(FillError::InvalidAlpha(opts.alpha));
        }
        let alpha = opts.alpha;

        let depth: Vec<f64> = depth_m.iter().map(|d| d.to_f64()).collect();
        let known: Vec<bool> = depth
            .iter()
            .map(|&d| !is_missing(d, opts.keep_ten_metres))
            .collect();
        let scale = depth
            .iter()
            .zip(&known)
            .filter(|(_, &k)| k)
            .map(|(&d, _)| d)
            .fold(f64::NEG_INFINITY, f64::max);
        if !known.iter().any(|&k| k) {
            return Err(FillError::AllMissing);
        }

        let gray: Vec<f64> = rgb.chunks_exact(3).map(gray_of).collect();
        let mut coef = vec![0.0; 9 * n];
        let row_len = 9 * width;
        if parallel {
            coef.par_chunks_mut(row_len)
                .enumerate()
                .for_each(|(r, row)| stencil_row(&gray, width, height, r, row));
        } else {
            coef.chunks_mut(row_len)
                .enumerate()
                .for_each(|(r, row)| stencil_row(&gray, width, height, r, row));
        }
        let mut rhs = vec![0.0; n];
        for p in 0..n {
            if known[p] {
                coef[9 * p + DIAG] += alpha;
                // imgDepth ./ maxImgAbsDepth, then values > 1 set to 1 (only reachable
                // for missing pixels in the toolbox, whose rhs is 0 anyway).
                let mut dn = depth[p] / scale;
                if dn > 1.0 {
                    dn = 1.0;
                }
                rhs[p] = alpha * dn;
            }
        }
        Ok(Self {
            width,
            height,
            coef,
            rhs,
            known,
            scale,
        })
    }

    /// Image width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height.
    pub fn height(&self) -> usize {
        self.height
    }

    /// `maxImgAbsDepth`: the largest known depth in metres; solution * scale = metres.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Right-hand side `b` (row-major pixel order), normalised units.
    pub fn rhs(&self) -> &[f64] {
        &self.rhs
    }

    /// Which pixels are known (row-major).
    pub fn known(&self) -> &[bool] {
        &self.known
    }

    /// The matrix as `(row, col, value)` triplets, pixel index = `row * width + col`.
    pub fn triplets(&self) -> Vec<(usize, usize, f64)> {
        let mut t = Vec::with_capacity(9 * self.width * self.height);
        for p in 0..self.width * self.height {
            t.push((p, p, self.coef[9 * p + DIAG]));
            for (k, q) in self.neighbours(p) {
                t.push((p, q, self.coef[9 * p + k]));
            }
        }
        t
    }

    /// `A x` for a vector in the same (row-major) pixel order.
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.width * self.height);
        (0..x.len())
            .map(|p| {
                let mut acc = self.coef[9 * p + DIAG] * x[p];
                for (k, q) in self.neighbours(p) {
                    acc += self.coef[9 * p + k] * x[q];
                }
                acc
            })
            .collect()
    }

    /// `||A x - b||_2 / ||b||_2` for a normalised solution `x`.
    pub fn relative_residual(&self, x: &[f64]) -> f64 {
        let ax = self.apply(x);
        let num: f64 = ax.iter().zip(&self.rhs).map(|(a, b)| (a - b) * (a - b)).sum();
        let den: f64 = self.rhs.iter().map(|b| b * b).sum();
        (num / den).sqrt()
    }

    /// In-image neighbours of pixel `p` as `(stencil slot, pixel index)`.
    pub(crate) fn neighbours(&self, p: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        let (w, h) = (self.width as isize, self.height as isize);
        let (r, c) = ((p / self.width) as isize, (p % self.width) as isize);
        NEIGHBOURS.iter().enumerate().filter_map(move |(k, &(dr, dc))| {
            let (rr, cc) = (r + dr, c + dc);
            (rr >= 0 && rr < h && cc >= 0 && cc < w).then(|| (k, (rr * w + cc) as usize))
        })
    }
}

/// Stencil entries (without the `alpha` term) of image row `r`: 1 on the diagonal and
/// `-w` towards each in-image neighbour.
fn stencil_row(gray: &[f64], width: usize, height: usize, r: usize, out: &mut [f64]) {
    // This runs on rayon workers that also run faer's AVX-512 kernels; see
    // `clean_upper_state` for why the SSE-compiled libm `exp` needs this.
    super::dense::clean_upper_state();
    let mut g = [0.0f64; 8];
    let mut slot = [0usize; 8];
    let mut w = [0.0f64; 8];
    for c in 0..width {
        let mut n = 0;
        for (k, &(dr, dc)) in NEIGHBOURS.iter().enumerate() {
            let (rr, cc) = (r as isize + dr, c as isize + dc);
            if rr >= 0 && (rr as usize) < height && cc >= 0 && (cc as usize) < width {
                g[n] = gray[rr as usize * width + cc as usize];
                slot[n] = k;
                n += 1;
            }
        }
        window_weights(&g[..n], gray[r * width + c], &mut w[..n]);
        let o = &mut out[9 * c..9 * c + 9];
        for i in 0..n {
            o[slot[i]] = -w[i];
        }
        o[DIAG] = 1.0;
    }
}
