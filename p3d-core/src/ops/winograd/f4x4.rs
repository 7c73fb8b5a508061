//! Stride-1 3x3 convolutions by Winograd F(4x4,3x3) on float32 `gemm`: 2.25 multiplications
//! per output instead of F(2x2,3x3)'s 4 (36 matrix products per 4x4 output tile instead of
//! 16 per 2x2 one).
//!
//! The price is rounding: on one layer F(4x4)'s float32 error is 4-7x F(2x2)'s (its
//! transforms scale by up to 8 and cancel). So the model uses it only where the golden
//! test's float64 reference shows it costs little: the decoder's FFMs at 1/4 resolution
//! and the heads' first convolutions (14 layers, 55% of a 426x560 forward on CPUs without
//! AMX); see `model/conv.rs`, `Kernel::Winograd4`. Like the F(2x2) op it reads an upsampled
//! input as it goes ([`ConvInput::Up2x`]).
//!
//! The interpolation points are 0, 1, -1, 1/2, -2 (and infinity), not Lavin & Gray's 0,
//! +-1, +-2: their entries (1/2, 1/4, 1/8 for 2, 4, 8 in A^T) keep the transformed values
//! smaller, for 2.5-4x less rounding per layer (64 -> 40 channels: 1.6e-6 of max |ref|
//! against 6.4e-6; `shared/notes/winograd.md` measured the same in numpy). The matrices
//! follow from the points by the Toom-Cook construction; all but G's are exact in float32.
//!
//! Same structure as [`super::f2x2`]: the filter transformed once at load time, the
//! output cut into blocks of tile rows that run in parallel, each transformed, multiplied
//! and transformed back while it is cache-sized, the bias/BatchNorm/activation applied as
//! each output row is written.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use multiversion::multiversion;
use rayon::prelude::*;

use super::super::elementwise::Epilogue;
use super::super::{chw_input, SharedMut};
use super::common::{block_rows, position_products, with_3x3_weights, with_conv_input, ConvInput, Up2x};

/// Winograd F(4x4,3x3) positions per tile (6 x 6).
pub const POSITIONS: usize = 36;

/// `G` (6 x 3): the filter transform `U = G g G^T`.
const G: [[f64; 3]; 6] = [
    [1.0, 0.0, 0.0],
    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
    [-1.0 / 3.0, 1.0 / 3.0, -1.0 / 3.0],
    [-16.0 / 15.0, -8.0 / 15.0, -4.0 / 15.0],
    [1.0 / 15.0, -2.0 / 15.0, 4.0 / 15.0],
    [0.0, 0.0, 1.0],
];

/// The Winograd F(4x4,3x3) filter transform `U = G g G^T` of (O, C, 3, 3) weights,
/// computed in f64 and rounded once to f32, laid out (36, O, C) as [`winograd_filter`](super::winograd_filter)'s
/// (16, O, C). Done once, at load time.
pub fn winograd4_filter(w: &Tensor) -> Result<Tensor> {
    with_3x3_weights(w, "winograd4_filter", |g, o, c| {
        let u = winograd4_filter_of(g, o, c);
        Tensor::from_vec(u, (POSITIONS, o, c), w.device())
    })
}

/// [`winograd4_filter`] of the row-major (O, C, 3, 3) weights `g`.
fn winograd4_filter_of(g: &[f32], o: usize, c: usize) -> Vec<f32> {
    let oc = o * c;
    let mut u = vec![0f32; POSITIONS * oc];
    let dst = SharedMut(u.as_mut_ptr());
    g.par_chunks(9 * c).enumerate().for_each(|(oi, row)| {
        let mut t = [[0f64; 3]; 6];
        for ci in 0..c {
            let k = &row[ci * 9..ci * 9 + 9];
            for (i, gi) in G.iter().enumerate() {
                for (j, tij) in t[i].iter_mut().enumerate() {
                    *tij = gi[0] * k[j] as f64 + gi[1] * k[3 + j] as f64 + gi[2] * k[6 + j] as f64;
                }
            }
            for (i, ti) in t.iter().enumerate() {
                for (j, gj) in G.iter().enumerate() {
                    let v = ti[0] * gj[0] + ti[1] * gj[1] + ti[2] * gj[2];
                    // SAFETY: (i*6+j)*oc + oi*c + ci < 36*oc; only this output channel's
                    // task writes its entries.
                    unsafe { *dst.ptr().add((i * 6 + j) * oc + oi * c + ci) = v as f32 };
                }
            }
        }
    });
    u
}

/// The float32 F(4x4,3x3) op on one image: [`super::conv3x3_winograd_f32`] picks it for a
/// (36, O, C) filter.
pub(super) struct Winograd4Conv<'a> {
    /// The (36, O, C) filter.
    pub(super) u: &'a [f32],
    pub(super) o: usize,
    pub(super) pad: usize,
    pub(super) epi: Option<&'a Epilogue>,
    pub(super) up: Option<Up2x<'a>>,
}

impl CustomOp1 for Winograd4Conv<'_> {
    fn name(&self) -> &'static str {
        "p3d-winograd-f4x4-3x3"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = chw_input(s1, l1, "winograd4 conv")?;
        with_conv_input(x, (c, h, w), self.up, |x, c, h, w| self.run(x, c, h, w))
    }
}

impl Winograd4Conv<'_> {
    fn run(&self, x: ConvInput, c: usize, h: usize, w: usize) -> Result<(CpuStorage, Shape)> {
        let (o, pad) = (self.o, self.pad);
        if self.u.len() != POSITIONS * o * c {
            candle_core::bail!(
                "winograd4 conv: a filter of {} values for {o} outputs and {c} channels",
                self.u.len()
            );
        }
        if pad > 2 || h + 2 * pad < 3 || w + 2 * pad < 3 {
            candle_core::bail!("winograd4 conv: input {h}x{w} with padding {pad} not supported");
        }
        let (oh, ow) = (h + 2 * pad - 2, w + 2 * pad - 2);
        let (th, tw) = (oh.div_ceil(4), ow.div_ceil(4));
        let rows_b = block_rows(th, tw, POSITIONS * (c + o), rayon::current_num_threads().max(1));
        let g = Geometry {
            c,
            h,
            w,
            pad,
            o,
            oh,
            ow,
            tw,
        };
        // Every element is written below (the tiles cover the output).
        let mut out: Vec<f32> = Vec::with_capacity(o * oh * ow);
        let dst = SharedMut(out.as_mut_ptr());
        thread_local! {
            static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
        }
        (0..th.div_ceil(rows_b)).into_par_iter().for_each(|b| {
            SCRATCH.with_borrow_mut(|s| {
                let ty = b * rows_b..((b + 1) * rows_b).min(th);
                block(x, &g, ty, self.u, self.epi, dst, s)
            })
        });
        // SAFETY: all o*oh*ow elements were written (each block writes every column of its
        // output rows, the blocks cover all rows).
        unsafe { out.set_len(o * oh * ow) };
        Ok((CpuStorage::F32(out), Shape::from((o, oh, ow))))
    }
}

/// One convolution's geometry: (C, H, W) input, padding, O x OH x OW output, TW tiles per
/// row.
struct Geometry {
    c: usize,
    h: usize,
    w: usize,
    pad: usize,
    o: usize,
    oh: usize,
    ow: usize,
    tw: usize,
}

#[derive(Default)]
struct Scratch {
    /// Transformed input V, (36, C, tiles).
    v: Vec<f32>,
    /// Products M, (36, O, tiles).
    m: Vec<f32>,
    /// One zero-padded input row (4 (TW + 1)); six input rows by column phase (6, 4,
    /// TW + 1), then their column transform.
    padded: Vec<f32>,
    d: Vec<f32>,
    q: Vec<f32>,
    /// The output transform's rows: (4, 6, TW), then 4 phases (4, TW) and a line (4 TW).
    rows: Vec<f32>,
    /// An upsampled input's rows for the block, one channel at a time, and their
    /// horizontal pass ([`ConvInput::rows`]).
    up: Vec<f32>,
    up_x: Vec<f32>,
}

/// One block of tile rows: transform, multiply, transform back into `dst`. Compiled for
/// the widest vectors the CPU has (the same bits on every CPU: no contraction into FMAs).
#[multiversion(targets("x86_64+avx512f+avx512bw", "x86_64+avx2+fma"))]
fn block(
    x: ConvInput,
    g: &Geometry,
    ty: std::ops::Range<usize>,
    u: &[f32],
    epi: Option<&Epilogue>,
    dst: SharedMut,
    s: &mut Scratch,
) {
    let (c, o) = (g.c, g.o);
    let nt = ty.len() * g.tw;
    s.v.resize(POSITIONS * c * nt, 0.0);
    s.m.resize(POSITIONS * o * nt, 0.0);
    input_transform(&x, g, ty.clone(), s);
    position_products(u, &s.v, &mut s.m, o, c, nt);
    output_transform(g, ty, s, epi, dst);
}

/// V[i*6 + j][ci][t] = (B^T d B)[i][j] for each channel and tile of the block, a tile row
/// at a time: its 6 input rows loaded by column phase (column 4m + k of the padded row at
/// `d[r][k][m]`, so that every loop below is over contiguous memory), the column transform
/// B^T over the rows, then the row transform over each tile's 6 columns.
#[inline(always)]
fn input_transform(x: &ConvInput, g: &Geometry, ty: std::ops::Range<usize>, s: &mut Scratch) {
    let (c, h, w, pad, tw) = (g.c, g.h, g.w, g.pad, g.tw);
    let (nt, np) = (ty.len() * tw, tw + 1);
    s.d.resize(24 * np, 0.0);
    s.q.resize(24 * np, 0.0);
    s.padded.resize(4 * np, 0.0);
    let padded = &mut s.padded;
    let cn = c * nt;
    // The input rows the block reads: 4 ty + r - pad, r = 0..6, inside the image.
    let y0 = (4 * ty.start).saturating_sub(pad);
    let y1 = (4 * ty.end + 2).saturating_sub(pad).min(h).max(y0);
    for ci in 0..c {
        let (src, first) = x.rows(ci, (h, w), (y0, y1), &mut s.up, &mut s.up_x);
        for (row_in_block, t_y) in ty.clone().enumerate() {
            for r in 0..6 {
                let dr = &mut s.d[r * 4 * np..(r + 1) * 4 * np];
                let iy = (4 * t_y + r) as isize - pad as isize;
                if iy < 0 || iy >= h as isize {
                    dr.fill(0.0);
                    continue;
                }
                let iy = iy as usize - first;
                let sr = &src[iy * w..(iy + 1) * w];
                // The zero-padded row (padded column j = input column j - pad), then its
                // columns 4m + k into phase k.
                let n = w.min(4 * np - pad);
                padded[..pad].fill(0.0);
                padded[pad..pad + n].copy_from_slice(&sr[..n]);
                padded[pad + n..].fill(0.0);
                let (p0, rest) = dr.split_at_mut(np);
                let (p1, rest) = rest.split_at_mut(np);
                let (p2, p3) = rest.split_at_mut(np);
                for ((((col, a), b), c), d) in padded.chunks_exact(4).zip(p0).zip(p1).zip(p2).zip(p3) {
                    (*a, *b, *c, *d) = (col[0], col[1], col[2], col[3]);
                }
            }
            // Column transform B^T ([`transform6`]) over whole phase rows.
            let len = 4 * np;
            let (d, q) = (&s.d, &mut s.q);
            let dr = |r: usize| &d[r * len..(r + 1) * len];
            let (d0, d1, d2, d3, d4, d5) = (dr(0), dr(1), dr(2), dr(3), dr(4), dr(5));
            let (q0, rest) = q.split_at_mut(len);
            let (q1, rest) = rest.split_at_mut(len);
            let (q2, rest) = rest.split_at_mut(len);
            let (q3, rest) = rest.split_at_mut(len);
            let (q4, q5) = rest.split_at_mut(len);
            let ins = [d0, d1, d2, d3, d4, d5];
            stream::<6, 0>(ins, q0, transform6);
            stream::<6, 1>(ins, q1, transform6);
            stream::<6, 2>(ins, q2, transform6);
            stream::<6, 3>(ins, q3, transform6);
            stream::<6, 4>(ins, q4, transform6);
            stream::<6, 5>(ins, q5, transform6);
            // Row transform: tile tx's columns 4tx..4tx+6 are phases 0-3 at tx and phases
            // 0-1 at tx + 1.
            let t0 = row_in_block * tw;
            for i in 0..6 {
                let qi = &s.q[i * len..(i + 1) * len];
                // Phase k at tx (..tw) and at tx + 1 (1..).
                let ph = |k: usize, from: usize| &qi[k * np + from..k * np + from + tw];
                let (p0, p1, p2, p3, p4, p5) = (ph(0, 0), ph(1, 0), ph(2, 0), ph(3, 0), ph(0, 1), ph(1, 1));
                let vi = &mut s.v[i * 6 * cn..(i + 1) * 6 * cn];
                let (v0, rest) = vi.split_at_mut(cn);
                let (v1, rest) = rest.split_at_mut(cn);
                let (v2, rest) = rest.split_at_mut(cn);
                let (v3, rest) = rest.split_at_mut(cn);
                let (v4, v5) = rest.split_at_mut(cn);
                let at = ci * nt + t0;
                let (v0, v1, v2) = (&mut v0[at..at + tw], &mut v1[at..at + tw], &mut v2[at..at + tw]);
                let (v3, v4, v5) = (&mut v3[at..at + tw], &mut v4[at..at + tw], &mut v5[at..at + tw]);
                let ins = [p0, p1, p2, p3, p4, p5];
                stream::<6, 0>(ins, v0, transform6);
                stream::<6, 1>(ins, v1, transform6);
                stream::<6, 2>(ins, v2, transform6);
                stream::<6, 3>(ins, v3, transform6);
                stream::<6, 4>(ins, v4, transform6);
                stream::<6, 5>(ins, v5, transform6);
            }
        }
    }
}

/// `out[x] = f(ins[0][x], .., ins[5][x])[J]`: one output stream per loop, not six. A loop
/// that writes 6 streams from 6 has too many pointers for LLVM's run-time aliasing checks
/// and stays scalar; this one reads only the inputs output J uses and is vectorised.
#[inline(always)]
fn stream<const N: usize, const J: usize>(
    ins: [&[f32]; 6],
    out: &mut [f32],
    f: impl Fn([f32; 6]) -> [f32; N],
) {
    let n = out.len();
    let [i0, i1, i2, i3, i4, i5] = ins.map(|s| &s[..n]);
    for (x, o) in out.iter_mut().enumerate() {
        *o = f([i0[x], i1[x], i2[x], i3[x], i4[x], i5[x]])[J];
    }
}

/// `B^T d` for one column of 6 values: B^T = [1 -3/2 -2 3/2 1 0; 0 -1 1/2 5/2 1 0;
/// 0 1 -5/2 1/2 1 0; 0 -2 -1 2 1 0; 0 1/2 -1 -1/2 1 0; 0 1 -3/2 -2 3/2 1].
#[inline(always)]
fn transform6(d: [f32; 6]) -> [f32; 6] {
    let [d0, d1, d2, d3, d4, d5] = d;
    [
        d0 - 1.5 * d1 - 2.0 * d2 + 1.5 * d3 + d4,
        -d1 + 0.5 * d2 + 2.5 * d3 + d4,
        d1 - 2.5 * d2 + 0.5 * d3 + d4,
        -2.0 * d1 - d2 + 2.0 * d3 + d4,
        0.5 * d1 - d2 - 0.5 * d3 + d4,
        d1 - 1.5 * d2 - 2.0 * d3 + 1.5 * d4 + d5,
    ]
}

/// `A^T m` for one column of 6 values: A^T = [1 1 1 1 1 0; 0 1 -1 1/2 -2 0;
/// 0 1 1 1/4 4 0; 0 1 -1 1/8 -8 1].
#[inline(always)]
fn untransform6(m: [f32; 6]) -> [f32; 4] {
    let [m0, m1, m2, m3, m4, m5] = m;
    let (a, b) = (m1 + m2, m1 - m2);
    [
        m0 + a + m3 + m4,
        b + 0.5 * m3 - 2.0 * m4,
        a + 0.25 * m3 + 4.0 * m4,
        b + 0.125 * m3 - 8.0 * m4 + m5,
    ]
}

/// Y = A^T M A into the block's output rows: per output channel and tile row, the column
/// transform A^T over the 36 product streams, then the row transform, whose 4 outputs per
/// tile are interleaved into the output row; `epi` is applied to each row as it is written.
#[inline(always)]
fn output_transform(
    g: &Geometry,
    ty: std::ops::Range<usize>,
    s: &mut Scratch,
    epi: Option<&Epilogue>,
    dst: SharedMut,
) {
    let (o, tw, oh, ow) = (g.o, g.tw, g.oh, g.ow);
    let nt = ty.len() * tw;
    let on = o * nt;
    s.rows.resize(24 * tw + 8 * tw, 0.0);
    let (a, rest) = s.rows.split_at_mut(24 * tw);
    let (phases, line) = rest.split_at_mut(4 * tw);
    let m = &s.m;
    for oi in 0..o {
        for (row_in_block, t_y) in ty.clone().enumerate() {
            let t0 = oi * nt + row_in_block * tw;
            // a[j][k][tx] = (A^T M)[k][j] of tile tx.
            for (j, aj) in a.chunks_exact_mut(4 * tw).enumerate() {
                let col = |i: usize| &m[(i * 6 + j) * on + t0..(i * 6 + j) * on + t0 + tw];
                let (m0, m1, m2, m3, m4, m5) = (col(0), col(1), col(2), col(3), col(4), col(5));
                let (a0, rest) = aj.split_at_mut(tw);
                let (a1, rest) = rest.split_at_mut(tw);
                let (a2, a3) = rest.split_at_mut(tw);
                let ins = [m0, m1, m2, m3, m4, m5];
                stream::<4, 0>(ins, a0, untransform6);
                stream::<4, 1>(ins, a1, untransform6);
                stream::<4, 2>(ins, a2, untransform6);
                stream::<4, 3>(ins, a3, untransform6);
            }
            for k in 0..4 {
                let y = 4 * t_y + k;
                if y >= oh {
                    break;
                }
                let aj = |j: usize| &a[(j * 4 + k) * tw..(j * 4 + k + 1) * tw];
                let (s0, s1, s2, s3, s4, s5) = (aj(0), aj(1), aj(2), aj(3), aj(4), aj(5));
                let (p0, rest) = phases.split_at_mut(tw);
                let (p1, rest) = rest.split_at_mut(tw);
                let (p2, p3) = rest.split_at_mut(tw);
                let ins = [s0, s1, s2, s3, s4, s5];
                stream::<4, 0>(ins, p0, untransform6);
                stream::<4, 1>(ins, p1, untransform6);
                stream::<4, 2>(ins, p2, untransform6);
                stream::<4, 3>(ins, p3, untransform6);
                for ((((l, a), b), c), d) in line.chunks_exact_mut(4).zip(&*p0).zip(&*p1).zip(&*p2).zip(&*p3)
                {
                    l.copy_from_slice(&[*a, *b, *c, *d]);
                }
                if let Some(e) = epi {
                    e.0.plane(oi, &mut line[..ow], None);
                }
                // SAFETY: row y of channel oi lies in this block's output rows
                // (4*ty.start..4*ty.end), which no other block writes; ow <= 4*tw.
                unsafe {
                    std::ptr::copy_nonoverlapping(line.as_ptr(), dst.ptr().add(oi * oh * ow + y * ow), ow);
                }
            }
        }
    }
}
