//! The direct convolution, for the layers off Winograd and off AMX: stride 1 as k*k
//! accumulated matrix products over shifted views of the padded input (no im2col matrix),
//! other strides as im2col in row chunks (~16 MiB each) and one matrix product per chunk,
//! 1x1 stride 1 as one matrix product. It replaces candle's generic `conv2d`, several times
//! slower on this network's large 3x3 layers, on CPU/f32; elsewhere it defers to it.

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::elementwise::Epilogue;
use super::{chw_input, stack_batch, with_f32_slice};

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

/// Stride-1 square-kernel convolution `(N, C, H, W) * (O, C, k, k)` (no bias) of
/// [`conv2d`] on CPU/f32, `w` the weights row-major (so they may be mapped from a prepared
/// file), then `epi` with the arithmetic of [`channel_affine`](crate::ops::channel_affine) after it.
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

#[cfg(test)]
mod tests {
    use super::super::testutil::*;
    use super::*;
    use crate::ops::conv1x1_f32;
    use candle_core::Device;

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
}
