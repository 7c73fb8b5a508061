//! Convolutions whose matrix products run on AMX ([`crate::amx`]) without a Winograd
//! transform: the 1x1 convolutions (weights packed at load time) and any other kernel by
//! im2col formed block by block (weights split as they are used).
//!
//! They replace float32 `gemm` products (candle's matrix product, [`super::conv1x1_f32`],
//! the direct convolution) where the CPU has AMX: 1.5-2.9x per 1x1 layer from 1/2 to 1/32
//! resolution on 2 threads (`examples/conv_bench.rs`), and for the decoder's bottleneck and
//! the encoder's stride-2 layers 82 ms instead of 159 ms per 426x560 forward (`P3D_PROFILE`).

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::elementwise::{apply_block_epilogue, Epilogue};
use super::{chw_input, f32_slice, stack_batch, SharedMut};

/// A 1x1 convolution's (O, C, 1, 1) weights packed for [`conv1x1_amx`], read in place
/// from the tensor's storage (no row vectors or flat copy on the way).
pub fn amx_1x1_weights(w: &Tensor) -> Result<crate::amx::PackedA> {
    let (o, c, kh, kw) = w.dims4()?;
    if (kh, kw) != (1, 1) {
        candle_core::bail!("amx_1x1_weights: expected 1x1 weights, got {kh}x{kw}");
    }
    let w = w.contiguous()?;
    let (storage, layout) = w.storage_and_layout();
    let a = match &*storage {
        candle_core::Storage::Cpu(cpu) => f32_slice(cpu, layout, "1x1 weights")?,
        _ => candle_core::bail!("amx_1x1_weights: CPU weights expected"),
    };
    Ok(crate::amx::PackedA::new(a, o, c, c))
}

/// A 1x1 stride-1 convolution of one (C, H, W) image as one AMX product, (O x C) x
/// (C x HW), in column blocks that run in parallel.
struct Conv1x1Amx<'a> {
    w: &'a crate::amx::PackedA,
    epi: Option<&'a Epilogue>,
}

impl CustomOp1 for Conv1x1Amx<'_> {
    fn name(&self) -> &'static str {
        "p3d-conv1x1-amx"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = chw_input(s1, l1, "1x1 conv")?;
        if self.w.cols() != c {
            candle_core::bail!("1x1 conv: weights for {} channels, input has {c}", self.w.cols());
        }
        let (o, n) = (self.w.rows(), h * w);
        // Column blocks whose packed operand (6 bytes per element) stays near 1 MiB, in L2.
        let nb = ((1usize << 20) / (6 * c)).max(32) / 32 * 32;
        let nblocks = n.div_ceil(nb);
        let mut out: Vec<f32> = Vec::with_capacity(o * n);
        let dst = SharedMut(out.as_mut_ptr());
        thread_local! {
            static PACKED: std::cell::RefCell<crate::amx::PackedB> = std::cell::RefCell::default();
        }
        (0..nblocks).into_par_iter().for_each(|bi| {
            PACKED.with_borrow_mut(|packed| {
                let j0 = bi * nb;
                let cols = nb.min(n - j0);
                // SAFETY: reads x rows 0..c, columns j0..j0+cols (stride n); writes out rows
                // 0..o, the same columns, which no other block writes; AMX is available (the
                // packed weights exist only then).
                unsafe {
                    packed.reshape(c, cols);
                    packed.pack(x.as_ptr().add(j0), n);
                    crate::amx::gemm(self.w, packed, dst.ptr().add(j0), n);
                    apply_block_epilogue(self.epi, dst, (o, n), j0, cols);
                }
            })
        });
        // SAFETY: the blocks cover all n columns of all o rows.
        unsafe { out.set_len(o * n) };
        Ok((CpuStorage::F32(out), Shape::from((o, h, w))))
    }
}

/// A convolution of one (C, H, W) image by (O, C, k, k) float32 weights (any k, stride and
/// padding) with its products on AMX, in column blocks (output pixels) that run in
/// parallel. Per block and per chunk of the K = C k k im2col rows, the chunk's rows are
/// formed and packed (never the whole column matrix), the weights' chunk is split and
/// packed, and the product is accumulated onto the block. The weights stay float32 (2/3 of
/// the memory of packed ones): at these layers (the decoder's bottleneck at 1/32, the
/// encoder's stride-2 convolutions) splitting them per block costs less than the memory.
struct ConvAmx<'a> {
    w: &'a [f32],
    o: usize,
    k: usize,
    stride: usize,
    pad: usize,
    epi: Option<&'a Epilogue>,
}

/// Per-thread buffers of [`ConvAmx`].
#[derive(Default)]
struct ConvAmxScratch {
    a: Option<crate::amx::PackedA>,
    b: crate::amx::PackedB,
    rows: Vec<f32>,
}

impl ConvAmx<'_> {
    /// Im2col row `kr` (input channel, kernel row, kernel column) for the output pixels
    /// `j0..j0 + dst.len()` (row-major over the (oh, ow) output) into `dst`.
    fn im2col_row(
        &self,
        x: &[f32],
        (h, w): (usize, usize),
        ow: usize,
        kr: usize,
        j0: usize,
        dst: &mut [f32],
    ) {
        let (k, st, p) = (self.k, self.stride, self.pad);
        let (ci, t) = (kr / (k * k), kr % (k * k));
        let (dy, dx) = (t / k, t % k);
        let src = &x[ci * h * w..(ci + 1) * h * w];
        // Output columns whose input column ox * st + dx - p lies in the image.
        let lo = p.saturating_sub(dx).div_ceil(st).min(ow);
        let hi = (w + p).saturating_sub(dx).div_ceil(st).clamp(lo, ow);
        let end = j0 + dst.len();
        let mut j = j0;
        while j < end {
            let (oy, ox0) = (j / ow, j % ow);
            let ox1 = ow.min(ox0 + end - j);
            let d = &mut dst[j - j0..j - j0 + (ox1 - ox0)];
            let iy = (oy * st + dy) as isize - p as isize;
            if iy < 0 || iy >= h as isize {
                d.fill(0.0);
            } else {
                let srow = &src[iy as usize * w..(iy as usize + 1) * w];
                let (a, b) = (lo.clamp(ox0, ox1), hi.clamp(ox0, ox1));
                d[..a - ox0].fill(0.0);
                d[b - ox0..].fill(0.0);
                let d = &mut d[a - ox0..b - ox0];
                if st == 1 {
                    let x0 = a + dx - p;
                    d.copy_from_slice(&srow[x0..x0 + d.len()]);
                } else {
                    for (v, ox) in d.iter_mut().zip(a..b) {
                        *v = srow[ox * st + dx - p];
                    }
                }
            }
            j += ox1 - ox0;
        }
    }
}

impl CustomOp1 for ConvAmx<'_> {
    fn name(&self) -> &'static str {
        "p3d-conv-amx"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = chw_input(s1, l1, "AMX conv")?;
        let (k, st, p, o) = (self.k, self.stride, self.pad, self.o);
        let kk = c * k * k;
        if self.w.len() != o * kk {
            candle_core::bail!("AMX conv: {} weights for {o} x {c} x {k} x {k}", self.w.len());
        }
        if h + 2 * p < k || w + 2 * p < k || st == 0 {
            candle_core::bail!("AMX conv: input {h}x{w} too small for a {k}x{k} kernel (padding {p})");
        }
        let (oh, ow) = ((h + 2 * p - k) / st + 1, (w + 2 * p - k) / st + 1);
        let n = oh * ow;
        // Chunks of 512 im2col rows; column blocks whose packed chunk (6 bytes per element)
        // stays near 1 MiB, in L2, and at least one block per thread.
        let kc = kk.min(512);
        let threads = rayon::current_num_threads().max(1);
        let nb = ((1usize << 20) / (6 * kc)).max(32) / 32 * 32;
        let nb = nb.min(n.div_ceil(threads).div_ceil(32) * 32).max(32);
        let nblocks = n.div_ceil(nb);
        let mut out: Vec<f32> = Vec::with_capacity(o * n);
        let dst = SharedMut(out.as_mut_ptr());
        thread_local! {
            static SCRATCH: std::cell::RefCell<ConvAmxScratch> = std::cell::RefCell::default();
        }
        (0..nblocks).into_par_iter().for_each(|bi| {
            SCRATCH.with_borrow_mut(|s| {
                let j0 = bi * nb;
                let cols = nb.min(n - j0);
                s.rows.resize(2 * cols, 0.0);
                for k0 in (0..kk).step_by(kc) {
                    let k1 = (k0 + kc).min(kk);
                    let a = match &mut s.a {
                        Some(a) => {
                            a.repack(&self.w[k0..], o, k1 - k0, kk);
                            a
                        }
                        None => {
                            s.a.insert(crate::amx::PackedA::new(&self.w[k0..], o, k1 - k0, kk))
                        }
                    };
                    s.b.reshape(k1 - k0, cols);
                    for pair in 0..s.b.pairs() {
                        let (r0, r1) = s.rows.split_at_mut(cols);
                        let row = |i: usize, r: &mut [f32]| {
                            let kr = k0 + 2 * pair + i;
                            (kr < k1).then(|| {
                                self.im2col_row(x, (h, w), ow, kr, j0, r);
                                r.as_ptr()
                            })
                        };
                        let (p0, p1) = (row(0, r0), row(1, r1));
                        // SAFETY: each row holds `cols` floats; AMX is available (this op is
                        // chosen only then).
                        unsafe { s.b.set_pair(pair, p0, p1) };
                    }
                    // SAFETY: writes (and, after the first chunk, reads) out rows 0..o,
                    // columns j0..j0+cols (stride n), which only this block touches; the first
                    // chunk writes the whole block.
                    unsafe {
                        if k0 == 0 {
                            crate::amx::gemm(a, &s.b, dst.ptr().add(j0), n);
                        } else {
                            crate::amx::gemm_acc(a, &s.b, dst.ptr().add(j0), n);
                        }
                    }
                }
                // SAFETY: the block's columns of all o rows, written above.
                unsafe { apply_block_epilogue(self.epi, dst, (o, n), j0, cols) };
            })
        });
        // SAFETY: the blocks cover all n columns of all o rows.
        unsafe { out.set_len(o * n) };
        Ok((CpuStorage::F32(out), Shape::from((o, oh, ow))))
    }
}

/// Square-kernel convolution `(N, C, H, W) * (O, C, k, k)` (no bias), any stride and
/// padding, with its matrix products on AMX (`ConvAmx`), then `epi` (bias, BatchNorm,
/// activation: [`Epilogue`]) as each block is done. CPU, f32; requires
/// [`crate::amx::available`].
pub fn conv2d_amx(
    x: &Tensor,
    w: &Tensor,
    stride: usize,
    padding: usize,
    epi: Option<&Epilogue>,
) -> Result<Tensor> {
    let (o, c, kh, kw) = w.dims4()?;
    if kh != kw || x.dim(1)? != c {
        candle_core::bail!("conv2d_amx: weights {:?} for input {:?}", w.dims(), x.dims());
    }
    if !crate::amx::available() {
        candle_core::bail!("conv2d_amx: {}", crate::amx::describe());
    }
    let w = w.to_dtype(DType::F32)?.contiguous()?;
    let (storage, layout) = w.storage_and_layout();
    let ws = match &*storage {
        candle_core::Storage::Cpu(cpu) => f32_slice(cpu, layout, "AMX conv weights")?,
        _ => candle_core::bail!("conv2d_amx: CPU weights expected"),
    };
    let op = ConvAmx {
        w: ws,
        o,
        k: kh,
        stride,
        pad: padding,
        epi,
    };
    let outs = (0..x.dim(0)?)
        .map(|b| x.get(b)?.contiguous()?.apply_op1_no_bwd(&op))
        .collect::<Result<Vec<_>>>()?;
    stack_batch(outs)
}

/// 1x1 stride-1 convolution `(N, C, H, W) * (O, C, 1, 1)` (no bias) on AMX, `w` the packed
/// (O x C) weights, then `epi` as in [`conv2d_amx`].
pub fn conv1x1_amx(x: &Tensor, w: &crate::amx::PackedA, epi: Option<&Epilogue>) -> Result<Tensor> {
    let n = x.dim(0)?;
    let outs = (0..n)
        .map(|b| x.get(b)?.contiguous()?.apply_op1_no_bwd(&Conv1x1Amx { w, epi }))
        .collect::<Result<Vec<_>>>()?;
    stack_batch(outs)
}

#[cfg(test)]
mod tests {
    use super::super::testutil::*;
    use crate::ops::*;
    use candle_core::{Device, Tensor};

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
}
