//! What the two Winograd tiles share: the convolution's input, a (C, H, W) image or one
//! formed as it is read ([`ConvInput::Up2x`]: an upsampled image with channels appended,
//! never formed whole), the per-image driver, the choice of tile rows per block, and the
//! float32 products of one block, one `gemm` per transformed position.

use candle_core::{DType, Result, Tensor};

use super::super::resample::{bilinear_blend, bilinear_row_x, bilinear_taps, Tap};
use super::super::{f32_slice, gemm_f32, stack_batch, with_f32_slice};

/// `f(weights, O, C)` of (O, C, 3, 3) weights on the CPU, as float32 (the filter
/// transforms' input).
pub(super) fn with_3x3_weights<R>(
    w: &Tensor,
    what: &str,
    f: impl FnOnce(&[f32], usize, usize) -> Result<R>,
) -> Result<R> {
    let (o, c, kh, kw) = w.dims4()?;
    if (kh, kw) != (3, 3) {
        candle_core::bail!("{what}: expected 3x3 weights, got {kh}x{kw}");
    }
    let w = w.to_dtype(DType::F32)?.contiguous()?;
    with_f32_slice(&w, |g| f(g, o, c))
}

/// A Winograd op whose tensor operand is `low` of [`ConvInput::Up2x`]: the channels
/// appended after the upsampled ones (`extra`, `channels` x 2H x 2W; may be none).
#[derive(Clone, Copy)]
pub(super) struct Up2x<'a> {
    extra: &'a [f32],
    channels: usize,
}

/// The op's input: the tensor operand itself, or (`up`) the upsampled image with `extra`
/// appended, with its (C, H, W); runs `f` on it.
pub(super) fn with_conv_input<T>(
    x: &[f32],
    (c, h, w): (usize, usize, usize),
    up: Option<Up2x>,
    f: impl FnOnce(ConvInput, usize, usize, usize) -> Result<T>,
) -> Result<T> {
    let Some(up) = up else {
        return f(ConvInput::Plain(x), c, h, w);
    };
    let (oh, ow) = (2 * h, 2 * w);
    if up.extra.len() != up.channels * oh * ow {
        candle_core::bail!(
            "winograd conv: {} appended values for {} channels of {oh}x{ow}",
            up.extra.len(),
            up.channels
        );
    }
    let (ty, tx) = (bilinear_taps(h, oh), bilinear_taps(w, ow));
    let input = ConvInput::Up2x {
        low: x,
        cl: c,
        hl: h,
        wl: w,
        ty: &ty,
        tx: &tx,
        extra: up.extra,
    };
    f(input, c + up.channels, oh, ow)
}

/// What a Winograd convolution reads: a (C, H, W) image, or one formed as it is read.
#[derive(Clone, Copy)]
pub(super) enum ConvInput<'a> {
    Plain(&'a [f32]),
    /// `cat([upsample_bilinear2x(low), extra], 1)`, `low` (CL, H/2, W/2) and `extra`
    /// (C - CL, H, W), never formed: each block interpolates the rows it reads, one channel
    /// at a time, with the upsampling op's arithmetic (so the same values). The decoder's
    /// 1/2-resolution inputs (61 MB each at 426x560) then exist only a few rows at a time.
    Up2x {
        low: &'a [f32],
        /// `low`'s (CL, H/2, W/2).
        cl: usize,
        hl: usize,
        wl: usize,
        ty: &'a [Tap],
        tx: &'a [Tap],
        extra: &'a [f32],
    },
}

impl ConvInput<'_> {
    /// Rows `y0..y1` (inside the h x w image) of channel `ci`, as a slice whose first row
    /// is image row `.1`.
    pub(super) fn rows<'b>(
        &'b self,
        ci: usize,
        (h, w): (usize, usize),
        (y0, y1): (usize, usize),
        up: &'b mut Vec<f32>,
        up_x: &mut Vec<f32>,
    ) -> (&'b [f32], usize) {
        match *self {
            ConvInput::Plain(x) => (&x[ci * h * w..(ci + 1) * h * w], 0),
            ConvInput::Up2x { extra, cl, .. } if ci >= cl => {
                (&extra[(ci - cl) * h * w..(ci - cl + 1) * h * w], 0)
            }
            ConvInput::Up2x {
                low, hl, wl, ty, tx, ..
            } => {
                if y0 >= y1 {
                    return (&[], y0);
                }
                let src = &low[ci * hl * wl..(ci + 1) * hl * wl];
                // The input rows that output rows y0..y1 blend (the taps rise with y).
                let (l0, l1) = (ty[y0].0, ty[y1 - 1].1 + 1);
                up_x.resize((l1 - l0) * w, 0.0);
                for (l, r) in (l0..l1).zip(up_x.chunks_exact_mut(w)) {
                    bilinear_row_x(&src[l * wl..(l + 1) * wl], tx, r);
                }
                up.resize((y1 - y0) * w, 0.0);
                for (row, &(a, b, wa, wb)) in up.chunks_exact_mut(w).zip(&ty[y0..y1]) {
                    for (o, v) in row
                        .iter_mut()
                        .zip(bilinear_blend(up_x, w, (a - l0, b - l0, wa, wb)))
                    {
                        *o = v;
                    }
                }
                (&up[..], y0)
            }
        }
    }
}

/// Tile rows per block of a float32 Winograd convolution with `th` x `tw` tiles and
/// `floats` values of transformed input and products per tile (positions x (C + O)). A
/// block's values should stay within ~8 MiB, and two more things decide the wall time:
/// the threads' share of blocks (4 blocks of 4, 4, 4 and 2 rows on 2 threads leave one
/// idle for a seventh of the time) and the tiles per block, the rows of `gemm`'s kernel
/// (computed in panels of 8 or 16: 105 tiles cost 112). So of the counts that fit, the one
/// with the least of both (the largest on a tie).
pub(super) fn block_rows(th: usize, tw: usize, floats: usize, threads: usize) -> usize {
    let fit = ((2usize << 20) / (floats * tw).max(1)).clamp(1, th.max(1));
    let cost = |r: usize| {
        let slowest = th.div_ceil(r).div_ceil(threads) * r;
        let tiles = r * tw;
        (slowest * tiles.next_multiple_of(8)) as f64 / tiles.max(1) as f64
    };
    (1..=fit)
        .min_by(|&a, &b| cost(a).total_cmp(&cost(b)).then(b.cmp(&a)))
        .unwrap_or(1)
}

/// The float32 path's matrix products, one per transformed position xi: M[xi] = U[xi]
/// (O x C) * V[xi] (C x nt), for `u` (positions, O, C), `v` (positions, C, nt) and `m`
/// (positions, O, nt), on this thread.
pub(super) fn position_products(u: &[f32], v: &[f32], m: &mut [f32], o: usize, c: usize, nt: usize) {
    let positions = u.len() / (o * c).max(1);
    assert!(u.len() == positions * o * c && v.len() >= positions * c * nt && m.len() >= positions * o * nt);
    for xi in 0..positions {
        // SAFETY: lhs reads u[xi*o*c + oi*c + ci], oi < o, ci < c; rhs reads
        // v[xi*c*nt + ci*nt + t], t < nt; dst writes m[xi*o*nt + oi*nt + t]: inside the
        // slices (asserted above).
        unsafe {
            gemm_f32(
                (o, nt, c),
                m.as_mut_ptr().add(xi * o * nt),
                nt,
                u.as_ptr().add(xi * o * c),
                c,
                v.as_ptr().add(xi * c * nt),
                nt,
            );
        }
    }
}

/// Runs a Winograd op on each image of the batch `x` (contiguous, (C, H, W)) and stacks
/// the results. `up`: the op reads `x` upsampled, with image b of `extra` appended
/// (`Some(None)`: nothing appended).
pub(super) fn per_image(
    x: &Tensor,
    up: Option<Option<&Tensor>>,
    op: impl Fn(&Tensor, Option<Up2x>) -> Result<Tensor>,
) -> Result<Tensor> {
    let n = x.dim(0)?;
    let outs = (0..n)
        .map(|b| {
            let xb = x.get(b)?.contiguous()?;
            match up {
                None => op(&xb, None),
                Some(None) => op(
                    &xb,
                    Some(Up2x {
                        extra: &[],
                        channels: 0,
                    }),
                ),
                Some(Some(e)) => {
                    let (_, _, h, w) = x.dims4()?;
                    let eb = e.get(b)?.to_dtype(DType::F32)?.contiguous()?;
                    let channels = match eb.dims() {
                        &[ce, eh, ew] if (eh, ew) == (2 * h, 2 * w) => ce,
                        d => candle_core::bail!(
                            "winograd conv: appended channels {d:?} for a {h}x{w} input upsampled x2"
                        ),
                    };
                    let (storage, layout) = eb.storage_and_layout();
                    let extra = match &*storage {
                        candle_core::Storage::Cpu(cpu) => f32_slice(cpu, layout, "appended channels")?,
                        _ => candle_core::bail!("winograd conv: appended channels must be on the CPU"),
                    };
                    op(&xb, Some(Up2x { extra, channels }))
                }
            }
        })
        .collect::<Result<Vec<_>>>()?;
    stack_batch(outs)
}

#[cfg(test)]
mod tests {
    use super::block_rows;

    /// The blocks share the rows evenly between the threads and keep the tiles per block
    /// on `gemm`'s panels where the budget allows: the encoder's 27x35 layers (14 tile rows
    /// of 18) were cut 4, 4, 4, 2 (8 rows on one thread, 6 on the other), now 7, 7.
    #[test]
    fn blocks_share_the_rows_evenly() {
        assert_eq!(block_rows(14, 18, 16 * 512, 2), 7);
        // F(4x4) at 107x140 (27 tile rows of 35): 2 rows, 70 tiles (72 computed), 14 blocks.
        assert_eq!(block_rows(27, 35, 36 * 512, 2), 2);
        for th in 1..40 {
            for tw in [1, 3, 18, 35, 70, 140] {
                for threads in [1, 2, 3, 16] {
                    let r = block_rows(th, tw, 16 * 390, threads);
                    assert!((1..=th).contains(&r), "{th} {tw} {threads}: {r}");
                    assert!(
                        r == 1 || r * tw * 16 * 390 <= 2 << 20,
                        "{th} {tw} {threads}: {r} over budget"
                    );
                }
            }
        }
    }
}
