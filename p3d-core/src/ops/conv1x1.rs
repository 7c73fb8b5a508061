//! 1x1 stride-1 convolutions on the float32 path (no AMX): one matrix product
//! `out = W (O x C) * x (C x H*W)` per image, computed in column blocks (output pixels)
//! that run in parallel, each block's bias/BatchNorm/activation applied while it is still
//! in cache. The weights are a plain slice, so they can be mapped from a prepared-weights
//! file (`crate::prepared`) instead of copied out of the checkpoint at load time.
//!
//! Before, these layers ran as candle's `broadcast_matmul` and then a separate pass over the
//! output for the epilogue; the products are the same `gemm` kernel's, 1.01-1.39x faster per
//! encoder layer this way (`examples/conv_bench.rs --1x1-only`).

use super::elementwise::{apply_block_epilogue, Epilogue};
use super::{chw_input, gemm_f32, stack_batch, SharedMut};
use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// 1x1 stride-1 convolution `(N, C, H, W) * (O, C, 1, 1)` (no bias): `w` the (O x C)
/// weights, row-major; then `epi` (bias, BatchNorm, activation) with the arithmetic of
/// [`super::channel_affine`] after the convolution. CPU, f32.
pub fn conv1x1_f32(x: &Tensor, w: &[f32], o: usize, epi: Option<&Epilogue>) -> Result<Tensor> {
    let n = x.dim(0)?;
    let outs = (0..n)
        .map(|b| {
            x.get(b)?
                .contiguous()?
                .apply_op1_no_bwd(&Conv1x1F32 { w, o, epi })
        })
        .collect::<Result<Vec<_>>>()?;
    stack_batch(outs)
}

struct Conv1x1F32<'a> {
    w: &'a [f32],
    o: usize,
    epi: Option<&'a Epilogue>,
}

/// Output columns per block for `c` input channels and `n` columns: the block's input
/// (C x cols floats) near 256 KiB, half of these machines' L2, and the blocks a multiple
/// of the threads, so that none waits for a last odd block (layer4's 252 columns: 2 or 8
/// blocks, not 1 or 3); at least 16 columns.
pub(super) fn block_cols(c: usize, n: usize, threads: usize) -> usize {
    let fit = ((64usize << 10) / c.max(1)).max(16);
    let threads = threads.max(1);
    let blocks = n.div_ceil(fit).div_ceil(threads) * threads;
    n.div_ceil(blocks).max(16)
}

impl CustomOp1 for Conv1x1F32<'_> {
    fn name(&self) -> &'static str {
        "p3d-conv1x1-f32"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = chw_input(s1, l1, "1x1 conv")?;
        let o = self.o;
        if self.w.len() != o * c {
            candle_core::bail!(
                "1x1 conv: {} weights for {o} outputs, input has {c} channels",
                self.w.len()
            );
        }
        let n = h * w;
        let nb = block_cols(c, n, rayon::current_num_threads());
        let mut out: Vec<f32> = Vec::with_capacity(o * n);
        let dst = SharedMut(out.as_mut_ptr());
        (0..n.div_ceil(nb)).into_par_iter().for_each(|bi| {
            let j0 = bi * nb;
            let cols = nb.min(n - j0);
            // SAFETY: lhs reads w[oi*c + ci], oi < o, ci < c (length checked above); rhs
            // reads x[ci*n + j0 + t], t < cols; dst writes out[oi*n + j0 + t], columns no
            // other block writes, inside the o*n capacity.
            unsafe {
                gemm_f32(
                    (o, cols, c),
                    dst.ptr().add(j0),
                    n,
                    self.w.as_ptr(),
                    c,
                    x.as_ptr().add(j0),
                    n,
                );
                apply_block_epilogue(self.epi, dst, (o, n), j0, cols);
            }
        });
        // SAFETY: the blocks cover all n columns of all o rows.
        unsafe { out.set_len(o * n) };
        Ok((CpuStorage::F32(out), Shape::from((o, h, w))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn randn(shape: &[usize], seed: u64) -> Tensor {
        let n: usize = shape.iter().product();
        let mut s = seed;
        let v: Vec<f32> = (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
            })
            .collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    /// Against a float64 product, over sizes whose columns split into partial blocks and
    /// batches of two; within float32 rounding of the sum of |terms|.
    #[test]
    fn matches_a_float64_product() {
        for &(n, c, o, h, w) in &[
            (2, 3, 5, 7, 9),
            (1, 64, 256, 27, 35),
            (1, 2048, 20, 3, 5),
            (2, 17, 33, 1, 1),
        ] {
            let x = randn(&[n, c, h, w], 1 + c as u64);
            let wt = randn(&[o, c], 2 + o as u64);
            let got = conv1x1_f32(&x, &wt.flatten_all().unwrap().to_vec1().unwrap(), o, None).unwrap();
            assert_eq!(got.dims(), &[n, o, h, w]);
            let got: Vec<f32> = got.flatten_all().unwrap().to_vec1().unwrap();
            let xs: Vec<f32> = x.flatten_all().unwrap().to_vec1().unwrap();
            let ws: Vec<f32> = wt.flatten_all().unwrap().to_vec1().unwrap();
            let hw = h * w;
            let mut worst = 0f64;
            for b in 0..n {
                for oi in 0..o {
                    for j in 0..hw {
                        let (mut sum, mut mag) = (0f64, 0f64);
                        for ci in 0..c {
                            let t = ws[oi * c + ci] as f64 * xs[(b * c + ci) * hw + j] as f64;
                            sum += t;
                            mag += t.abs();
                        }
                        let err = (got[(b * o + oi) * hw + j] as f64 - sum).abs() / mag.max(1e-30);
                        worst = worst.max(err);
                    }
                }
            }
            assert!(worst < 1e-6, "{n}x{c}x{h}x{w} -> {o}: relative error {worst:e}");
        }
    }

    /// The epilogue applied per block gives the bits of a separate pass after the product.
    #[test]
    fn epilogue_gives_the_bits_of_a_separate_pass() {
        let (c, o, h, w) = (40, 24, 13, 29);
        let x = randn(&[1, c, h, w], 7);
        let ws: Vec<f32> = randn(&[o, c], 8).flatten_all().unwrap().to_vec1().unwrap();
        let (b, s, t) = (randn(&[o], 9), randn(&[o], 10), randn(&[o], 11));
        let epi = Epilogue::new(Some(&b), Some(&s), Some(&t), crate::ops::Act::Relu).unwrap();
        let fused = conv1x1_f32(&x, &ws, o, Some(&epi)).unwrap();
        let plain = conv1x1_f32(&x, &ws, o, None).unwrap();
        let apart =
            crate::ops::channel_affine(&plain, Some(&b), Some(&s), Some(&t), crate::ops::Act::Relu).unwrap();
        let bits = |t: &Tensor| -> Vec<u32> {
            t.flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
                .iter()
                .map(|v| v.to_bits())
                .collect()
        };
        assert_eq!(bits(&fused), bits(&apart));
    }

    /// The encoder's 1x1 layers at 426x560 (1/4 to 1/32), on 2 and 3 threads: blocks of
    /// at most ~256 KiB of input, shared among the threads within 10%; tiny inputs, one block.
    #[test]
    fn blocks_fit_the_cache_and_divide_among_the_threads() {
        for &(h, w) in &[(107, 140), (54, 70), (27, 35), (14, 18)] {
            for c in [64, 256, 512, 1024, 2048] {
                for threads in [2, 3] {
                    let n = h * w;
                    let nb = block_cols(c, n, threads);
                    let blocks = n.div_ceil(nb);
                    assert!(c * nb <= (64 << 10) || nb == 16, "c {c} n {n}: {nb} columns");
                    // The busiest thread's columns against an even share.
                    let busiest = blocks.div_ceil(threads) * nb;
                    let excess = (busiest * threads) as f64 / n as f64;
                    assert!(excess <= 1.1, "c {c} n {n} on {threads}: {blocks} blocks of {nb}");
                }
            }
        }
        assert_eq!(block_cols(2048, 252, 2), 32, "8 blocks of layer4's 252 columns");
        assert_eq!(block_cols(3, 5, 4), 16, "one block");
    }
}
