//! Stride-1 3x3 convolutions by Winograd F(2x2,3x3): the filter transform (once, at load
//! time), the blocked transform-multiply-transform-back of one image with its 16 matrix
//! products on float32 `gemm` or on AMX ([`crate::amx`]), and inputs formed as they are
//! read (an upsampled image with channels appended, [`ConvInput::Up2x`]).

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use multiversion::multiversion;
use rayon::prelude::*;

use super::super::elementwise::Epilogue;
use super::super::{avx2, avx512, chw_input, f32_slice, SharedMut};
use super::common::{
    block_rows, per_image, position_products, with_3x3_weights, with_conv_input, ConvInput, Up2x,
};

/// The Winograd F(2x2,3x3) filter transform `U = G g G^T` of (O, C, 3, 3) weights, computed
/// in f64 and rounded once to f32, laid out (16, O, C): one O x C matrix per transformed
/// position, the left operand of that position's matrix product. Done once, at load time.
pub fn winograd_filter(w: &Tensor) -> Result<Tensor> {
    with_3x3_weights(w, "winograd_filter", |g, o, c| {
        let u = winograd_filter_of(g, o, c);
        Tensor::from_vec(u, (16, o, c), w.device())
    })
}

/// [`winograd_filter`] of the row-major (O, C, 3, 3) weights `g`.
fn winograd_filter_of(g: &[f32], o: usize, c: usize) -> Vec<f32> {
    let oc = o * c;
    let mut u = vec![0f32; 16 * oc];
    let dst = SharedMut(u.as_mut_ptr());
    // One output channel per task, the input channels as the inner loop of every step
    // (contiguous, vectorised; 8 lanes on AVX-512): the 9 taps split into 9 rows first, then
    // `t = G g` and `U = t G^T` row by row. Same f64 expressions as per-pair code, so the
    // same bits.
    g.par_chunks(9 * c).enumerate().for_each_init(
        || (vec![0f64; 9 * c], vec![0f64; 12 * c]),
        |(k, t), (oi, row)| winograd_filter_channel(row, c, k, t, dst, oc, oi),
    );
    u
}

/// [`winograd_filter`] of output channel `oi` (`row`: its C x 9 weights) into
/// `u[xi * oc + oi * c ..][..c]` for the 16 positions xi; `k` and `t` are scratch. Compiled
/// for the widest vectors the CPU has (see `elementwise::elu_slice`: the same bits on every CPU).
#[multiversion(targets("x86_64+avx512f+avx512bw", "x86_64+avx2+fma"))]
fn winograd_filter_channel(
    row: &[f32],
    c: usize,
    k: &mut [f64],
    t: &mut [f64],
    dst: SharedMut,
    oc: usize,
    oi: usize,
) {
    const G: [[f64; 3]; 4] = [
        [1.0, 0.0, 0.0],
        [0.5, 0.5, 0.5],
        [0.5, -0.5, 0.5],
        [0.0, 0.0, 1.0],
    ];
    for (tap, ks) in k.chunks_exact_mut(c).enumerate() {
        for (ci, v) in ks.iter_mut().enumerate() {
            *v = row[ci * 9 + tap] as f64;
        }
    }
    for (i, gi) in G.iter().enumerate() {
        for j in 0..3 {
            let (k0, k1, k2) = (&k[j * c..][..c], &k[(3 + j) * c..][..c], &k[(6 + j) * c..][..c]);
            for (ci, v) in t[(i * 3 + j) * c..][..c].iter_mut().enumerate() {
                *v = gi[0] * k0[ci] + gi[1] * k1[ci] + gi[2] * k2[ci];
            }
        }
    }
    for i in 0..4 {
        let (t0, t1, t2) = (
            &t[i * 3 * c..][..c],
            &t[(i * 3 + 1) * c..][..c],
            &t[(i * 3 + 2) * c..][..c],
        );
        for (j, gj) in G.iter().enumerate() {
            // SAFETY: u[(i*4+j)*oc + oi*c ..][..c] lies in the buffer (oi < o) and only this
            // output channel's task writes it.
            let out = unsafe { std::slice::from_raw_parts_mut(dst.ptr().add((i * 4 + j) * oc + oi * c), c) };
            for (ci, v) in out.iter_mut().enumerate() {
                *v = (t0[ci] * gj[0] + t1[ci] * gj[1] + t2[ci] * gj[2]) as f32;
            }
        }
    }
}

/// Stride-1 3x3 convolution of one (C, H, W) image by Winograd F(2x2,3x3): the output is
/// cut into 2x2 tiles; blocks of tile rows run in parallel, each cache-sized: transform the
/// 4x4 input patches (`B^T d B`), multiply per transformed position (16 matrix products,
/// (O x C) x (C x tiles)), transform back (`A^T M A`). 4 multiplications per output
/// instead of 9. Second operand: [`winograd_filter`]'s (16, O, C).
pub(super) struct WinogradConv<'a> {
    /// The (16, O, C) filter.
    pub(super) u: &'a [f32],
    pub(super) o: usize,
    pub(super) pad: usize,
    pub(super) epi: Option<&'a Epilogue>,
    pub(super) up: Option<Up2x<'a>>,
}

/// The same with the 16 products on AMX ([`crate::amx`]), the filter packed at load time.
struct WinogradConvAmx<'a> {
    pad: usize,
    filter: &'a WinogradAmxFilter,
    /// Bias/BatchNorm/activation applied to each output row as it is written.
    epi: Option<&'a Epilogue>,
    up: Option<Up2x<'a>>,
}

/// [`winograd_filter`]'s 16 O x C matrices, each split and packed for [`crate::amx::gemm`].
pub struct WinogradAmxFilter {
    packed: Vec<crate::amx::PackedA>,
}

impl WinogradAmxFilter {
    /// From [`winograd_filter`]'s (16, O, C) tensor. Requires [`crate::amx::available`].
    pub fn new(u: &Tensor) -> Result<Self> {
        let (sixteen, o, c) = u.dims3()?;
        if sixteen != 16 {
            candle_core::bail!("WinogradAmxFilter: expected (16, O, C), got {:?}", u.dims());
        }
        let u = u.contiguous()?;
        let (storage, layout) = u.storage_and_layout();
        let u = match &*storage {
            candle_core::Storage::Cpu(cpu) => f32_slice(cpu, layout, "winograd filter")?,
            _ => candle_core::bail!("WinogradAmxFilter: CPU filter expected"),
        };
        let packed = u
            .par_chunks(o * c)
            .map(|m| crate::amx::PackedA::new(m, o, c, c))
            .collect();
        Ok(Self { packed })
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.packed[0].rows()
    }

    /// The 16 packed matrices.
    pub fn parts(&self) -> &[crate::amx::PackedA] {
        &self.packed
    }

    /// A filter from 16 packed O x C matrices ([`Self::parts`]); None if they are not 16
    /// of the same size.
    pub fn from_parts(packed: Vec<crate::amx::PackedA>) -> Option<Self> {
        let same = |p: &crate::amx::PackedA| (p.rows(), p.cols()) == (packed[0].rows(), packed[0].cols());
        (packed.len() == 16 && packed.iter().all(same)).then_some(Self { packed })
    }

    /// Heap bytes held.
    pub fn bytes(&self) -> usize {
        self.packed.iter().map(|p| p.bytes()).sum()
    }
}

/// Where a Winograd convolution's 16 matrix products run.
#[derive(Clone, Copy)]
enum Products<'a> {
    /// `gemm` on the (16, O, C) float32 filter.
    F32(&'a [f32]),
    /// AMX, bf16x3.
    Amx(&'a WinogradAmxFilter),
}

impl CustomOp1 for WinogradConv<'_> {
    fn name(&self) -> &'static str {
        "p3d-winograd-f2x2-3x3"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = chw_input(s1, l1, "winograd conv")?;
        with_conv_input(x, (c, h, w), self.up, |x, c, h, w| {
            let o = self.o;
            if self.u.len() != 16 * o * c {
                candle_core::bail!(
                    "winograd conv: a filter of {} values for {o} outputs and {c} channels",
                    self.u.len()
                );
            }
            winograd_forward(x, c, h, w, self.pad, o, Products::F32(self.u), self.epi)
        })
    }
}

impl CustomOp1 for WinogradConvAmx<'_> {
    fn name(&self) -> &'static str {
        "p3d-winograd-f2x2-3x3-amx"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = chw_input(s1, l1, "winograd conv")?;
        with_conv_input(x, (c, h, w), self.up, |x, c, h, w| {
            if self.filter.packed.len() != 16 || self.filter.packed[0].cols() != c {
                candle_core::bail!(
                    "winograd conv: AMX filter for {} channels, input has {c}",
                    self.filter.packed[0].cols()
                );
            }
            let o = self.filter.out_channels();
            winograd_forward(x, c, h, w, self.pad, o, Products::Amx(self.filter), self.epi)
        })
    }
}

/// Per-thread buffers of a Winograd convolution, reused from block to block.
#[derive(Default)]
struct WinogradScratch {
    /// Transformed input V, (16, C, tiles) (float32 products).
    v: Vec<f32>,
    /// Products M, (16, O, tiles).
    m: Vec<f32>,
    /// Input rows and their column transform; output rows.
    rows: Vec<f32>,
    /// AMX: one transformed row of B^T d, even and odd columns, (C, tile rows, tw + 1) each.
    q_even: Vec<f32>,
    q_odd: Vec<f32>,
    /// AMX: the column transform of one tile row's 4 input rows.
    col: Vec<f32>,
    /// AMX: V for two channels, one position at a time.
    pair: Vec<f32>,
    /// AMX: the packed right operand of one product.
    packed: crate::amx::PackedB,
    /// [`ConvInput::Up2x`]: one channel's rows of the block, and the input rows they
    /// interpolate (along x).
    up: Vec<f32>,
    up_x: Vec<f32>,
}

/// The geometry of one Winograd convolution and one block of its tile rows.
#[derive(Clone, Copy)]
struct WinogradBlock {
    c: usize,
    h: usize,
    w: usize,
    pad: usize,
    o: usize,
    oh: usize,
    ow: usize,
    tw: usize,
    ty0: usize,
    ty1: usize,
}

impl WinogradBlock {
    fn tiles(&self) -> usize {
        (self.ty1 - self.ty0) * self.tw
    }

    /// The image rows this block reads: `2*ty + r - pad` for r = 0..4, ty in ty0..ty1,
    /// clamped to the image.
    fn input_rows(&self) -> (usize, usize) {
        let y0 = (2 * self.ty0).saturating_sub(self.pad);
        let y1 = (2 * self.ty1 + 2).saturating_sub(self.pad).min(self.h);
        (y0, y1.max(y0))
    }

    /// Input rows `2*ty + r - pad`, r = 0..4, of one channel (`src`, its first row being
    /// image row `first`), zero-padded to `wp = 2*tw + 2` columns (`d[r][j]` = input
    /// column `j - pad`), into `d` (4 x wp).
    fn load_rows(&self, src: &[f32], first: usize, ty: usize, d: &mut [f32]) {
        let (h, w, p) = (self.h, self.w, self.pad);
        let wp = 2 * self.tw + 2;
        for r in 0..4 {
            let dr = &mut d[r * wp..(r + 1) * wp];
            let iy = (2 * ty + r) as isize - p as isize;
            if iy < 0 || iy >= h as isize {
                dr.fill(0.0);
                continue;
            }
            let iy = iy as usize - first;
            let sr = &src[iy * w..(iy + 1) * w];
            let n = w.min(wp - p);
            dr[..p].fill(0.0);
            dr[p..p + n].copy_from_slice(&sr[..n]);
            dr[p + n..].fill(0.0);
        }
    }
}

/// Row `r` of the column transform `B^T d` over the 4 loaded rows:
/// `d0 - d2`, `d1 + d2`, `d2 - d1`, `d1 - d3`.
#[inline(always)]
fn column_transform(r: usize, d: &[f32], wp: usize, j: usize) -> f32 {
    let (d0, d1, d2, d3) = (d[j], d[wp + j], d[2 * wp + j], d[3 * wp + j]);
    match r {
        0 => d0 - d2,
        1 => d1 + d2,
        2 => d2 - d1,
        _ => d1 - d3,
    }
}

/// The float32 path's input transform, V[xi][ci][t] = (B^T d B)[xi], a tile row at a time:
/// the column transform over 4 zero-padded input rows, then the row transform over the
/// tiles, each a loop over contiguous memory.
#[inline(always)]
fn input_transform(x: ConvInput, g: &WinogradBlock, v: &mut [f32], s: &mut WinogradScratch) {
    let (c, tw) = (g.c, g.tw);
    let nt = g.tiles();
    let wp = 2 * tw + 2;
    s.rows.resize(8 * wp, 0.0);
    let (d, q) = s.rows.split_at_mut(4 * wp);
    let cn = c * nt;
    for ci in 0..c {
        let (src, first) = x.rows(ci, (g.h, g.w), g.input_rows(), &mut s.up, &mut s.up_x);
        for ty in g.ty0..g.ty1 {
            g.load_rows(src, first, ty, d);
            for r in 0..4 {
                for j in 0..wp {
                    q[r * wp + j] = column_transform(r, d, wp, j);
                }
            }
            let t0 = ci * nt + (ty - g.ty0) * tw;
            for r in 0..4 {
                let qr = &q[r * wp..(r + 1) * wp];
                let (v0, rest) = v[(r * 4) * cn..].split_at_mut(cn);
                let (v1, rest) = rest.split_at_mut(cn);
                let (v2, v3) = rest.split_at_mut(cn);
                let (v0, v1, v2, v3) = (
                    &mut v0[t0..t0 + tw],
                    &mut v1[t0..t0 + tw],
                    &mut v2[t0..t0 + tw],
                    &mut v3[t0..t0 + tw],
                );
                for tx in 0..tw {
                    let (a, b, cc, dd) = (qr[2 * tx], qr[2 * tx + 1], qr[2 * tx + 2], qr[2 * tx + 3]);
                    v0[tx] = a - cc;
                    v1[tx] = b + cc;
                    v2[tx] = cc - b;
                    v3[tx] = b - dd;
                }
            }
        }
    }
}

/// The AMX path's input transform and products, fused so that V never leaves the cache:
/// first the column transform `B^T d` of every channel (its 4 rows, even and odd columns
/// apart), then per transformed position (r, col) V[r][col], formed two channels at a time
/// straight into the packed operand of product 4r + col, which then runs. Same
/// arithmetic as [`input_transform`], so the same V.
#[inline(always)]
fn amx_products(x: ConvInput, g: &WinogradBlock, f: &WinogradAmxFilter, s: &mut WinogradScratch) {
    let (c, o, tw) = (g.c, g.o, g.tw);
    let nt = g.tiles();
    let rows_n = g.ty1 - g.ty0;
    let (wp, half) = (2 * tw + 2, tw + 1);
    // q_even/q_odd: (4 rows r, C, tile rows, tw + 1).
    let plane = c * rows_n * half;
    s.rows.resize(4 * wp, 0.0);
    s.q_even.resize(4 * plane, 0.0);
    s.q_odd.resize(4 * plane, 0.0);
    s.pair.resize(2 * nt, 0.0);
    s.col.resize(4 * g.w, 0.0);
    s.packed.reshape(c, nt);
    // Straight from the input rows (no padded copies): a row outside the image reads as
    // zeros, and so do the columns outside it.
    let (h, w, p) = (g.h, g.w, g.pad);
    s.rows.clear();
    s.rows.resize(w, 0.0);
    let zeros = &s.rows[..];
    for ci in 0..c {
        let (src, first) = x.rows(ci, (h, w), g.input_rows(), &mut s.up, &mut s.up_x);
        for ty in g.ty0..g.ty1 {
            let row = |r: usize| {
                let iy = (2 * ty + r) as isize - p as isize;
                if iy < 0 || iy >= h as isize {
                    zeros
                } else {
                    let iy = iy as usize - first;
                    &src[iy * w..(iy + 1) * w]
                }
            };
            let (d0, d1, d2, d3) = (row(0), row(1), row(2), row(3));
            let at = (ci * rows_n + ty - g.ty0) * half;
            // The column transform over the input columns (contiguous, so vectorised) ...
            let (t0, t) = s.col.split_at_mut(w);
            let (t1, t) = t.split_at_mut(w);
            let (t2, t3) = t.split_at_mut(w);
            for k in 0..w {
                t0[k] = d0[k] - d2[k];
                t1[k] = d1[k] + d2[k];
                t2[k] = d2[k] - d1[k];
                t3[k] = d1[k] - d3[k];
            }
            // ... then dealt into the even and odd padded columns.
            for (r, tr) in s.col.chunks_exact(w).enumerate() {
                let e = &mut s.q_even[r * plane + at..][..half];
                let od = &mut s.q_odd[r * plane + at..][..half];
                split_padded_columns(tr, p, e, od);
            }
        }
    }
    for xi in 0..16 {
        let (r, col) = (xi / 4, xi % 4);
        for pair in 0..s.packed.pairs() {
            for k in 0..2 {
                let ci = 2 * pair + k;
                if ci >= c {
                    continue;
                }
                let dst = &mut s.pair[k * nt..(k + 1) * nt];
                for row in 0..rows_n {
                    let at = r * plane + (ci * rows_n + row) * half;
                    let (e, od) = (&s.q_even[at..at + half], &s.q_odd[at..at + half]);
                    let d = &mut dst[row * tw..(row + 1) * tw];
                    // Row transform, column `col`: q[2t] - q[2t+2], q[2t+1] + q[2t+2],
                    // q[2t+2] - q[2t+1], q[2t+1] - q[2t+3].
                    let (e0, e1, o0, o1) = (&e[..tw], &e[1..], &od[..tw], &od[1..]);
                    match col {
                        0 => d
                            .iter_mut()
                            .zip(e0.iter().zip(e1))
                            .for_each(|(d, (a, b))| *d = a - b),
                        1 => d
                            .iter_mut()
                            .zip(o0.iter().zip(e1))
                            .for_each(|(d, (a, b))| *d = a + b),
                        2 => d
                            .iter_mut()
                            .zip(e1.iter().zip(o0))
                            .for_each(|(d, (a, b))| *d = a - b),
                        _ => d
                            .iter_mut()
                            .zip(o0.iter().zip(o1))
                            .for_each(|(d, (a, b))| *d = a - b),
                    }
                }
            }
            let row = |k: usize| (2 * pair + k < c).then(|| s.pair[k * nt..].as_ptr());
            // SAFETY: each row holds nt floats; AMX is available (the packed filter exists
            // only then).
            unsafe { s.packed.set_pair(pair, row(0), row(1)) };
        }
        // SAFETY: writes m[xi*o*nt ..][.. o*nt] (o rows, stride nt), inside the buffer.
        unsafe { crate::amx::gemm(&f.packed[xi], &s.packed, s.m[xi * o * nt..].as_mut_ptr(), nt) };
    }
}

/// `out[2i] = a[i]`, `out[2i + 1] = b[i]` (`a` and `b` of the same length, `out` twice
/// that). Compilers leave this loop scalar; on AVX-512, 16 pairs per two permutes, on AVX2 8
/// pairs per two unpacks and two lane permutes.
#[inline(always)]
fn interleave(a: &[f32], b: &[f32], out: &mut [f32]) {
    assert!(b.len() == a.len() && out.len() == 2 * a.len());
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if avx512() {
        #[target_feature(enable = "avx512f")]
        fn wide(a: &[f32], b: &[f32], out: &mut [f32]) -> usize {
            use std::arch::x86_64::*;
            let lo = _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
            let hi = _mm512_set_epi32(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8);
            let n = a.len() / 16 * 16;
            for i in (0..n).step_by(16) {
                // SAFETY: i + 16 <= n <= a.len() = b.len(); 2i + 32 <= out.len().
                unsafe {
                    let (va, vb) = (
                        _mm512_loadu_ps(a.as_ptr().add(i)),
                        _mm512_loadu_ps(b.as_ptr().add(i)),
                    );
                    _mm512_storeu_ps(out.as_mut_ptr().add(2 * i), _mm512_permutex2var_ps(va, lo, vb));
                    _mm512_storeu_ps(
                        out.as_mut_ptr().add(2 * i + 16),
                        _mm512_permutex2var_ps(va, hi, vb),
                    );
                }
            }
            n
        }
        // SAFETY: the CPU has AVX-512F (`avx512`).
        done = unsafe { wide(a, b, out) };
    } else if avx2() {
        #[target_feature(enable = "avx2")]
        fn wide(a: &[f32], b: &[f32], out: &mut [f32]) -> usize {
            use std::arch::x86_64::*;
            let n = a.len() / 8 * 8;
            for i in (0..n).step_by(8) {
                // SAFETY: i + 8 <= n <= a.len() = b.len(); 2i + 16 <= out.len().
                unsafe {
                    let (va, vb) = (
                        _mm256_loadu_ps(a.as_ptr().add(i)),
                        _mm256_loadu_ps(b.as_ptr().add(i)),
                    );
                    // Per 128-bit lane: (a0 b0 a1 b1), (a2 b2 a3 b3); then the lanes dealt.
                    let (lo, hi) = (_mm256_unpacklo_ps(va, vb), _mm256_unpackhi_ps(va, vb));
                    _mm256_storeu_ps(out.as_mut_ptr().add(2 * i), _mm256_permute2f128_ps(lo, hi, 0x20));
                    _mm256_storeu_ps(
                        out.as_mut_ptr().add(2 * i + 8),
                        _mm256_permute2f128_ps(lo, hi, 0x31),
                    );
                }
            }
            n
        }
        // SAFETY: the CPU has AVX2 (`avx2`).
        done = unsafe { wide(a, b, out) };
    }
    for i in done..a.len() {
        out[2 * i] = a[i];
        out[2 * i + 1] = b[i];
    }
}

/// Input row `tr` zero-padded by `p` columns on the left, its even columns into `e` and
/// its odd ones into `od` (padded column j = `tr[j - p]`; zeros outside the row).
#[inline(always)]
fn split_padded_columns(tr: &[f32], p: usize, e: &mut [f32], od: &mut [f32]) {
    if p > 1 {
        for (j, (e, od)) in e.iter_mut().zip(od.iter_mut()).enumerate() {
            let at = |k: usize| k.checked_sub(p).and_then(|k| tr.get(k)).copied().unwrap_or(0.0);
            (*e, *od) = (at(2 * j), at(2 * j + 1));
        }
        return;
    }
    // Input columns 2m and 2m + 1 are padded columns 2m + p and 2m + 1 + p: with p = 0 the
    // even and odd columns m, with p = 1 odd column m and even column m + 1.
    let (first, second) = if p == 0 { (e, od) } else { (od, e) };
    let n = tr.len() / 2;
    let pairs = tr.chunks_exact(2);
    let last = pairs.remainder().first().copied();
    for ((a, b), pair) in first[..n].iter_mut().zip(&mut second[p..p + n]).zip(pairs) {
        *a = pair[0];
        *b = pair[1];
    }
    let mut tail = n;
    if let Some(v) = last {
        first[n] = v;
        tail += 1;
    }
    first[tail..].fill(0.0);
    second[..p].fill(0.0);
    second[p + n..].fill(0.0);
}

/// The output transform, Y = A^T M A, into this block's output rows: the column transform
/// A^T over the 16 product streams, then the row transform.
#[inline(always)]
fn output_transform(
    g: &WinogradBlock,
    m: &[f32],
    rows: &mut Vec<f32>,
    epi: Option<&Epilogue>,
    dst: SharedMut,
) {
    let (o, tw, oh, ow) = (g.o, g.tw, g.oh, g.ow);
    let nt = g.tiles();
    let on = o * nt;
    rows.resize(12 * tw, 0.0);
    let (rows, line) = rows.split_at_mut(8 * tw);
    let (line, halves) = line.split_at_mut(2 * tw);
    let (even, odd) = halves.split_at_mut(tw);
    for oi in 0..o {
        for ty in g.ty0..g.ty1 {
            let t0 = oi * nt + (ty - g.ty0) * tw;
            let (a0, a1) = rows.split_at_mut(4 * tw);
            for s in 0..4 {
                let m0 = &m[s * on + t0..s * on + t0 + tw];
                let m1 = &m[(4 + s) * on + t0..(4 + s) * on + t0 + tw];
                let m2 = &m[(8 + s) * on + t0..(8 + s) * on + t0 + tw];
                let m3 = &m[(12 + s) * on + t0..(12 + s) * on + t0 + tw];
                let (r0, r1) = (&mut a0[s * tw..(s + 1) * tw], &mut a1[s * tw..(s + 1) * tw]);
                for tx in 0..tw {
                    r0[tx] = m0[tx] + m1[tx] + m2[tx];
                    r1[tx] = m1[tx] - m2[tx] - m3[tx];
                }
            }
            for (r, ar) in [&*a0, &*a1].into_iter().enumerate() {
                let y = 2 * ty + r;
                if y >= oh {
                    continue;
                }
                let (s0, s1, s2, s3) = (&ar[..tw], &ar[tw..2 * tw], &ar[2 * tw..3 * tw], &ar[3 * tw..]);
                for tx in 0..tw {
                    even[tx] = s0[tx] + s1[tx] + s2[tx];
                    odd[tx] = s1[tx] - s2[tx] - s3[tx];
                }
                interleave(even, odd, line);
                if let Some(e) = epi {
                    e.0.plane(oi, &mut line[..ow], None);
                }
                // SAFETY: row y of channel oi lies in this block's output rows
                // (2*ty0..2*ty1), which no other block writes; ow <= 2*tw.
                unsafe {
                    std::ptr::copy_nonoverlapping(line.as_ptr(), dst.ptr().add(oi * oh * ow + y * ow), ow);
                }
            }
        }
    }
}

/// The body of both Winograd ops: (C, H, W) input, O output channels.
#[allow(clippy::too_many_arguments)]
fn winograd_forward(
    x: ConvInput,
    c: usize,
    h: usize,
    w: usize,
    pad: usize,
    o: usize,
    products: Products,
    epi: Option<&Epilogue>,
) -> Result<(CpuStorage, Shape)> {
    if h + 2 * pad < 3 || w + 2 * pad < 3 {
        candle_core::bail!("winograd conv: input {h}x{w} too small");
    }
    let (oh, ow) = (h + 2 * pad - 2, w + 2 * pad - 2);
    let (th, tw) = (oh.div_ceil(2), ow.div_ceil(2));
    // Tile rows per block: transformed input and products of a block within ~8 MiB,
    // and at least two blocks per thread when the image allows it.
    let threads = rayon::current_num_threads().max(1);
    let rows_b = match products {
        Products::F32(_) => block_rows(th, tw, 16 * (c + o), threads),
        // AMX multiplies in blocks of 16 tiles by its own rule.
        Products::Amx(_) => {
            let budget = (2usize << 20) / (16 * (c + o) * tw).max(1);
            budget.clamp(1, th).min(th.div_ceil(2 * threads)).max(1)
        }
    };
    let nblocks = th.div_ceil(rows_b);
    // Every element is written below (the tiles cover the output), so the buffer is
    // not zeroed first.
    let mut out: Vec<f32> = Vec::with_capacity(o * oh * ow);
    let dst = SharedMut(out.as_mut_ptr());
    thread_local! {
        // Kept from call to call: no fresh, zeroed pages per convolution.
        static SCRATCH: std::cell::RefCell<WinogradScratch> = std::cell::RefCell::default();
    }
    (0..nblocks).into_par_iter().for_each(|b| {
        SCRATCH.with_borrow_mut(|s| {
            let ty0 = b * rows_b;
            let g = WinogradBlock {
                c,
                h,
                w,
                pad,
                o,
                oh,
                ow,
                tw,
                ty0,
                ty1: (ty0 + rows_b).min(th),
            };
            winograd_block(x, &g, products, epi, dst, s)
        })
    });
    // SAFETY: all o*oh*ow elements were written (each block writes every column of
    // its output rows, the blocks cover all rows).
    unsafe { out.set_len(o * oh * ow) };
    Ok((CpuStorage::F32(out), Shape::from((o, oh, ow))))
}

/// One block of a Winograd convolution: transform, multiply, transform back into `dst`.
/// Compiled for the widest vectors the CPU has (see `elementwise::elu_slice`: the same bits on every
/// CPU): the transforms are plain loops over contiguous rows, vectorised 16 lanes wide on
/// AVX-512 and 8 on AVX2 instead of the baseline's 4.
#[multiversion(targets("x86_64+avx512f+avx512bw", "x86_64+avx2+fma"))]
fn winograd_block(
    x: ConvInput,
    g: &WinogradBlock,
    products: Products,
    epi: Option<&Epilogue>,
    dst: SharedMut,
    s: &mut WinogradScratch,
) {
    let (c, o) = (g.c, g.o);
    let nt = g.tiles();
    s.m.resize(16 * o * nt, 0.0);
    match products {
        Products::F32(u) => {
            let mut v = std::mem::take(&mut s.v);
            v.resize(16 * c * nt, 0.0);
            input_transform(x, g, &mut v, s);
            s.v = v;
            position_products(u, &s.v, &mut s.m, o, c, nt);
        }
        Products::Amx(f) => amx_products(x, g, f, s),
    }
    output_transform(g, &s.m, &mut s.rows, epi, dst);
}

/// [`conv3x3_winograd`](super::conv3x3_winograd) with the products on AMX, and `epi` (bias, BatchNorm, activation:
/// [`Epilogue`]) applied to each output row as it is written, with the same arithmetic as
/// [`channel_affine`](crate::ops::channel_affine) after the convolution but without a second pass over the output.
pub fn conv3x3_winograd_amx(
    x: &Tensor,
    filter: &WinogradAmxFilter,
    padding: usize,
    epi: Option<&Epilogue>,
) -> Result<Tensor> {
    per_image(x, None, |x, up| {
        x.apply_op1_no_bwd(&WinogradConvAmx {
            pad: padding,
            filter,
            epi,
            up,
        })
    })
}

/// [`conv3x3_winograd_amx`] of `cat([upsample_bilinear2x(low), extra], 1)` (`extra`
/// (N, E, 2H, 2W), or none), the same values, without forming that input: each block of
/// output rows interpolates the input rows it reads.
pub fn conv3x3_winograd_amx_up2x(
    low: &Tensor,
    extra: Option<&Tensor>,
    filter: &WinogradAmxFilter,
    padding: usize,
    epi: Option<&Epilogue>,
) -> Result<Tensor> {
    per_image(low, Some(extra), |x, up| {
        x.apply_op1_no_bwd(&WinogradConvAmx {
            pad: padding,
            filter,
            epi,
            up,
        })
    })
}

#[cfg(test)]
mod tests {

    /// `interleave`'s vector paths (AVX-512 or AVX2, whichever this CPU has) pair the
    /// values as the scalar loop does, remainders included.
    #[test]
    fn interleave_pairs_every_value() {
        for n in [0, 1, 7, 8, 9, 16, 17, 33, 70] {
            let a: Vec<f32> = (0..n).map(|i| i as f32).collect();
            let b: Vec<f32> = (0..n).map(|i| -(i as f32) - 0.5).collect();
            let mut out = vec![f32::NAN; 2 * n];
            super::interleave(&a, &b, &mut out);
            let want: Vec<f32> = a.iter().zip(&b).flat_map(|(&x, &y)| [x, y]).collect();
            assert_eq!(out, want, "n = {n}");
        }
    }
}
