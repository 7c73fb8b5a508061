//! The elementwise passes after a convolution, fused: its bias, an eval-mode BatchNorm
//! (`x * alpha + beta`, in PyTorch's rounding order) and the activation in one pass
//! ([`channel_affine`], replacing candle's chain of broadcast adds and multiplies and its
//! activation, one output buffer each), or applied as a kernel writes its output
//! ([`Epilogue`]: the AMX 1x1 and im2col convolutions lost a second pass over their output,
//! 98 calls and 16 ms at 426x560); residual add + activation ([`add_act`]), in place where
//! the tensor is fresh; and ELU as PyTorch computes it ([`elu`], `expm1`, where candle's
//! `elu` uses `exp(x) - 1` and loses ~1e-7 near zero), vectorised ([`elu1`]: the scalar
//! `expm1f` was 9% of a forward, and one polynomial instead of two saved another 7% of its
//! CPU time at 426x560).

use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, DType, InplaceOp1, InplaceOp2, Layout, Result, Shape, Tensor,
};
use multiversion::multiversion;
use rayon::prelude::*;

use super::{dims4, f32_slice, f32_slice_mut, SharedMut};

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
pub(super) fn elu_slice(v: &mut [f32]) {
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

pub(super) struct ChannelAffine {
    bias: Option<Vec<f32>>,
    scale: Option<Vec<f32>>,
    shift: Option<Vec<f32>>,
    act: Act,
}

impl ChannelAffine {
    /// One channel plane `ch`: `x` in, `o` out (the same slice when in place).
    pub(super) fn plane(&self, ch: usize, o: &mut [f32], x: Option<&[f32]>) {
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
/// [`conv3x3_winograd_amx`](crate::ops::conv3x3_winograd_amx) to apply as it writes its output.
pub struct Epilogue(pub(super) ChannelAffine);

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

/// `epi` (bias, BatchNorm, activation) on columns `j0..j0 + cols` of each of the o rows of
/// the (o, n) output at `dst`, while they are in cache: the arithmetic of
/// [`channel_affine`] after the convolution, without a second pass over the output.
///
/// # Safety
/// Those elements must be written, and touched by no other thread meanwhile.
pub(super) unsafe fn apply_block_epilogue(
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
