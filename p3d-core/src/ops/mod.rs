//! The CPU kernels of the network, each a candle [`CustomOp1`](candle_core::CustomOp1)/[`CustomOp2`](candle_core::CustomOp2) on `f32`, one
//! file per family: `direct` (the direct convolution: shifted or im2col products),
//! `winograd` (stride-1 3x3 by Winograd F(2x2,3x3) and F(4x4,3x3)), `conv1x1` (1x1 as
//! one matrix product), `amx_conv` (1x1 and im2col products on AMX), `resample`
//! (`grid_sample`, the PyTorch-exact resizes), `elementwise` (bias/BatchNorm/activation,
//! residual adds, ELU). On another device the resampling ops copy the operands to the CPU,
//! run the kernel and copy the result back; the convolutions defer to candle's there.
//!
//! Here: what they share (CPU storage access, shapes, the CPU fallback, a pointer that
//! rayon tasks share, the float32 `gemm` call, CPU feature detection) and the public paths.

use candle_core::{CpuStorage, DType, Device, Layout, Result, Tensor};

mod amx_conv;
mod conv1x1;
mod direct;
mod elementwise;
mod resample;
#[cfg(test)]
mod testutil;
mod winograd;

pub use amx_conv::{amx_1x1_weights, conv1x1_amx, conv2d_amx};
pub use conv1x1::conv1x1_f32;
pub use direct::{conv2d, conv2d_shifted_f32};
pub use elementwise::{
    add_act, add_act_owned, channel_affine, channel_affine_owned, elu, elu1, Act, Epilogue,
};
pub use resample::{
    grid_sample, nearest_source_index, repeat_interleave2d, resize_nearest, upsample_bilinear,
    upsample_bilinear2x, upsample_bilinear_rows, Padding,
};
pub use winograd::{
    conv3x3_winograd, conv3x3_winograd_amx, conv3x3_winograd_amx_up2x, conv3x3_winograd_f32,
    conv3x3_winograd_up2x, conv3x3_winograd_up2x_f32, winograd4_filter, winograd_enabled, winograd_filter,
    WinogradAmxFilter,
};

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
