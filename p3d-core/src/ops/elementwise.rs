//! Spatial tensor ops that P3Depth needs with PyTorch's exact index arithmetic:
//! `grid_sample` (bilinear, `align_corners=True`, zeros or border padding), the legacy
//! nearest resize of `F.interpolate(x, size)` and the `align_corners=True` bilinear x2
//! upsampling of `nn.Upsample`.
//!
//! Each op is a candle [`CustomOp1`]/[`CustomOp2`] with a CPU kernel on `f32`. On another
//! device the wrappers copy the operands to the CPU, run the kernel and copy the result
//! back (the network's heavy lifting, the convolutions, stays on the device).
//!
//! The CPU convolutions: here the direct one ([`conv2d`]: shifted or im2col products on
//! float32 `gemm`) and the fused per-channel bias/BatchNorm/activation; in `winograd` the
//! stride-1 3x3 ones by Winograd F(2x2,3x3), in `winograd4` by F(4x4,3x3) (where its
//! rounding is affordable); in `amx_conv` the others on AMX.

use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, DType, Device, InplaceOp1, InplaceOp2, Layout, Result, Shape, Tensor,
};
use multiversion::multiversion;
use rayon::prelude::*;

#[path = "amx_conv.rs"]
mod amx_conv;
#[path = "conv1x1.rs"]
mod conv1x1;
#[path = "winograd/f2x2.rs"]
mod winograd;
#[path = "winograd/f4x4.rs"]
mod winograd4;

pub use amx_conv::{amx_1x1_weights, conv1x1_amx, conv2d_amx};
pub use conv1x1::conv1x1_f32;
pub use winograd::{
    conv3x3_winograd, conv3x3_winograd_amx, conv3x3_winograd_amx_up2x, conv3x3_winograd_f32,
    conv3x3_winograd_up2x, conv3x3_winograd_up2x_f32, winograd_enabled, winograd_filter, WinogradAmxFilter,
};
pub use winograd4::winograd4_filter;

/// What `grid_sample` returns for sample points outside the input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// Out-of-range corner pixels contribute zero (`padding_mode="zeros"`).
    Zeros,
    /// Sample coordinates are clamped into the image first (`padding_mode="border"`).
    Border,
}

fn f32_slice_mut<'a>(s: &'a mut CpuStorage, l: &Layout, what: &str) -> Result<&'a mut [f32]> {
    let data = match s {
        CpuStorage::F32(d) => d.as_mut_slice(),
        _ => candle_core::bail!("{what}: expected an f32 tensor"),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&mut data[a..b]),
        None => candle_core::bail!("{what}: input must be contiguous"),
    }
}

/// A custom op's one-image input: its contiguous f32 data and (C, H, W).
fn chw_input<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> Result<(&'a [f32], usize, usize, usize)> {
    let x = f32_slice(s, l, op)?;
    match l.dims() {
        &[c, h, w] => Ok((x, c, h, w)),
        d => candle_core::bail!("{op}: expected (C, H, W), got {d:?}"),
    }
}

/// `f` of the contiguous float32 elements of the CPU tensor `t`.
pub(crate) fn with_f32_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        candle_core::Storage::Cpu(cpu) => f(f32_slice(cpu, layout, "weights")?),
        _ => candle_core::bail!("weights: a CPU tensor expected"),
    }
}

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let data = match s {
        CpuStorage::F32(d) => d.as_slice(),
        _ => candle_core::bail!("{what}: expected an f32 tensor"),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("{what}: input must be contiguous"),
    }
}

fn dims4(l: &Layout, what: &str) -> Result<(usize, usize, usize, usize)> {
    match l.dims() {
        &[a, b, c, d] => Ok((a, b, c, d)),
        d => candle_core::bail!("{what}: expected a 4-D tensor, got shape {d:?}"),
    }
}

/// Runs `f` on CPU copies of the operands when they live on another device.
fn on_cpu<F>(xs: &[&Tensor], f: F) -> Result<Tensor>
where
    F: FnOnce(&[Tensor]) -> Result<Tensor>,
{
    let dev = xs[0].device().clone();
    let cpu: Vec<Tensor> = xs
        .iter()
        .map(|x| {
            let x = if dev.is_cpu() {
                (*x).clone()
            } else {
                x.to_device(&Device::Cpu)?
            };
            x.to_dtype(DType::F32)?.contiguous()
        })
        .collect::<Result<_>>()?;
    let out = f(&cpu)?;
    if dev.is_cpu() {
        Ok(out)
    } else {
        out.to_device(&dev)
    }
}

// ---------------------------------------------------------------------------------------
// grid_sample

struct GridSample {
    padding: Padding,
}

/// `grid_sampler_unnormalize` with `align_corners=True`: -1 -> 0, +1 -> size-1, written
/// as PyTorch's vectorised CPU kernel evaluates it, `(coord + 1) * ((size - 1) / 2)`.
#[inline]
fn unnormalize(coord: f32, size: usize) -> f32 {
    (coord + 1.0) * ((size as f32 - 1.0) / 2.0)
}

impl CustomOp2 for GridSample {
    fn name(&self) -> &'static str {
        "p3d-grid-sample"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let input = f32_slice(s1, l1, "grid_sample input")?;
        let grid = f32_slice(s2, l2, "grid_sample grid")?;
        let (n, c, h, w) = dims4(l1, "grid_sample input")?;
        let (gn, oh, ow, two) = dims4(l2, "grid_sample grid")?;
        if gn != n || two != 2 {
            candle_core::bail!(
                "grid_sample: grid must be (N={n}, H_out, W_out, 2), got {:?}",
                l2.dims()
            )
        }
        let mut out = vec![0f32; n * c * oh * ow];
        let plane = h * w;
        let (hi, wi) = (h as isize, w as isize);
        let dst = SharedMut(out.as_mut_ptr());
        // Output rows in parallel; each writes its pixels of every channel.
        (0..n * oh).into_par_iter().for_each(|row| {
            let b = row / oh;
            let inp = &input[b * c * plane..(b + 1) * c * plane];
            let g = &grid[b * oh * ow * 2..(b + 1) * oh * ow * 2];
            // SAFETY: pixel p of channel ch of image b is written only by the task of
            // its row; every index is below n * c * oh * ow.
            let o = |i: usize, v: f32| unsafe { *dst.ptr().add(b * c * oh * ow + i) = v };
            for p in (row % oh) * ow..(row % oh + 1) * ow {
                let mut ix = unnormalize(g[2 * p], w);
                let mut iy = unnormalize(g[2 * p + 1], h);
                if self.padding == Padding::Border {
                    ix = ix.clamp(0.0, (w - 1) as f32);
                    iy = iy.clamp(0.0, (h - 1) as f32);
                }
                let x0 = ix.floor();
                let y0 = iy.floor();
                let (tx, ty) = (ix - x0, iy - y0);
                let (x0, y0) = (x0 as isize, y0 as isize);
                let corners = [
                    (y0, x0, (1.0 - tx) * (1.0 - ty)),
                    (y0, x0 + 1, tx * (1.0 - ty)),
                    (y0 + 1, x0, (1.0 - tx) * ty),
                    (y0 + 1, x0 + 1, tx * ty),
                ];
                for ch in 0..c {
                    let src = &inp[ch * plane..(ch + 1) * plane];
                    let mut acc = 0f32;
                    for &(yy, xx, wt) in &corners {
                        if yy >= 0 && yy < hi && xx >= 0 && xx < wi {
                            acc += src[yy as usize * w + xx as usize] * wt;
                        }
                    }
                    o(ch * oh * ow + p, acc);
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((n, c, oh, ow))))
    }
}

/// `F.grid_sample(input, grid, mode="bilinear", padding_mode, align_corners=True)`.
///
/// `input` is (N, C, H, W), `grid` is (N, H_out, W_out, 2) with x (width) first, in
/// normalised coordinates where -1 and +1 are the centres of the corner pixels.
/// Returns (N, C, H_out, W_out).
pub fn grid_sample(input: &Tensor, grid: &Tensor, padding: Padding) -> Result<Tensor> {
    crate::profile::time(
        || format!("{} grid_sample", crate::profile::stage_name()),
        || grid_sample_untimed(input, grid, padding),
    )
}

fn grid_sample_untimed(input: &Tensor, grid: &Tensor, padding: Padding) -> Result<Tensor> {
    let dtype = input.dtype();
    on_cpu(&[input, grid], |t| {
        t[0].apply_op2_no_bwd(&t[1], &GridSample { padding })
    })?
    .to_dtype(dtype)
}

// ---------------------------------------------------------------------------------------
// Legacy nearest resize

struct ResizeNearest {
    out_h: usize,
    out_w: usize,
}

/// PyTorch's legacy `nearest` source index: `min(floor(dst * (in/out)), in-1)` with the
/// scale computed in `f32`, identity when the sizes are equal and `dst >> 1` for exact x2.
pub fn nearest_source_index(dst: usize, in_size: usize, out_size: usize) -> usize {
    if in_size == out_size {
        dst
    } else if out_size == 2 * in_size {
        dst >> 1
    } else {
        let scale = in_size as f32 / out_size as f32;
        ((dst as f32 * scale) as usize).min(in_size - 1)
    }
}

impl CustomOp1 for ResizeNearest {
    fn name(&self) -> &'static str {
        "p3d-resize-nearest"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let input = f32_slice(s, l, "resize_nearest")?;
        let (n, c, h, w) = dims4(l, "resize_nearest")?;
        let (oh, ow) = (self.out_h, self.out_w);
        let ys: Vec<usize> = (0..oh).map(|y| nearest_source_index(y, h, oh)).collect();
        let xs: Vec<usize> = (0..ow).map(|x| nearest_source_index(x, w, ow)).collect();
        let mut out = Vec::with_capacity(n * c * oh * ow);
        for nc in 0..n * c {
            let src = &input[nc * h * w..(nc + 1) * h * w];
            for &y in &ys {
                let row = &src[y * w..(y + 1) * w];
                out.extend(xs.iter().map(|&x| row[x]));
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((n, c, oh, ow))))
    }
}

/// `F.interpolate(x, size=(out_h, out_w))` (default `mode="nearest"`, PyTorch's legacy
/// `floor(dst * in / out)` indexing, not `nearest-exact`). `x` is (N, C, H, W).
pub fn resize_nearest(x: &Tensor, out_h: usize, out_w: usize) -> Result<Tensor> {
    crate::profile::time(
        || format!("{} nearest resize", crate::profile::stage_name()),
        || resize_nearest_untimed(x, out_h, out_w),
    )
}

fn resize_nearest_untimed(x: &Tensor, out_h: usize, out_w: usize) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    if (h, w) == (out_h, out_w) {
        return Ok(x.clone());
    }
    let dtype = x.dtype();
    on_cpu(&[x], |t| t[0].apply_op1_no_bwd(&ResizeNearest { out_h, out_w }))?.to_dtype(dtype)
}

// ---------------------------------------------------------------------------------------
// Bilinear x2, align_corners=True

struct UpsampleBilinear {
    out_h: usize,
    out_w: usize,
    /// The output rows formed (all: `0..out_h`).
    rows: std::ops::Range<usize>,
}

/// One output index's two source indices and their weights.
type Tap = (usize, usize, f32, f32);

/// Source indices and weights of `upsample_bilinear2d(align_corners=True)` along one axis,
/// computed in `f32` as PyTorch's CPU kernel does.
fn bilinear_taps(in_size: usize, out_size: usize) -> Vec<Tap> {
    let scale = if out_size > 1 {
        (in_size as f32 - 1.0) / (out_size as f32 - 1.0)
    } else {
        0.0
    };
    (0..out_size)
        .map(|d| {
            let src = scale * d as f32;
            let i0 = (src as usize).min(in_size - 1);
            let i1 = if i0 < in_size - 1 { i0 + 1 } else { i0 };
            let l1 = src - i0 as f32;
            (i0, i1, 1.0 - l1, l1)
        })
        .collect()
}

impl CustomOp1 for UpsampleBilinear {
    fn name(&self) -> &'static str {
        "p3d-upsample-bilinear-ac"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let input = f32_slice(s, l, "upsample_bilinear")?;
        let (n, c, h, w) = dims4(l, "upsample_bilinear")?;
        let (ow, rows) = (self.out_w, self.rows.clone());
        if rows.start >= rows.end || rows.end > self.out_h {
            candle_core::bail!("upsample_bilinear: rows {rows:?} of {}", self.out_h);
        }
        let ty = &bilinear_taps(h, self.out_h)[rows];
        let tx = bilinear_taps(w, ow);
        let oh = ty.len();
        // The input rows that the output rows blend (the taps rise with the row).
        let (l0, l1) = (ty[0].0, ty[oh - 1].1 + 1);
        // Planes in parallel (at 352x1216 the decoder's upsamplings were 0.26 s on one
        // thread). Each input row is interpolated along x once, `wx0*r[x0] + wx1*r[x1]`,
        // and each output row blends two of those, `wy0*a + wy1*b`: PyTorch's expression,
        // with its inner terms computed once instead of once per output row.
        let len = n * c * oh * ow;
        let mut out: Vec<f32> = Vec::with_capacity(len);
        out.spare_capacity_mut()[..len]
            .par_chunks_mut(oh * ow)
            .zip(input.par_chunks(h * w))
            .for_each_init(Vec::new, |rows_x, (plane, src)| {
                rows_x.resize((l1 - l0) * ow, 0f32);
                for (y, hr) in (l0..l1).zip(rows_x.chunks_exact_mut(ow)) {
                    bilinear_row_x(&src[y * w..(y + 1) * w], &tx, hr);
                }
                for (row, &(y0, y1, wy0, wy1)) in plane.chunks_exact_mut(ow).zip(ty) {
                    for (o, v) in row
                        .iter_mut()
                        .zip(bilinear_blend(rows_x, ow, (y0 - l0, y1 - l0, wy0, wy1)))
                    {
                        o.write(v);
                    }
                }
            });
        // SAFETY: every element was written above (each plane row by row, all columns).
        unsafe { out.set_len(len) };
        Ok((CpuStorage::F32(out), Shape::from((n, c, oh, ow))))
    }
}

/// One input row interpolated along x, `wx0 * r[x0] + wx1 * r[x1]` per output column.
#[inline(always)]
fn bilinear_row_x(r: &[f32], tx: &[Tap], out: &mut [f32]) {
    for (o, &(x0, x1, wx0, wx1)) in out.iter_mut().zip(tx) {
        *o = wx0 * r[x0] + wx1 * r[x1];
    }
}

/// One output row, `wy0 * a + wy1 * b`, from rows `y0` and `y1` of `rows_x` (rows of `ow`
/// values interpolated along x, row 0 being input row 0): PyTorch's expression.
#[inline(always)]
fn bilinear_blend(rows_x: &[f32], ow: usize, (y0, y1, wy0, wy1): Tap) -> impl Iterator<Item = f32> + '_ {
    let (a, b) = (&rows_x[y0 * ow..(y0 + 1) * ow], &rows_x[y1 * ow..(y1 + 1) * ow]);
    a.iter().zip(b).map(move |(&a, &b)| wy0 * a + wy1 * b)
}

/// `nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True)` on (N, C, H, W).
pub fn upsample_bilinear2x(x: &Tensor) -> Result<Tensor> {
    crate::profile::time(
        || format!("{} bilinear x2 upsampling", crate::profile::stage_name()),
        || upsample_bilinear2x_untimed(x),
    )
}

fn upsample_bilinear2x_untimed(x: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    upsample_bilinear(x, 2 * h, 2 * w)
}

/// Bilinear resize to (out_h, out_w) with `align_corners=True`.
pub fn upsample_bilinear(x: &Tensor, out_h: usize, out_w: usize) -> Result<Tensor> {
    upsample_bilinear_rows(x, out_h, out_w, 0..out_h)
}

/// Rows `rows` of [`upsample_bilinear`]'s output, the same values: for a consumer that
/// takes the upsampled image a block of rows at a time.
pub fn upsample_bilinear_rows(
    x: &Tensor,
    out_h: usize,
    out_w: usize,
    rows: std::ops::Range<usize>,
) -> Result<Tensor> {
    let dtype = x.dtype();
    on_cpu(&[x], |t| {
        t[0].apply_op1_no_bwd(&UpsampleBilinear { out_h, out_w, rows })
    })?
    .to_dtype(dtype)
}

/// `torch.repeat_interleave` by `r` along both spatial axes of (N, C, H, W).
pub fn repeat_interleave2d(x: &Tensor, r: usize) -> Result<Tensor> {
    if r == 1 {
        return Ok(x.clone());
    }
    let (n, c, h, w) = x.dims4()?;
    x.unsqueeze(3)?
        .unsqueeze(5)?
        .broadcast_as((n, c, h, r, w, r))?
        .contiguous()?
        .reshape((n, c, h * r, w * r))
}

// ---------------------------------------------------------------------------------------
// Convolution: im2col in row chunks + one large matmul per chunk

/// Builds the im2col matrix rows `[c*k*k + kh*k + kw][pixel]` for output rows
/// `oy0..oy1` of one image.
struct Im2Col {
    k: usize,
    stride: usize,
    pad: usize,
    oy0: usize,
    oy1: usize,
    out_w: usize,
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "p3d-im2col"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (input, c, h, w) = chw_input(s, l, "im2col")?;
        let (k, st, pad, ow) = (self.k, self.stride, self.pad, self.out_w);
        let rows = self.oy1 - self.oy0;
        let npx = rows * ow;
        let mut col = vec![0f32; c * k * k * npx];
        // Valid output-column range for each kw (input column inside the image).
        let xr: Vec<(usize, usize)> = (0..k)
            .map(|kw| {
                let lo = (0..ow).find(|&ox| ox * st + kw >= pad).unwrap_or(ow);
                let hi = (0..ow)
                    .rev()
                    .find(|&ox| ox * st + kw >= pad && ox * st + kw - pad < w)
                    .map_or(lo, |x| x + 1);
                (lo, hi.max(lo))
            })
            .collect();
        let oy0 = self.oy0;
        // One input channel (k*k rows of the column matrix) per task.
        col.par_chunks_mut(k * k * npx)
            .enumerate()
            .for_each(|(ci, block)| {
                let src = &input[ci * h * w..(ci + 1) * h * w];
                for kh in 0..k {
                    for kw in 0..k {
                        let row = kh * k + kw;
                        let dst = &mut block[row * npx..(row + 1) * npx];
                        let (lo, hi) = xr[kw];
                        for r in 0..rows {
                            let iy = ((oy0 + r) * st + kh) as isize - pad as isize;
                            if iy < 0 || iy >= h as isize || lo >= hi {
                                continue;
                            }
                            let srow = &src[iy as usize * w..(iy as usize + 1) * w];
                            let drow = &mut dst[r * ow..(r + 1) * ow];
                            if st == 1 {
                                let x0 = lo + kw - pad;
                                drow[lo..hi].copy_from_slice(&srow[x0..x0 + (hi - lo)]);
                            } else {
                                for ox in lo..hi {
                                    drow[ox] = srow[ox * st + kw - pad];
                                }
                            }
                        }
                    }
                }
            });
        Ok((CpuStorage::F32(col), Shape::from((c * k * k, npx))))
    }
}

/// Stride-1 convolution of one image as k*k accumulated matrix products over shifted views
/// of the zero-padded input (no im2col matrix). The products run on a grid as wide as the
/// padded input; the k-1 extra columns per row are dropped at the end, where `epi` is
/// applied too.
struct ShiftedConv<'a> {
    /// (O, C, k, k), row-major.
    w: &'a [f32],
    k: usize,
    pad: usize,
    c_out: usize,
    epi: Option<&'a Epilogue>,
}

impl CustomOp1 for ShiftedConv<'_> {
    fn name(&self) -> &'static str {
        "p3d-shifted-conv"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = chw_input(s1, l1, "shifted conv")?;
        let wt = self.w;
        let (k, p, o) = (self.k, self.pad, self.c_out);
        if wt.len() != o * c * k * k || h + 2 * p < k || w + 2 * p < k {
            candle_core::bail!(
                "shifted conv: {} weights for {o} outputs of {k}x{k}, input ({c}, {h}, {w}) padded by {p}",
                wt.len()
            );
        }
        let (hp, wp) = (h + 2 * p, w + 2 * p);
        let (oh, ow) = (hp - k + 1, wp - k + 1);
        // Zero-padded copy of the input.
        let mut xp = vec![0f32; c * hp * wp];
        xp.par_chunks_mut(hp * wp).enumerate().for_each(|(ci, dst)| {
            let src = &x[ci * h * w..(ci + 1) * h * w];
            for y in 0..h {
                dst[(y + p) * wp + p..(y + p) * wp + p + w].copy_from_slice(&src[y * w..(y + 1) * w]);
            }
        });
        let l = oh * wp - (k - 1);
        let mut acc = vec![0f32; o * oh * wp];
        let threads = candle_core::utils::get_num_threads();
        let par = if threads > 1 {
            gemm::Parallelism::Rayon(threads)
        } else {
            gemm::Parallelism::None
        };
        for kh in 0..k {
            for kw in 0..k {
                let first = kh == 0 && kw == 0;
                // SAFETY: lhs reads w[o, c, kh, kw] for o < O, c < C; rhs reads
                // xp[c*hp*wp + kh*wp + kw + j] for j < l, whose largest index is
                // c*hp*wp + hp*wp - 1 (see l); dst writes acc[o*oh*wp + j], j < l.
                unsafe {
                    gemm::gemm(
                        o,
                        l,
                        c,
                        acc.as_mut_ptr(),
                        1,
                        (oh * wp) as isize,
                        !first,
                        wt.as_ptr().add(kh * k + kw),
                        (k * k) as isize,
                        (c * k * k) as isize,
                        xp.as_ptr().add(kh * wp + kw),
                        1,
                        (hp * wp) as isize,
                        1.0,
                        1.0,
                        false,
                        false,
                        false,
                        par,
                    );
                }
            }
        }
        let mut out = vec![0f32; o * oh * ow];
        out.par_chunks_mut(oh * ow).enumerate().for_each(|(oc, dst)| {
            let src = &acc[oc * oh * wp..(oc + 1) * oh * wp];
            for y in 0..oh {
                dst[y * ow..(y + 1) * ow].copy_from_slice(&src[y * wp..y * wp + ow]);
            }
            if let Some(e) = self.epi {
                e.0.plane(oc, dst, None);
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((o, oh, ow))))
    }
}

// ---------------------------------------------------------------------------------------
// Shared by the convolution kernels (here, `winograd` and `amx_conv`); the direct convolution

/// A pointer that rayon tasks may share; each task writes a disjoint set of elements.
#[derive(Clone, Copy)]
struct SharedMut(*mut f32);
// SAFETY: only used for writes to disjoint elements (see WinogradConv).
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}

impl SharedMut {
    /// The pointer (a method, so that closures capture the whole `SharedMut`).
    fn ptr(self) -> *mut f32 {
        self.0
    }
}

/// `dst = lhs * rhs` on this thread by `gemm`'s kernel, the three float32 matrices
/// row-major with row strides `dst_rs`, `lhs_rs` and `rhs_rs`: dst m x n, lhs m x k, rhs
/// k x n.
///
/// # Safety
/// The pointers must address those elements, and no other thread touch dst's meanwhile.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_f32(
    (m, n, k): (usize, usize, usize),
    dst: *mut f32,
    dst_rs: usize,
    lhs: *const f32,
    lhs_rs: usize,
    rhs: *const f32,
    rhs_rs: usize,
) {
    // SAFETY: forwarded from the caller; column strides 1, dst overwritten (alpha 0,
    // read_dst false).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            false,
            lhs,
            1,
            lhs_rs as isize,
            rhs,
            1,
            rhs_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// `epi` (bias, BatchNorm, activation) on columns `j0..j0 + cols` of each of the o rows of
/// the (o, n) output at `dst`, while they are in cache: the arithmetic of
/// [`channel_affine`] after the convolution, without a second pass over the output.
///
/// # Safety
/// Those elements must be written, and touched by no other thread meanwhile.
unsafe fn apply_block_epilogue(
    epi: Option<&Epilogue>,
    dst: SharedMut,
    (o, n): (usize, usize),
    j0: usize,
    cols: usize,
) {
    let Some(e) = epi else { return };
    for oi in 0..o {
        // SAFETY: forwarded from the caller.
        let row = unsafe { std::slice::from_raw_parts_mut(dst.ptr().add(oi * n + j0), cols) };
        e.0.plane(oi, row, None);
    }
}

/// Whether the CPU has AVX2 (checked once).
fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *ON.get_or_init(|| std::arch::is_x86_feature_detected!("avx2"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Whether the CPU has AVX-512F and AVX-512BW (checked once).
fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *ON.get_or_init(|| {
            std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512bw")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Per-image results as one batch; a single image is only reshaped (no copy).
fn stack_batch(mut outs: Vec<Tensor>) -> Result<Tensor> {
    if outs.len() == 1 {
        return outs.pop().unwrap().unsqueeze(0);
    }
    Tensor::stack(&outs, 0)
}

/// Stride-1 square-kernel convolution `(N, C, H, W) * (O, C, k, k)` (no bias) of
/// [`conv2d`] on CPU/f32, `w` the weights row-major (so they may be mapped from a prepared
/// file), then `epi` with the arithmetic of [`channel_affine`] after it.
pub fn conv2d_shifted_f32(
    x: &Tensor,
    w: &[f32],
    o: usize,
    k: usize,
    padding: usize,
    epi: Option<&Epilogue>,
) -> Result<Tensor> {
    let outs = (0..x.dim(0)?)
        .map(|b| {
            x.get(b)?.contiguous()?.apply_op1_no_bwd(&ShiftedConv {
                w,
                k,
                pad: padding,
                c_out: o,
                epi,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    stack_batch(outs)
}

/// Square-kernel 2-D convolution `(N, C, H, W) * (O, C, k, k)` (no bias). Stride 1: k*k
/// accumulated matrix products over shifted views of the padded input. Otherwise:
/// im2col + matrix product, in chunks of output rows so that the column matrix stays
/// below ~16 MiB (reused heap memory, no fresh page faults). On CPU/f32 this is several times faster than candle's generic conv for
/// this network's large 3x3 layers; elsewhere it defers to candle's `conv2d`.
pub fn conv2d(x: &Tensor, w: &Tensor, stride: usize, padding: usize) -> Result<Tensor> {
    let (n, c, h, wd) = x.dims4()?;
    let (o, wc, kh, kw) = w.dims4()?;
    if !x.device().is_cpu() || x.dtype() != DType::F32 || kh != kw || wc != c {
        return x.conv2d(w, padding, stride, 1, 1);
    }
    let k = kh;
    let oh = (h + 2 * padding - k) / stride + 1;
    let ow = (wd + 2 * padding - k) / stride + 1;
    let w2 = w.reshape((o, c * k * k))?;
    if k == 1 && stride == 1 && padding == 0 {
        // A plain matrix product per image.
        let x3 = x.reshape((n, c, h * wd))?;
        return w2.broadcast_matmul(&x3)?.reshape((n, o, oh, ow));
    }
    if stride == 1 && k > 1 {
        return with_f32_slice(&w.contiguous()?, |w| {
            conv2d_shifted_f32(x, w, o, k, padding, None)
        });
    }
    const CHUNK_BYTES: usize = 16 << 20;
    let rows_per_chunk = (CHUNK_BYTES / (4 * c * k * k * ow).max(1)).clamp(1, oh);
    let mut outs = Vec::with_capacity(n);
    for b in 0..n {
        let xi = x.get(b)?.contiguous()?;
        let mut parts = Vec::new();
        let mut oy0 = 0;
        while oy0 < oh {
            let oy1 = (oy0 + rows_per_chunk).min(oh);
            let col = xi.apply_op1_no_bwd(&Im2Col {
                k,
                stride,
                pad: padding,
                oy0,
                oy1,
                out_w: ow,
            })?;
            parts.push(w2.matmul(&col)?);
            oy0 = oy1;
        }
        let y = if parts.len() == 1 {
            parts.pop().unwrap()
        } else {
            Tensor::cat(&parts, 1)?
        };
        outs.push(y.reshape((o, oh, ow))?);
    }
    stack_batch(outs)
}

// ---------------------------------------------------------------------------------------
// Per-channel affine: ((x + bias) * scale) + shift in one pass

/// ELU (alpha 1): `y` for `y > 0`, else `expm1(y)`, branch-free so that loops over it
/// vectorise. `expm1` within 2 ulp of the correctly rounded value (tested against
/// `f32::exp_m1`), -1 below -88: with `y = n ln2 + r` (Cody-Waite, |r| <= ln2/2),
/// `expm1(y) = 2^n expm1(r) + (2^n - 1)`, `expm1(r)` by its Taylor series to r^8. One
/// polynomial for every input (for n = 0 the result is `expm1(r)` itself, accurate near
/// zero; otherwise |result| > 0.29, so the sum does not cancel); the earlier form, a
/// degree-10 series near zero and `exp(y) - 1` below, computed both: 7% of a forward's
/// CPU time at 426x560.
#[inline(always)]
pub fn elu1(y: f32) -> f32 {
    let x = y.clamp(-88.0, 0.0);
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
    let n = (x * std::f32::consts::LOG2_E + MAGIC) - MAGIC;
    let r = (x - n * 0.693_145_75) - n * 1.428_606_8e-6;
    // expm1(r) = r + r^2 (1/2! + r/3! + ... + r^6/8!).
    let mut p = 1.0 / 40_320.0f32;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    let em1 = (p * r) * r + r;
    // 2^n, exact (n in -127..=0; 2^-127 as 0, where the result is -1 anyway).
    let scale = f32::from_bits((((n as i32) + 127).max(0) as u32) << 23);
    let m = scale * em1 + (scale - 1.0);
    if y > 0.0 {
        y
    } else {
        m
    }
}

/// [`elu1`] over a slice, compiled for the widest vectors the CPU has: AVX-512, else AVX2,
/// else the baseline (`multiversion` picks once, at the first call). Every such function in
/// this crate runs the same operations in the same order on each target, and Rust never
/// contracts a multiply and an add into an FMA, so the results are the same bits on every
/// CPU; only the lane count changes.
#[multiversion(targets("x86_64+avx512f+avx512bw", "x86_64+avx2+fma"))]
fn elu_slice(v: &mut [f32]) {
    v.iter_mut().for_each(|y| *y = elu1(*y));
}

/// An activation applied at the end of a fused elementwise op.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    None,
    Relu,
    /// ELU with alpha 1, `expm1` for negative inputs (as PyTorch).
    Elu,
}

impl Act {
    /// The activation over a slice, in place (a loop the compiler vectorises).
    #[inline]
    fn apply_slice(self, v: &mut [f32]) {
        match self {
            Act::None => {}
            Act::Relu => v.iter_mut().for_each(|y| *y = y.max(0.0)),
            Act::Elu => elu_slice(v),
        }
    }

    fn apply_tensor(self, t: Tensor) -> Result<Tensor> {
        match self {
            Act::None => Ok(t),
            Act::Relu => t.relu(),
            Act::Elu => elu(&t),
        }
    }
}

struct ChannelAffine {
    bias: Option<Vec<f32>>,
    scale: Option<Vec<f32>>,
    shift: Option<Vec<f32>>,
    act: Act,
}

impl ChannelAffine {
    /// One channel plane `ch`: `x` in, `o` out (the same slice when in place).
    fn plane(&self, ch: usize, o: &mut [f32], x: Option<&[f32]>) {
        let b = self.bias.as_ref().map(|v| v[ch]);
        let a = self.scale.as_ref().map(|v| v[ch]);
        let t = self.shift.as_ref().map(|v| v[ch]);
        // Separate roundings, in PyTorch's order: conv bias, then BN's x*alpha + beta.
        let f = |x: f32| {
            let mut y = x;
            if let Some(b) = b {
                y += b;
            }
            if let Some(a) = a {
                y *= a;
            }
            if let Some(t) = t {
                y += t;
            }
            y
        };
        match x {
            Some(x) => o.iter_mut().zip(x).for_each(|(o, &x)| *o = f(x)),
            None => o.iter_mut().for_each(|o| *o = f(*o)),
        }
        self.act.apply_slice(o);
    }
}

impl CustomOp1 for ChannelAffine {
    fn name(&self) -> &'static str {
        "p3d-channel-affine"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let input = f32_slice(s, l, "channel_affine")?;
        let (n, c, h, w) = dims4(l, "channel_affine")?;
        let plane = h * w;
        let mut out = vec![0f32; n * c * plane];
        out.par_chunks_mut(plane)
            .zip(input.par_chunks(plane))
            .enumerate()
            .for_each(|(i, (o, x))| self.plane(i % c, o, Some(x)));
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }
}

impl InplaceOp1 for ChannelAffine {
    fn name(&self) -> &'static str {
        "p3d-channel-affine-inplace"
    }

    fn cpu_fwd(&self, s: &mut CpuStorage, l: &Layout) -> Result<()> {
        let (_, c, h, w) = dims4(l, "channel_affine")?;
        let data = f32_slice_mut(s, l, "channel_affine")?;
        data.par_chunks_mut(h * w)
            .enumerate()
            .for_each(|(i, o)| self.plane(i % c, o, None));
        Ok(())
    }
}

/// A convolution's bias, eval-mode BatchNorm (`x * alpha + beta`) and activation, for
/// [`conv3x3_winograd_amx`] to apply as it writes its output.
pub struct Epilogue(ChannelAffine);

impl Epilogue {
    /// As the arguments of [`channel_affine`].
    pub fn new(
        bias: Option<&Tensor>,
        scale: Option<&Tensor>,
        shift: Option<&Tensor>,
        act: Act,
    ) -> Result<Self> {
        Ok(Self(channel_affine_op(bias, scale, shift, act)?))
    }
}

/// [`channel_affine`] on a tensor that nothing else refers to (a convolution's fresh
/// output), in place: no second buffer, no pass to zero it.
pub fn channel_affine_owned(
    x: Tensor,
    bias: Option<&Tensor>,
    scale: Option<&Tensor>,
    shift: Option<&Tensor>,
    act: Act,
) -> Result<Tensor> {
    crate::profile::time(
        || format!("{} bias/BatchNorm/activation", crate::profile::stage_name()),
        || {
            if !(x.device().is_cpu() && x.dtype() == DType::F32 && x.is_contiguous()) {
                return channel_affine_untimed(&x, bias, scale, shift, act);
            }
            x.inplace_op1(&channel_affine_op(bias, scale, shift, act)?)?;
            Ok(x)
        },
    )
}

fn channel_affine_op(
    bias: Option<&Tensor>,
    scale: Option<&Tensor>,
    shift: Option<&Tensor>,
    act: Act,
) -> Result<ChannelAffine> {
    let v = |t: Option<&Tensor>| -> Result<Option<Vec<f32>>> {
        t.map(|t| t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>())
            .transpose()
    };
    Ok(ChannelAffine {
        bias: v(bias)?,
        scale: v(scale)?,
        shift: v(shift)?,
        act,
    })
}

pub fn channel_affine(
    x: &Tensor,
    bias: Option<&Tensor>,
    scale: Option<&Tensor>,
    shift: Option<&Tensor>,
    act: Act,
) -> Result<Tensor> {
    crate::profile::time(
        || format!("{} bias/BatchNorm/activation", crate::profile::stage_name()),
        || channel_affine_untimed(x, bias, scale, shift, act),
    )
}

fn channel_affine_untimed(
    x: &Tensor,
    bias: Option<&Tensor>,
    scale: Option<&Tensor>,
    shift: Option<&Tensor>,
    act: Act,
) -> Result<Tensor> {
    let (_, c, _, _) = x.dims4()?;
    if x.device().is_cpu() && x.dtype() == DType::F32 {
        return x
            .contiguous()?
            .apply_op1_no_bwd(&channel_affine_op(bias, scale, shift, act)?);
    }
    let r = |t: &Tensor| t.reshape((1, c, 1, 1));
    let mut y = x.clone();
    if let Some(b) = bias {
        y = y.broadcast_add(&r(b)?)?;
    }
    if let Some(a) = scale {
        y = y.broadcast_mul(&r(a)?)?;
    }
    if let Some(t) = shift {
        y = y.broadcast_add(&r(t)?)?;
    }
    act.apply_tensor(y)
}

struct AddAct(Act);

impl CustomOp2 for AddAct {
    fn name(&self) -> &'static str {
        "p3d-add-act"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let a = f32_slice(s1, l1, "add_act")?;
        let b = f32_slice(s2, l2, "add_act")?;
        if l1.dims() != l2.dims() {
            candle_core::bail!("add_act: shapes {:?} and {:?} differ", l1.dims(), l2.dims())
        }
        let mut out = vec![0f32; a.len()];
        const CHUNK: usize = 1 << 14;
        out.par_chunks_mut(CHUNK)
            .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
            .for_each(|(o, (a, b))| {
                for ((o, &x), &y) in o.iter_mut().zip(a).zip(b) {
                    *o = x + y;
                }
                self.0.apply_slice(o);
            });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

impl InplaceOp2 for AddAct {
    fn name(&self) -> &'static str {
        "p3d-add-act-inplace"
    }

    fn cpu_fwd(&self, s1: &mut CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<()> {
        if l1.dims() != l2.dims() {
            candle_core::bail!("add_act: shapes {:?} and {:?} differ", l1.dims(), l2.dims())
        }
        let b = f32_slice(s2, l2, "add_act")?;
        let a = f32_slice_mut(s1, l1, "add_act")?;
        const CHUNK: usize = 1 << 14;
        a.par_chunks_mut(CHUNK)
            .zip(b.par_chunks(CHUNK))
            .for_each(|(a, b)| {
                for (x, &y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                self.0.apply_slice(a);
            });
        Ok(())
    }
}

/// `act(a + b)` for two tensors of the same shape (a residual add and its activation).
pub fn add_act(a: &Tensor, b: &Tensor, act: Act) -> Result<Tensor> {
    crate::profile::time(
        || format!("{} residual add + activation", crate::profile::stage_name()),
        || add_act_untimed(a, b, act),
    )
}

/// [`add_act`] into `a`, a tensor that nothing else refers to (a fresh result), in place.
/// (`a + b` and `b + a` round alike.)
pub fn add_act_owned(a: Tensor, b: &Tensor, act: Act) -> Result<Tensor> {
    crate::profile::time(
        || format!("{} residual add + activation", crate::profile::stage_name()),
        || {
            let cpu = a.device().is_cpu() && a.dtype() == DType::F32 && b.dtype() == DType::F32;
            if !(cpu && a.is_contiguous()) {
                return add_act_untimed(&a, b, act);
            }
            a.inplace_op2(&b.contiguous()?, &AddAct(act))?;
            Ok(a)
        },
    )
}

fn add_act_untimed(a: &Tensor, b: &Tensor, act: Act) -> Result<Tensor> {
    if a.device().is_cpu() && a.dtype() == DType::F32 && b.dtype() == DType::F32 {
        return a.contiguous()?.apply_op2_no_bwd(&b.contiguous()?, &AddAct(act));
    }
    act.apply_tensor((a + b)?)
}

// ---------------------------------------------------------------------------------------
// ELU

struct Elu;

impl CustomOp1 for Elu {
    fn name(&self) -> &'static str {
        "p3d-elu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (a, b) = match l.contiguous_offsets() {
            Some(ab) => ab,
            None => candle_core::bail!("elu: input must be contiguous"),
        };
        let out = match s {
            CpuStorage::F32(d) => CpuStorage::F32(
                d[a..b]
                    .iter()
                    .map(|&x| if x > 0.0 { x } else { x.exp_m1() })
                    .collect(),
            ),
            CpuStorage::F64(d) => CpuStorage::F64(
                d[a..b]
                    .iter()
                    .map(|&x| if x > 0.0 { x } else { x.exp_m1() })
                    .collect(),
            ),
            _ => candle_core::bail!("elu: expected an f32 or f64 tensor"),
        };
        Ok((out, l.shape().clone()))
    }
}

/// `F.elu(x, alpha=1)` computed as PyTorch does, with `expm1` for negative inputs (candle's
/// built-in `elu` uses `exp(x) - 1`, which loses ~1e-7 absolute near zero; this network
/// amplifies such rounding differences).
pub fn elu(x: &Tensor) -> Result<Tensor> {
    let x = x.contiguous()?;
    if x.device().is_cpu() {
        x.apply_op1_no_bwd(&Elu)
    } else {
        // expm1(x) = tanh(x/2) * (exp(x) + 1) is exact in exact arithmetic and accurate
        // near zero; used on devices without the CPU kernel.
        let neg = x.minimum(0.0)?;
        let em1 = ((&neg * 0.5)?.tanh()? * (neg.exp()? + 1.0)?)?;
        x.maximum(0.0)? + em1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f32], shape: (usize, usize, usize, usize)) -> Tensor {
        Tensor::from_slice(v, shape, &Device::Cpu).unwrap()
    }

    fn flat(x: &Tensor) -> Vec<f32> {
        x.flatten_all().unwrap().to_vec1().unwrap()
    }

    #[test]
    fn nearest_index_matches_pytorch_legacy() {
        // F.interpolate(arange(16), size=15): floor(i*16/15) -> 0,1,...,13,14 (no 15).
        let idx: Vec<usize> = (0..15).map(|d| nearest_source_index(d, 16, 15)).collect();
        assert_eq!(idx, (0..15).collect::<Vec<_>>());
        // 5 -> 3: floor(d*5/3) = 0, 1, 3.
        let idx: Vec<usize> = (0..3).map(|d| nearest_source_index(d, 5, 3)).collect();
        assert_eq!(idx, vec![0, 1, 3]);
        // 2 -> 5: floor(d*0.4) = 0,0,0,1,1.
        let idx: Vec<usize> = (0..5).map(|d| nearest_source_index(d, 2, 5)).collect();
        assert_eq!(idx, vec![0, 0, 0, 1, 1]);
    }

    #[test]
    fn bilinear_align_corners_hand_values() {
        // 1x1x2x2 [[0,1],[2,3]] -> 4x4; with align_corners the source step is 1/3.
        let x = t(&[0., 1., 2., 3.], (1, 1, 2, 2));
        let y = flat(&upsample_bilinear2x(&x).unwrap());
        let third = 1.0f32 / 3.0;
        let expect_row = |r: f32| vec![r, r + third, r + 2.0 * third, r + 1.0];
        let mut expect = vec![];
        for i in 0..4 {
            expect.extend(expect_row(2.0 * i as f32 * third));
        }
        for (a, b) in y.iter().zip(&expect) {
            assert!((a - b).abs() < 1e-6, "{y:?} vs {expect:?}");
        }
    }

    #[test]
    fn grid_sample_hand_values() {
        // 1x1x2x3 input [[1,2,3],[4,5,6]].
        let x = t(&[1., 2., 3., 4., 5., 6.], (1, 1, 2, 3));
        // Points: corners (-1,-1)->1, (1,1)->6, centre (0,0)-> mean of 2 and 5 = 3.5,
        // (0.5,-1) -> x=1.5 on row 0 -> 2.5, (0,0.5) -> y=0.75 col 1 -> 2+0.75*3 = 4.25.
        let g = Tensor::from_slice(
            &[-1f32, -1., 1., 1., 0., 0., 0.5, -1., 0., 0.5],
            (1, 1, 5, 2),
            &Device::Cpu,
        )
        .unwrap();
        for pad in [Padding::Zeros, Padding::Border] {
            let y = flat(&grid_sample(&x, &g, pad).unwrap());
            let e = [1.0, 6.0, 3.5, 2.5, 4.25];
            for (a, b) in y.iter().zip(&e) {
                assert!((a - b).abs() < 1e-6, "{pad:?}: {y:?}");
            }
        }
    }

    #[test]
    fn grid_sample_padding_modes_differ_outside() {
        let x = t(&[1., 2., 3., 4., 5., 6.], (1, 1, 2, 3));
        // x = 1.5 in normalised units -> ix = 2.5 (half a pixel right of the last column);
        // y = -1 -> row 0. Zeros: 0.5*3 + 0.5*0 = 1.5. Border: clamp to col 2 -> 3.
        // x = -3 -> ix = -2: entirely outside, zeros -> 0, border -> column 0 -> 4 on row 1.
        let g = Tensor::from_slice(&[1.5f32, -1., -3., 1.], (1, 1, 2, 2), &Device::Cpu).unwrap();
        let z = flat(&grid_sample(&x, &g, Padding::Zeros).unwrap());
        let b = flat(&grid_sample(&x, &g, Padding::Border).unwrap());
        assert!((z[0] - 1.5).abs() < 1e-6 && z[1].abs() < 1e-6, "{z:?}");
        assert!((b[0] - 3.0).abs() < 1e-6 && (b[1] - 4.0).abs() < 1e-6, "{b:?}");
    }

    #[test]
    fn grid_sample_multichannel_batch() {
        // Two channels, identity grid returns the input.
        let x = t(&[1., 2., 3., 4., 10., 20., 30., 40.], (1, 2, 2, 2));
        let g = Tensor::from_slice(
            &[-1f32, -1., 1., -1., -1., 1., 1., 1.],
            (1, 2, 2, 2),
            &Device::Cpu,
        )
        .unwrap();
        let y = flat(&grid_sample(&x, &g, Padding::Zeros).unwrap());
        assert_eq!(y, vec![1., 2., 3., 4., 10., 20., 30., 40.]);
    }

    #[test]
    fn elu_matches_exp_m1() {
        // (0.0 and -0.0 count as equal.)
        let ulp = |a: f32, b: f32| {
            if a == b {
                0
            } else {
                (a.to_bits() as i64 - b.to_bits() as i64).abs()
            }
        };
        let mut worst = 0;
        let mut x = -100.0f32;
        while x < 1.0 {
            let want = if x > 0.0 { x } else { x.exp_m1() };
            worst = worst.max(ulp(elu1(x), want));
            x += 1e-4 + x.abs() * 1e-4;
        }
        for x in [
            0.0f32, -0.0, -1e-30, -1e-7, -0.49999, -0.5, -0.50001, -87.9, -88.0, -1e9, 3.5,
        ] {
            let want = if x > 0.0 { x } else { x.exp_m1() };
            worst = worst.max(ulp(elu1(x), want));
        }
        // Every 97th float32 in [-88, 0] by bit pattern too (11 million inputs).
        let (lo, hi) = ((-0.0f32).to_bits(), (-88.0f32).to_bits());
        for b in (lo..=hi).step_by(97) {
            let x = f32::from_bits(b);
            worst = worst.max(ulp(elu1(x), x.exp_m1()));
        }
        eprintln!("elu1: worst {worst} ulp from exp_m1");
        assert!(worst <= 2, "worst error {worst} ulp");
    }

    /// The vectorised ELU (the widest clone this CPU runs) gives the scalar `elu1`'s bits,
    /// over a slice whose length leaves a remainder after every vector width.
    #[test]
    fn elu_slice_gives_the_scalar_bits() {
        let mut v: Vec<f32> = (0..100_003).map(|i| -90.0 + i as f32 * 9.3e-4).collect();
        let want: Vec<u32> = v.iter().map(|&x| elu1(x).to_bits()).collect();
        elu_slice(&mut v);
        assert!(
            v.iter().map(|x| x.to_bits()).eq(want),
            "elu_slice differs from elu1"
        );
    }

    #[test]
    fn winograd_matches_direct_convolution() {
        // Odd and even sizes (partial edge tiles), pad 0 and 1, one and several blocks.
        for (c, h, w, o, pad) in [
            (4, 9, 8, 6, 1),
            (3, 6, 7, 4, 0),
            (5, 3, 3, 2, 1),
            (8, 41, 23, 16, 1),
        ] {
            let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu).unwrap();
            let wt = Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap();
            let u = winograd_filter(&wt).unwrap();
            let a = conv3x3_winograd(&x, &u, pad, None).unwrap();
            let b = x.conv2d(&wt, pad, 1, 1, 1).unwrap();
            assert_eq!(a.dims(), b.dims());
            let d: f32 = (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar()
                .unwrap();
            assert!(d < 1e-4, "{c} {h} {w} {o} {pad}: {d}");
        }
    }

    /// F(4x4,3x3) against the float64 direct convolution: odd and even sizes (partial edge
    /// tiles in both directions), pad 0, 1 and 2, one and several blocks, batches. Its
    /// rounding is 4-7x F(2x2)'s here (measured 3e-7 to 1.6e-6 of max |ref|; that is why
    /// the model uses it on few layers): bounded by 10x F(2x2)'s and 1e-5.
    #[test]
    fn winograd4_matches_float64_direct_convolution() {
        for (c, h, w, o, pad) in [
            (4, 9, 8, 6, 1),
            (3, 6, 7, 4, 0),
            (5, 3, 3, 2, 1),
            (2, 1, 1, 3, 2),
            (8, 41, 23, 16, 1),
            (64, 30, 37, 40, 1),
        ] {
            let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu)
                .unwrap()
                .abs()
                .unwrap();
            let wt = (Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap() / (9.0 * c as f64).sqrt())
                .unwrap();
            let reference = f64_conv(&x, &wt, pad, 1);
            let f4 = conv3x3_winograd(&x, &winograd4_filter(&wt).unwrap(), pad, None).unwrap();
            let f2 = conv3x3_winograd(&x, &winograd_filter(&wt).unwrap(), pad, None).unwrap();
            assert_eq!(f4.dims(), reference.dims());
            let (e4, e2) = (rel_err(&f4, &reference), rel_err(&f2, &reference));
            eprintln!("winograd4 {c}->{o} {h}x{w} pad {pad}: F(4x4) {e4:.1e}, F(2x2) {e2:.1e}");
            assert!(
                e4 < 1e-5 && e4 <= 10.0 * e2.max(1e-7),
                "{c} {h} {w} {o} {pad}: {e4:e} (F(2x2) {e2:e})"
            );
        }
    }

    /// The F(4x4) convolution's epilogue, applied as each output row is written, gives the
    /// bits of the separate pass.
    #[test]
    fn winograd4_epilogue_matches_the_separate_pass() {
        let (c, o, h, w) = (40, 48, 13, 11);
        let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu).unwrap();
        let wt = (Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap() / 20.0).unwrap();
        let u = winograd4_filter(&wt).unwrap();
        let convs: [(&str, EpiConv); 1] = [("F(4x4)", Box::new(|e| conv3x3_winograd(&x, &u, 1, e).unwrap()))];
        assert_epilogue_matches_the_separate_pass(o, &convs);
    }

    /// The tile is the filter's: a (16, O, C) filter runs the F(2x2) op and a (36, O, C)
    /// one the F(4x4) op (the bits of each op run directly), plain and upsampled-as-read;
    /// a filter of any other size is refused, not misread.
    #[test]
    fn each_winograd_filter_runs_by_its_own_tile() {
        let x = Tensor::randn(0f32, 1., (1, 4, 8, 9), &Device::Cpu).unwrap();
        let low = Tensor::randn(0f32, 1., (1, 4, 4, 5), &Device::Cpu).unwrap();
        let wt = Tensor::randn(0f32, 1., (6, 4, 3, 3), &Device::Cpu).unwrap();
        let (u2, u4) = (
            flat(&winograd_filter(&wt).unwrap()),
            flat(&winograd4_filter(&wt).unwrap()),
        );
        fn direct(op: &impl CustomOp1, x: &Tensor) -> Tensor {
            x.get(0)
                .unwrap()
                .apply_op1_no_bwd(op)
                .unwrap()
                .unsqueeze(0)
                .unwrap()
        }
        let f2 = winograd::WinogradConv {
            u: &u2,
            o: 6,
            pad: 1,
            epi: None,
            up: None,
        };
        let f4 = winograd4::Winograd4Conv {
            u: &u4,
            o: 6,
            pad: 1,
            epi: None,
            up: None,
        };
        assert!(bits(conv3x3_winograd_f32(&x, &u2, 6, 1, None).unwrap()) == bits(direct(&f2, &x)));
        assert!(bits(conv3x3_winograd_f32(&x, &u4, 6, 1, None).unwrap()) == bits(direct(&f4, &x)));
        assert!(
            bits(direct(&f2, &x)) != bits(direct(&f4, &x)),
            "the two tiles round differently"
        );
        let up = upsample_bilinear2x(&low).unwrap();
        for u in [&u2, &u4] {
            let want = conv3x3_winograd_f32(&up, u, 6, 1, None).unwrap();
            let got = conv3x3_winograd_up2x_f32(&low, None, u, 6, 1, None).unwrap();
            assert!(
                bits(got) == bits(want),
                "{} positions, upsampled as read",
                u.len() / 24
            );
        }
        for len in [25 * 24, 16 * 24 - 1, 0] {
            let err = conv3x3_winograd_f32(&x, &vec![0.0; len], 6, 1, None)
                .unwrap_err()
                .to_string();
            assert!(err.contains("neither F(2x2)"), "{len}: {err}");
        }
    }

    /// The largest |a - b| (a float32, b the float64 reference) relative to max |b|.
    fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
        let a: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f64> = b.flatten_all().unwrap().to_vec1().unwrap();
        let scale = b.iter().fold(0f64, |m, v| m.max(v.abs()));
        a.iter()
            .zip(&b)
            .fold(0f64, |m, (&x, &y)| m.max((x as f64 - y).abs()))
            / scale
    }

    /// Asserts that the AMX result lies within `factor` times the float32 one's distance
    /// from the float64 `reference` (at least 1e-7 of it), printing both distances.
    fn assert_amx_as_close(what: &str, amx: &Tensor, f32: &Tensor, reference: &Tensor, factor: f64) {
        assert_eq!(amx.dims(), reference.dims(), "{what}");
        let (amx_err, f32_err) = (rel_err(amx, reference), rel_err(f32, reference));
        eprintln!("{what}: AMX {amx_err:.1e}, float32 {f32_err:.1e}");
        assert!(
            amx_err <= factor * f32_err.max(1e-7),
            "{what}: AMX {amx_err:e}, f32 {f32_err:e}"
        );
    }

    /// The float64 direct convolution of `x` by `w` (both float32), the reference.
    fn f64_conv(x: &Tensor, w: &Tensor, pad: usize, stride: usize) -> Tensor {
        let f64 = |t: &Tensor| t.to_dtype(DType::F64).unwrap();
        f64(x).conv2d(&f64(w), pad, stride, 1, 1).unwrap()
    }

    /// A tensor's values as bits, for bit-exact comparisons.
    fn bits(t: Tensor) -> Vec<u32> {
        let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
        v.into_iter().map(f32::to_bits).collect()
    }

    /// The AMX paths against float64 direct convolutions, as close as the float32 ones:
    /// Winograd (edge tiles, channel counts off the 16/32 blocks, one and several blocks)
    /// and 1x1 (column blocks with a tail).
    #[test]
    fn amx_convolutions_match_float64() {
        if !crate::amx::available() {
            eprintln!("AMX convolutions not exercised: {}", crate::amx::describe());
            return;
        }
        for (c, h, w, o, pad) in [
            (37, 9, 8, 40, 1),
            (64, 41, 23, 130, 1),
            (33, 6, 7, 32, 0),
            (260, 30, 34, 130, 1),
        ] {
            let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu)
                .unwrap()
                .relu()
                .unwrap();
            let wt = (Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap() / (9.0 * c as f64).sqrt())
                .unwrap();
            let reference = f64_conv(&x, &wt, pad, 1);
            let u = winograd_filter(&wt).unwrap();
            assert_amx_as_close(
                &format!("winograd {c}->{o} {h}x{w} pad {pad}"),
                &conv3x3_winograd_amx(&x, &WinogradAmxFilter::new(&u).unwrap(), pad, None).unwrap(),
                &conv3x3_winograd(&x, &u, pad, None).unwrap(),
                &reference,
                2.0,
            );

            let w1 =
                (Tensor::randn(0f32, 1., (o, c, 1, 1), &Device::Cpu).unwrap() / (c as f64).sqrt()).unwrap();
            let reference = f64_conv(&x, &w1, 0, 1);
            let flat: Vec<f32> = w1.flatten_all().unwrap().to_vec1().unwrap();
            let packed = crate::amx::PackedA::new(&flat, o, c, c);
            assert_amx_as_close(
                &format!("1x1 {c}->{o} {h}x{w}"),
                &conv1x1_amx(&x, &packed, None).unwrap(),
                &conv2d(&x, &w1, 1, 0).unwrap(),
                &reference,
                2.0,
            );
        }
    }

    /// The im2col convolution on AMX against float64, as close as the float32 one: 3x3
    /// stride 1 and 2, 1x1 stride 2, 7x7 stride 2 (the layers it serves), K over several
    /// 512-row chunks, one and several column blocks with tails.
    #[test]
    fn amx_im2col_convolution_matches_float64() {
        if !crate::amx::available() {
            eprintln!("AMX im2col convolution not exercised: {}", crate::amx::describe());
            return;
        }
        for (c, h, w, o, k, st, pad) in [
            (300, 9, 11, 40, 3, 1, 1),
            (64, 23, 30, 64, 3, 2, 1),
            (96, 13, 17, 128, 1, 2, 0),
            (3, 41, 37, 64, 7, 2, 3),
            (130, 5, 4, 33, 3, 1, 0),
        ] {
            let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu)
                .unwrap()
                .relu()
                .unwrap();
            let wt = (Tensor::randn(0f32, 1., (o, c, k, k), &Device::Cpu).unwrap()
                / ((k * k * c) as f64).sqrt())
            .unwrap();
            let reference = f64_conv(&x, &wt, pad, st);
            // The six part products of a k step round into one float32 accumulator, so over
            // long K the error grows about sqrt(6) times a float32 dot product's: measured
            // 0.6-3x the float32 path here (K = 147 to 2700). A wrong index or a lost chunk
            // gives errors of order 1.
            assert_amx_as_close(
                &format!("im2col {c}->{o} {k}x{k}/{st} pad {pad} at {h}x{w}"),
                &conv2d_amx(&x, &wt, st, pad, None).unwrap(),
                &conv2d(&x, &wt, st, pad).unwrap(),
                &reference,
                4.0,
            );
        }
    }

    /// The bias/BatchNorm/activation applied as the AMX convolutions' output is written
    /// (Winograd, 1x1, im2col) gives the same bits as the separate pass after it.
    #[test]
    fn amx_epilogue_matches_the_separate_pass() {
        if !crate::amx::available() {
            eprintln!("AMX epilogue not exercised: {}", crate::amx::describe());
            return;
        }
        let (c, o, h, w) = (40, 48, 13, 11);
        let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu).unwrap();
        let wt = (Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap() / 20.0).unwrap();
        let w1 = (Tensor::randn(0f32, 1., (o, c, 1, 1), &Device::Cpu).unwrap() / 6.0).unwrap();
        let f = WinogradAmxFilter::new(&winograd_filter(&wt).unwrap()).unwrap();
        let flat: Vec<f32> = w1.flatten_all().unwrap().to_vec1().unwrap();
        let packed = crate::amx::PackedA::new(&flat, o, c, c);
        let convs: [(&str, EpiConv); 3] = [
            (
                "Winograd",
                Box::new(|e| conv3x3_winograd_amx(&x, &f, 1, e).unwrap()),
            ),
            ("1x1", Box::new(|e| conv1x1_amx(&x, &packed, e).unwrap())),
            (
                "im2col 3x3/2",
                Box::new(|e| conv2d_amx(&x, &wt, 2, 1, e).unwrap()),
            ),
        ];
        assert_epilogue_matches_the_separate_pass(o, &convs);
    }

    /// A convolution that applies `Some(epilogue)` as it writes its output.
    type EpiConv<'a> = Box<dyn Fn(Option<&Epilogue>) -> Tensor + 'a>;

    /// Each of `convs` (O outputs) with the epilogue applied as it writes gives the bits of
    /// the separate [`channel_affine`] pass: bias + BatchNorm and bias alone, each activation.
    fn assert_epilogue_matches_the_separate_pass(o: usize, convs: &[(&str, EpiConv)]) {
        let v = |seed: f64| Tensor::randn(seed as f32, 1f32, o, &Device::Cpu).unwrap();
        let (b, a, t) = (
            v(0.0),
            v(1.0).reshape((1, o, 1, 1)).unwrap(),
            v(-1.0).reshape((1, o, 1, 1)).unwrap(),
        );
        for (name, conv) in convs {
            for act in [Act::None, Act::Relu, Act::Elu] {
                for (bias, scale, shift) in [(Some(&b), Some(&a), Some(&t)), (Some(&b), None, None)] {
                    let epi = Epilogue::new(bias, scale, shift, act).unwrap();
                    let apart = channel_affine(&conv(None), bias, scale, shift, act).unwrap();
                    assert!(bits(conv(Some(&epi))) == bits(apart), "{name} {act:?}");
                }
            }
        }
    }

    /// The float32 Winograd convolution's epilogue, applied as each output row is written
    /// (plain and upsampled-as-read input), gives the bits of the separate pass.
    #[test]
    fn winograd_epilogue_matches_the_separate_pass() {
        let (c, o, h, w) = (40, 48, 13, 11);
        let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu).unwrap();
        let low = Tensor::randn(0f32, 1., (2, c - 4, 7, 6), &Device::Cpu).unwrap();
        let extra = Tensor::randn(0f32, 1., (2, 4, 14, 12), &Device::Cpu).unwrap();
        let wt = (Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap() / 20.0).unwrap();
        let u = winograd_filter(&wt).unwrap();
        let convs: [(&str, EpiConv); 2] = [
            ("plain", Box::new(|e| conv3x3_winograd(&x, &u, 1, e).unwrap())),
            (
                "upsampled as read",
                Box::new(|e| conv3x3_winograd_up2x(&low, Some(&extra), &u, 1, e).unwrap()),
            ),
        ];
        assert_epilogue_matches_the_separate_pass(o, &convs);
    }

    /// The float32 ops that take their weights as a slice (mapped from a prepared file):
    /// the shifted k x k convolution (k 3 and 5, pad 1 and 2) and the 1x1 one; the epilogue
    /// gives the bits of the separate pass, and without it the shifted one gives the bits
    /// of `conv2d` on the weights tensor.
    #[test]
    fn slice_weight_convolutions_epilogue_matches_the_separate_pass() {
        let (c, o) = (12, 20);
        let x = Tensor::randn(0f32, 1., (2, c, 9, 14), &Device::Cpu).unwrap();
        let w3 = Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap();
        let w5 = Tensor::randn(0f32, 1., (o, c, 5, 5), &Device::Cpu).unwrap();
        let w1 = Tensor::randn(0f32, 1., (o, c, 1, 1), &Device::Cpu).unwrap();
        let (s3, s5, s1) = (flat(&w3), flat(&w5), flat(&w1));
        assert!(
            bits(conv2d_shifted_f32(&x, &s3, o, 3, 1, None).unwrap()) == bits(conv2d(&x, &w3, 1, 1).unwrap())
        );
        let convs: [(&str, EpiConv); 3] = [
            (
                "shifted 3x3",
                Box::new(|e| conv2d_shifted_f32(&x, &s3, o, 3, 1, e).unwrap()),
            ),
            (
                "shifted 5x5",
                Box::new(|e| conv2d_shifted_f32(&x, &s5, o, 5, 2, e).unwrap()),
            ),
            ("1x1", Box::new(|e| conv1x1_f32(&x, &s1, o, e).unwrap())),
        ];
        assert_epilogue_matches_the_separate_pass(o, &convs);
        // Weights of another size are an error, not a misread.
        let err = conv2d_shifted_f32(&x, &s3[1..], o, 3, 1, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("weights"), "{err}");
        let err = conv1x1_f32(&x, &s1[1..], o, None).unwrap_err().to_string();
        assert!(err.contains("weights"), "{err}");
    }

    /// The Winograd convolutions of an upsampled input with channels appended, read as
    /// they go, give the same bits as the convolution of the formed input, on all paths:
    /// odd sizes (the taps' edges), pad 0 and 1, one and many blocks, no appended channels.
    #[test]
    fn winograd_of_upsampled_input_matches_the_formed_input() {
        for (cl, ce, hl, wl, o, pad) in [
            (6, 4, 5, 7, 8, 1),
            (40, 0, 23, 9, 33, 1),
            (33, 3, 17, 30, 48, 0),
            (256, 4, 12, 35, 130, 1),
        ] {
            let low = Tensor::randn(0f32, 1., (2, cl, hl, wl), &Device::Cpu).unwrap();
            let extra = Tensor::randn(0f32, 1., (2, ce, 2 * hl, 2 * wl), &Device::Cpu).unwrap();
            let extra = (ce > 0).then_some(&extra);
            let up = upsample_bilinear2x(&low).unwrap();
            let formed = match extra {
                Some(e) => Tensor::cat(&[&up, e], 1).unwrap(),
                None => up,
            };
            let wt = (Tensor::randn(0f32, 1., (o, cl + ce, 3, 3), &Device::Cpu).unwrap() / 30.0).unwrap();
            let u = winograd_filter(&wt).unwrap();
            let case = format!("{cl}+{ce} channels at {hl}x{wl} -> {o}, pad {pad}");
            let want = conv3x3_winograd(&formed, &u, pad, None).unwrap();
            let got = conv3x3_winograd_up2x(&low, extra, &u, pad, None).unwrap();
            assert_eq!(got.dims(), want.dims(), "{case}");
            assert!(bits(got) == bits(want), "float32 path, {case}");
            let u4 = winograd4_filter(&wt).unwrap();
            let want = conv3x3_winograd(&formed, &u4, pad, None).unwrap();
            let got = conv3x3_winograd_up2x(&low, extra, &u4, pad, None).unwrap();
            assert!(bits(got) == bits(want), "float32 F(4x4), {case}");
            if crate::amx::available() {
                let f = WinogradAmxFilter::new(&u).unwrap();
                let want = conv3x3_winograd_amx(&formed, &f, pad, None).unwrap();
                let got = conv3x3_winograd_amx_up2x(&low, extra, &f, pad, None).unwrap();
                assert!(bits(got) == bits(want), "AMX path, {case}");
            }
        }
        // Appended channels of the wrong size are an error, not a misread.
        let low = Tensor::zeros((1, 4, 5, 6), DType::F32, &Device::Cpu).unwrap();
        let bad = Tensor::zeros((1, 2, 10, 11), DType::F32, &Device::Cpu).unwrap();
        let u = winograd_filter(&Tensor::zeros((3, 6, 3, 3), DType::F32, &Device::Cpu).unwrap()).unwrap();
        let err = conv3x3_winograd_up2x(&low, Some(&bad), &u, 1, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("appended channels"), "{err}");
    }

    #[test]
    fn conv2d_matches_candle() {
        use candle_core::DType;
        for (c, h, w, o, k, st, pad) in [
            (3, 13, 17, 5, 7, 2, 3),
            (4, 9, 8, 6, 3, 1, 1),
            (3, 6, 7, 4, 3, 1, 0),
            (2, 5, 9, 3, 5, 1, 2),
            (4, 9, 8, 6, 3, 2, 1),
            (5, 7, 6, 3, 1, 2, 0),
            (5, 7, 6, 3, 1, 1, 0),
        ] {
            let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu).unwrap();
            let wt = Tensor::randn(0f32, 1., (o, c, k, k), &Device::Cpu).unwrap();
            let a = conv2d(&x, &wt, st, pad).unwrap();
            let b = x.conv2d(&wt, pad, st, 1, 1).unwrap();
            assert_eq!(a.dims(), b.dims());
            let d = (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_dtype(DType::F32)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(d < 1e-4, "{c} {h} {w} {k} {st} {pad}: {d}");
        }
    }

    #[test]
    fn repeat_interleave_2d() {
        let x = t(&[1., 2., 3., 4.], (1, 1, 2, 2));
        let y = flat(&repeat_interleave2d(&x, 2).unwrap());
        assert_eq!(
            y,
            vec![1., 1., 2., 2., 1., 1., 2., 2., 3., 3., 4., 4., 3., 3., 4., 4.]
        );
    }
}
