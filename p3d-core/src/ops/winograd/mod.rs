//! Stride-1 3x3 convolutions by Winograd's minimal filtering, in place of candle's `conv2d`
//! and of this crate's direct convolution for every stride-1 3x3 layer but the decoder's
//! bottleneck. F(2x2,3x3) ([`f2x2`], products on float32 `gemm` or on AMX) does 4
//! multiplications per output instead of 9: moving the encoder's stride-1 3x3 layers from
//! the direct (shifted) products to it took them from 0.29 s to 0.13 s per 426x560 forward
//! (`BENCHMARKS.md`). F(4x4,3x3) ([`f4x4`], float32 products) does 2.25, 1.4-1.7x faster
//! than F(2x2) on a 256->256 layer at 107x140 (`examples/conv_bench.rs`), and is used only
//! where its larger rounding is affordable.
//!
//! Here: the entry points, which pick the tile from the filter's size (16 or 36
//! positions); [`common`] holds what both tiles share (the input, formed as it is read,
//! the blocking, the per-position products).

mod common;
mod f2x2;
mod f4x4;
#[cfg(test)]
mod tests;

use candle_core::{Result, Tensor};

use super::elementwise::Epilogue;
use super::with_f32_slice;
use common::per_image;
use f2x2::WinogradConv;
pub use f2x2::{conv3x3_winograd_amx, conv3x3_winograd_amx_up2x, winograd_filter, WinogradAmxFilter};
pub use f4x4::winograd4_filter;

/// Whether the stride-1 3x3 convolutions use Winograd F(2x2,3x3) (the default on CPU/f32).
/// `P3D_CONV3X3=direct` in the environment selects the direct convolution instead (read
/// once, when the first model is built).
pub fn winograd_enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("P3D_CONV3X3").map_or(true, |v| v != "direct"))
}

/// Stride-1 3x3 convolution `(N, C, H, W) * (O, C, 3, 3)` by Winograd, `u` being
/// [`winograd_filter`] (16, O, C) of the weights for F(2x2,3x3) or
/// [`winograd4_filter`] (36, O, C) for F(4x4,3x3): the tile is the filter's. `epi`
/// (bias, BatchNorm, activation) is applied to each output row as it is written, as
/// [`conv3x3_winograd_amx`]. CPU, f32.
pub fn conv3x3_winograd(x: &Tensor, u: &Tensor, padding: usize, epi: Option<&Epilogue>) -> Result<Tensor> {
    with_filter(u, |u, o| conv3x3_winograd_f32(x, u, o, padding, epi))
}

/// [`conv3x3_winograd`] with the filter as a slice, (16 or 36, O, C) row-major (e.g. mapped
/// from a prepared-weights file).
pub fn conv3x3_winograd_f32(
    x: &Tensor,
    u: &[f32],
    o: usize,
    padding: usize,
    epi: Option<&Epilogue>,
) -> Result<Tensor> {
    winograd_f32(x, None, u, o, padding, epi)
}

/// The float32 op of the filter's tile on each image of `x`, read upsampled with `up`'s
/// channels appended when `up` is given (see [`per_image`]).
fn winograd_f32(
    x: &Tensor,
    up: Option<Option<&Tensor>>,
    u: &[f32],
    o: usize,
    pad: usize,
    epi: Option<&Epilogue>,
) -> Result<Tensor> {
    let c = x.dim(1)? + up.flatten().map_or(Ok(0), |e| e.dim(1))?;
    let positions = (o * c > 0 && u.len().is_multiple_of(o * c)).then(|| u.len() / (o * c));
    per_image(x, up, |x, up| match positions {
        Some(16) => x.apply_op1_no_bwd(&WinogradConv { u, o, pad, epi, up }),
        Some(36) => x.apply_op1_no_bwd(&f4x4::Winograd4Conv { u, o, pad, epi, up }),
        _ => candle_core::bail!(
            "winograd conv: a filter of {} floats for {o} outputs and {c} input channels is \
             neither F(2x2)'s (16, O, C) nor F(4x4)'s (36, O, C)",
            u.len()
        ),
    })
}

/// `f(data, O)` for a float32 Winograd filter tensor on the CPU: (16, O, C) for
/// F(2x2,3x3), (36, O, C) for F(4x4,3x3).
fn with_filter<R>(u: &Tensor, f: impl FnOnce(&[f32], usize) -> Result<R>) -> Result<R> {
    let o = match u.dims() {
        &[16 | 36, o, _] => o,
        d => candle_core::bail!("winograd conv: filter {d:?}, expected (16, O, C) or (36, O, C)"),
    };
    with_f32_slice(u, |u| f(u, o))
}

/// [`conv3x3_winograd`] of `cat([upsample_bilinear2x(low), extra], 1)`, as
/// [`conv3x3_winograd_amx_up2x`].
pub fn conv3x3_winograd_up2x(
    low: &Tensor,
    extra: Option<&Tensor>,
    u: &Tensor,
    padding: usize,
    epi: Option<&Epilogue>,
) -> Result<Tensor> {
    with_filter(u, |u, o| {
        conv3x3_winograd_up2x_f32(low, extra, u, o, padding, epi)
    })
}

/// [`conv3x3_winograd_up2x`] with the filter as a slice, as [`conv3x3_winograd_f32`].
pub fn conv3x3_winograd_up2x_f32(
    low: &Tensor,
    extra: Option<&Tensor>,
    u: &[f32],
    o: usize,
    padding: usize,
    epi: Option<&Epilogue>,
) -> Result<Tensor> {
    winograd_f32(low, Some(extra), u, o, padding, epi)
}
