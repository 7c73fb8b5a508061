//! Resampling with PyTorch's exact index arithmetic, which candle's own ops do not
//! reproduce: `grid_sample` (bilinear, `align_corners=True`, zeros or border padding; candle
//! has none), the legacy nearest resize of `F.interpolate(x, size)`, the
//! `align_corners=True` bilinear upsampling of `nn.Upsample`, and `repeat_interleave` on both
//! spatial axes. Each is a candle custom op with a CPU kernel on `f32`, run in parallel: at
//! 352x1216 the bilinear x2 upsamplings went from 0.20 s to 0.10-0.15 s and grid_sample from
//! 0.05 s to 0.025-0.036 s when they stopped running on one thread (`BENCHMARKS.md`). On
//! another device the operands go through the CPU.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::{dims4, f32_slice, on_cpu, SharedMut};

/// What `grid_sample` returns for sample points outside the input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// Out-of-range corner pixels contribute zero (`padding_mode="zeros"`).
    Zeros,
    /// Sample coordinates are clamped into the image first (`padding_mode="border"`).
    Border,
}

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
///
/// ```rust
/// use p3d_core::ops::{grid_sample, Padding};
/// use p3d_core::{Device, Tensor};
///
/// // A 2x2 image sampled at its centre (the mean of the 4 pixels) and its top-left corner.
/// let x = Tensor::new(&[[[[1f32, 2.], [3., 4.]]]], &Device::Cpu)?;
/// let grid = Tensor::new(&[[[[0f32, 0.], [-1., -1.]]]], &Device::Cpu)?; // (1, 1, 2, 2), x first
/// let y = grid_sample(&x, &grid, Padding::Zeros)?;
/// assert_eq!(y.flatten_all()?.to_vec1::<f32>()?, [2.5, 1.]);
/// # Ok::<(), candle_core::Error>(())
/// ```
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
///
/// ```rust
/// use p3d_core::ops::{nearest_source_index, resize_nearest};
/// use p3d_core::{Device, Tensor};
///
/// // One row of 5 pixels resized to 3: sources floor(d * 5/3) = 0, 1, 3.
/// let x = Tensor::new(&[[[[10f32, 11., 12., 13., 14.]]]], &Device::Cpu)?;
/// let y = resize_nearest(&x, 1, 3)?;
/// assert_eq!(y.flatten_all()?.to_vec1::<f32>()?, [10., 11., 13.]);
/// assert_eq!((0..3).map(|d| nearest_source_index(d, 5, 3)).collect::<Vec<_>>(), [0, 1, 3]);
/// # Ok::<(), candle_core::Error>(())
/// ```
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

struct UpsampleBilinear {
    out_h: usize,
    out_w: usize,
    /// The output rows formed (all: `0..out_h`).
    rows: std::ops::Range<usize>,
}

/// One output index's two source indices and their weights.
pub(super) type Tap = (usize, usize, f32, f32);

/// Source indices and weights of `upsample_bilinear2d(align_corners=True)` along one axis,
/// computed in `f32` as PyTorch's CPU kernel does.
pub(super) fn bilinear_taps(in_size: usize, out_size: usize) -> Vec<Tap> {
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
pub(super) fn bilinear_row_x(r: &[f32], tx: &[Tap], out: &mut [f32]) {
    for (o, &(x0, x1, wx0, wx1)) in out.iter_mut().zip(tx) {
        *o = wx0 * r[x0] + wx1 * r[x1];
    }
}

/// One output row, `wy0 * a + wy1 * b`, from rows `y0` and `y1` of `rows_x` (rows of `ow`
/// values interpolated along x, row 0 being input row 0): PyTorch's expression.
#[inline(always)]
pub(super) fn bilinear_blend(
    rows_x: &[f32],
    ow: usize,
    (y0, y1, wy0, wy1): Tap,
) -> impl Iterator<Item = f32> + '_ {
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

#[cfg(test)]
mod tests {
    use super::super::testutil::flat;
    use super::*;
    use candle_core::Device;

    fn t(v: &[f32], shape: (usize, usize, usize, usize)) -> Tensor {
        Tensor::from_slice(v, shape, &Device::Cpu).unwrap()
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
    fn repeat_interleave_2d() {
        let x = t(&[1., 2., 3., 4.], (1, 1, 2, 2));
        let y = flat(&repeat_interleave2d(&x, 2).unwrap());
        assert_eq!(
            y,
            vec![1., 1., 2., 2., 1., 1., 2., 2., 3., 3., 4., 4., 3., 3., 4., 4.]
        );
    }
}
