//! NYU Depth v2 toolbox colorization fill (`fill_depth_colorization.m`, Silberman et
//! al., ECCV 2012, after Levin et al.'s colorization), reproduced exactly and solved
//! fast.
//!
//! The toolbox fills the holes of a raw Kinect depth map by solving one sparse linear
//! system per frame: every pixel's depth is the affinity-weighted average of its 3x3
//! neighbours (affinities from the gray image), and known pixels are additionally pulled
//! towards their measurement. The algorithm, as this module implements it (the golden
//! data in `shared/golden/inpaint` follow it to 1e-12 m):
//!
//! 1. `gray = 0.298936021293775 R + 0.587043074451121 G + 0.114020904255103 B` on
//!    `rgb / 255` (MATLAB `rgb2gray`).
//! 2. A pixel is missing iff its depth is 0 or exactly 10 m (and, a deviation: NaN or
//!    infinite). Depths are divided by the largest known depth (values > 1 set to 1).
//! 3. For each pixel, with `g` = the grays of its in-image 3x3 neighbours (3, 5 or 8)
//!    plus its own: `csig = 0.6 * var(g, 1)` (population variance, centre included),
//!    floored at `-min_n (g_n - g_c)^2 / ln 0.01` and then at `2e-6`;
//!    `w_n = exp(-(g_n - g_c)^2 / csig)`, normalised to sum 1.
//! 4. Row: `1` on the diagonal, `-w_n` towards the neighbours, `+alpha` on the diagonal
//!    of known pixels; rhs `alpha * depth_normalised` at known pixels. Solved exactly,
//!    times the max depth. Known pixels are *not* pasted back (their output is close
//!    to, not equal to, the measurement), unless [`FillOptions::paste_known`] is set.
//!
//! The solve is a multifrontal LU without pivoting (the matrix is a diagonally
//! dominant M-matrix) over a geometric nested dissection of the pixel grid; the
//! ordering and all symbolic work depend only on the image size and are kept in a
//! [`FillSolver`], which batch code reuses across frames (it is `Send + Sync`; share one
//! by reference across rayon workers). One 640x480 frame takes a few tenths of a second
//! against several seconds for SciPy's `spsolve` (see `bench/bench_inpaint.sh`).
//!
//! ```no_run
//! use p3d_tools::prep::inpaint::{FillOptions, FillSolver};
//! # let (rgb, depth): (Vec<u8>, Vec<f32>) = (vec![], vec![]);
//! let solver = FillSolver::new(640, 480)?;
//! let filled_m: Vec<f64> = solver.fill(&rgb, &depth, &FillOptions::default())?;
//! # Ok::<(), p3d_tools::prep::inpaint::FillError>(())
//! ```

mod dense;
mod files;
mod multifrontal;
mod nd;
mod system;

pub use files::FileFiller;
pub use system::{ColorizationSystem, RGB2GRAY};

/// Options of the fill.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FillOptions {
    /// Weight of the data term at known pixels (the toolbox's `alpha`, default 1).
    /// Must be finite and > 0.
    pub alpha: f64,
    /// Copy the measured depth back into known pixels after the solve. **Not** what
    /// the toolbox does (its output at known pixels is the smoothed solution); off by
    /// default so that results match the toolbox and the published NYU fills.
    pub paste_known: bool,
    /// Keep depths of exactly 10 m as measurements. **Not** what the toolbox does: it
    /// treats 10 m as missing (NYU's clamp value), which on KITTI drops real 10 m
    /// measurements (2560 / 256; 17 pixels of a typical frame). Off by default, as
    /// P3Depth's completed KITTI maps were made with the toolbox's rule.
    pub keep_ten_metres: bool,
}

impl Default for FillOptions {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            paste_known: false,
            keep_ten_metres: false,
        }
    }
}

/// Pixels at exactly 10 m: what the toolbox's rule drops (unless
/// [`FillOptions::keep_ten_metres`]); `inpaint` reports the count.
pub fn ten_metre_pixels<D: DepthSample>(depth_m: &[D]) -> usize {
    depth_m.iter().filter(|d| d.to_f64() == 10.0).count()
}

/// Why a fill could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FillError {
    /// No pixel has a usable depth (all 0, 10 m or non-finite): the system is singular.
    #[error("depth map has no valid pixel (all are 0, 10 m or non-finite); nothing to fill from")]
    AllMissing,
    /// A buffer does not have the size the image dimensions imply.
    #[error("{what} buffer has {got} values, expected {expected}")]
    SizeMismatch {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// Width or height is zero, or the image is too large for the solver's indices.
    #[error("unsupported image size {width}x{height}")]
    BadSize { width: usize, height: usize },
    /// The image size does not match the solver's.
    #[error("solver was built for {solver_width}x{solver_height}, image is {width}x{height}")]
    SolverSize {
        solver_width: usize,
        solver_height: usize,
        width: usize,
        height: usize,
    },
    /// `alpha` is not finite and positive.
    #[error("alpha must be finite and > 0, got {0}")]
    InvalidAlpha(f64),
}

/// A depth sample in metres: `f32` (the project's in-memory depth type) or `f64`.
pub trait DepthSample: Copy + Send + Sync + sealed::Sealed {
    fn to_f64(self) -> f64;
}
impl DepthSample for f32 {
    #[inline]
    fn to_f64(self) -> f64 {
        self as f64
    }
}
impl DepthSample for f64 {
    #[inline]
    fn to_f64(self) -> f64 {
        self
    }
}
mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

pub(crate) fn check_dims(width: usize, height: usize) -> Result<(), FillError> {
    // Front-local indices are u32 (flattened m x (m+1) fronts, m ~ 2 * min side) and
    // pixel indices too: stay far from both limits.
    let ok = width > 0
        && height > 0
        && width
            .checked_mul(height)
            .is_some_and(|n| n < (u32::MAX / 16) as usize)
        && width.min(height) < 16_000;
    if ok {
        Ok(())
    } else {
        Err(FillError::BadSize { width, height })
    }
}

/// The reusable part of the fill for one image size: the nested-dissection ordering and
/// the multifrontal assembly tree (about 40 MB for 640x480). Build once per size, call
/// [`fill`](Self::fill) per frame; `fill` takes `&self`, so one solver can serve many
/// threads at once.
///
/// The solver also keeps the work buffers of finished fills for the next ones (the
/// factor storage, [`factor_bytes`](Self::factor_bytes) ~ 160 MB at 640x480, plus a few
/// large fronts, per fill that ran concurrently); [`release_buffers`](Self::release_buffers)
/// or dropping the solver frees them.
#[derive(Debug)]
pub struct FillSolver {
    sym: nd::Symbolic,
    pool: multifrontal::Pool,
}

impl Clone for FillSolver {
    /// Clones the analysis; the clone starts with no cached buffers.
    fn clone(&self) -> Self {
        Self {
            sym: self.sym.clone(),
            pool: Default::default(),
        }
    }
}

impl FillSolver {
    /// Symbolic analysis for `width x height` images.
    pub fn new(width: usize, height: usize) -> Result<Self, FillError> {
        check_dims(width, height)?;
        Ok(Self {
            sym: nd::Symbolic::new(width, height, nd::DEFAULT_LEAF_AREA),
            pool: Default::default(),
        })
    }

    pub fn width(&self) -> usize {
        self.sym.width
    }

    pub fn height(&self) -> usize {
        self.sym.height
    }

    /// Floating-point operations of one numeric factorisation (for benchmarks).
    pub fn factor_flops(&self) -> f64 {
        self.sym.flops
    }

    /// Bytes of the factor each `fill` call allocates while it runs (for benchmarks and
    /// for sizing batch parallelism).
    pub fn factor_bytes(&self) -> usize {
        self.sym.u_len * std::mem::size_of::<f64>()
    }

    /// Bytes held by the symbolic analysis (ordering, assembly tree and maps).
    pub fn analysis_bytes(&self) -> usize {
        self.sym.memory_bytes()
    }

    /// Bytes of work buffers the solver currently keeps for reuse.
    pub fn cached_bytes(&self) -> usize {
        self.pool.bytes()
    }

    /// Frees the work buffers kept for reuse (they are rebuilt on the next fill).
    pub fn release_buffers(&self) {
        self.pool.clear()
    }

    /// Fills one frame. `rgb`: `height * width * 3` interleaved 8-bit RGB, row-major;
    /// `depth_m`: `height * width` depths in metres (0, 10 and non-finite = missing).
    /// Returns `height * width` filled depths in metres, row-major.
    ///
    /// The fill uses the current rayon pool (independent subtrees of the elimination in
    /// parallel). f32 input is exact to its own rounding: up to ~4.8e-7 m at 8-16 m,
    /// which the fill, an averaging operator, passes on at most unchanged.
    pub fn fill<D: DepthSample>(
        &self,
        rgb: &[u8],
        depth_m: &[D],
        opts: &FillOptions,
    ) -> Result<Vec<f64>, FillError> {
        self.fill_impl(rgb, depth_m, opts, true)
    }

    /// [`fill`](Self::fill) entirely on the calling thread, with the same result. Use it
    /// when frames are already filled in parallel (batch mode, e.g. `par_iter` over
    /// files): frame-level parallelism needs no synchronisation, and each worker then
    /// holds the buffers of exactly one fill.
    pub fn fill_sequential<D: DepthSample>(
        &self,
        rgb: &[u8],
        depth_m: &[D],
        opts: &FillOptions,
    ) -> Result<Vec<f64>, FillError> {
        self.fill_impl(rgb, depth_m, opts, false)
    }

    fn fill_impl<D: DepthSample>(
        &self,
        rgb: &[u8],
        depth_m: &[D],
        opts: &FillOptions,
        parallel: bool,
    ) -> Result<Vec<f64>, FillError> {
        let sys = ColorizationSystem::build(rgb, depth_m, self.width(), self.height(), opts, parallel)?;
        let mut x = self.solve_impl(&sys, parallel)?;
        for v in &mut x {
            *v *= sys.scale;
        }
        if opts.paste_known {
            for ((v, &k), d) in x.iter_mut().zip(&sys.known).zip(depth_m) {
                if k {
                    *v = d.to_f64();
                }
            }
        }
        Ok(x)
    }

    /// Solves a prepared system, returning the solution in normalised units (multiply
    /// by [`ColorizationSystem::scale`] for metres; no paste-back).
    pub fn solve_normalised(&self, sys: &ColorizationSystem) -> Result<Vec<f64>, FillError> {
        self.solve_impl(sys, true)
    }

    fn solve_impl(&self, sys: &ColorizationSystem, parallel: bool) -> Result<Vec<f64>, FillError> {
        if (sys.width, sys.height) != (self.width(), self.height()) {
            return Err(FillError::SolverSize {
                solver_width: self.width(),
                solver_height: self.height(),
                width: sys.width,
                height: sys.height,
            });
        }
        Ok(multifrontal::solve(
            &self.sym, &self.pool, &sys.coef, &sys.rhs, parallel,
        ))
    }
}

/// One-shot fill (builds a [`FillSolver`] for this size; reuse a solver for batches).
/// See the module docs for the algorithm and [`FillSolver::fill`] for the layouts.
pub fn fill_depth_colorization<D: DepthSample>(
    rgb: &[u8],
    depth_m: &[D],
    width: usize,
    height: usize,
    opts: &FillOptions,
) -> Result<Vec<f64>, FillError> {
    FillSolver::new(width, height)?.fill(rgb, depth_m, opts)
}

#[cfg(test)]
mod tests;
