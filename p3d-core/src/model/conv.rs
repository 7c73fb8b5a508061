//! The P3Depth network (`StructRankNetPQRS` with PQRS and OFFSET on), as the official
//! code computes it in eval mode. BatchNorm is evaluated as PyTorch does (`x * alpha +
//! beta`) or, with [`ModelOptions::fold_batchnorm`], folded into the preceding convolution.
//!
//! Module and key names follow the official checkpoint (without the Lightning `net.`
//! prefix): `encoder.layer3.22.conv2.weight`, `decoder.ffm0_depth.ftb1.conv_branch.2.bias`,
//! `decoder.lpg5.reduce_feat.weight`, ...

use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{Conv2dConfig, VarBuilder};

/// A convolution's weights, as its algorithm needs them.
enum ConvWeights {
    /// (O, C, k, k), for [`crate::ops::conv2d`].
    Direct(Tensor),
    /// Stride-1 3x3 on CPU/f32: the Winograd-transformed filter, (16, O, C) of
    /// [`crate::ops::winograd_filter`] or (36, O, C) of [`crate::ops::winograd4_filter`];
    /// the original weights are not kept.
    Winograd(WinogradF32),
    /// The same, split and packed for AMX products ([`crate::amx`]).
    WinogradAmx(crate::ops::WinogradAmxFilter),
    /// 1x1 stride 1 on CPU/f32 with AMX: the (O x C) weights, split and packed.
    Amx1x1(crate::amx::PackedA),
    /// 1x1 stride 1 on CPU/f32 without AMX: the (O x C) weights, for
    /// [`crate::ops::conv1x1_f32`].
    Matrix(F32Weights),
    /// Any other stride-1 k x k (k > 1) convolution on CPU/f32 without AMX (the decoder's
    /// bottleneck at 1/32): the (O, C, k, k) weights, for [`crate::ops::conv2d_shifted_f32`].
    Shifted(F32Weights, usize),
    /// Any other convolution on CPU/f32 with AMX, by [`crate::ops::conv2d_amx`]: the
    /// (O, C, k, k) float32 weights, split as they are used.
    AmxIm2col(Tensor),
}

/// A float32 Winograd filter: made at load time, or mapped from a prepared file.
struct WinogradF32 {
    tile: Tile,
    filter: F32Weights,
}

/// Float32 weights that the CPU kernels read as a slice, with their output channels O:
/// made (or copied out of the checkpoint) at load time, or mapped from a prepared file. A
/// Winograd filter (positions, O, C), or weights used as they are (O, C, k, k).
enum F32Weights {
    /// Contiguous.
    Made(Tensor, usize),
    Mapped(crate::prepared::MappedF32, usize),
}

impl F32Weights {
    /// `f(weights, O)`.
    fn with<R>(&self, f: impl FnOnce(&[f32], usize) -> candle_core::Result<R>) -> candle_core::Result<R> {
        match self {
            F32Weights::Made(w, o) => crate::ops::with_f32_slice(w, |s| f(s, *o)),
            F32Weights::Mapped(m, o) => f(m.as_slice(), *o),
        }
    }

    /// As a 1x1 convolution.
    fn conv(&self, x: &Tensor, epi: Option<&crate::ops::Epilogue>) -> candle_core::Result<Tensor> {
        self.with(|w, o| crate::ops::conv1x1_f32(x, w, o, epi))
    }

    /// As a stride-1 k x k convolution.
    fn conv_shifted(
        &self,
        x: &Tensor,
        k: usize,
        pad: usize,
        epi: Option<&crate::ops::Epilogue>,
    ) -> candle_core::Result<Tensor> {
        self.with(|w, o| crate::ops::conv2d_shifted_f32(x, w, o, k, pad, epi))
    }
}

/// The output tile of a float32 Winograd convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tile {
    /// F(2x2,3x3): 16 positions, 4 multiplications per output.
    F2x2,
    /// F(4x4,3x3): 36 positions, 2.25 multiplications per output, 4-7x the rounding.
    F4x4,
}

impl Tile {
    fn positions(self) -> usize {
        match self {
            Tile::F2x2 => 16,
            Tile::F4x4 => 36,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Tile::F2x2 => "Winograd",
            Tile::F4x4 => "Winograd F(4x4)",
        }
    }
}

impl WinogradF32 {
    /// The filter of `w` (O, C, 3, 3) for `tile`.
    fn make(w: &Tensor, tile: Tile) -> candle_core::Result<Self> {
        let u = match tile {
            Tile::F2x2 => crate::ops::winograd_filter(w)?,
            Tile::F4x4 => crate::ops::winograd4_filter(w)?,
        };
        Ok(Self {
            tile,
            filter: F32Weights::Made(u, w.dim(0)?),
        })
    }

    /// [`Self::conv`] of `cat([upsample_bilinear2x(low), extra], 1)`, read as it goes.
    fn conv_up2x(
        &self,
        low: &Tensor,
        extra: Option<&Tensor>,
        pad: usize,
        epi: Option<&crate::ops::Epilogue>,
    ) -> candle_core::Result<Tensor> {
        self.filter
            .with(|u, o| crate::ops::conv3x3_winograd_up2x_f32(low, extra, u, o, pad, epi))
    }

    /// The stride-1 3x3 convolution of `x` with `epi` applied as the rows are written.
    fn conv(
        &self,
        x: &Tensor,
        pad: usize,
        epi: Option<&crate::ops::Epilogue>,
    ) -> candle_core::Result<Tensor> {
        self.filter
            .with(|u, o| crate::ops::conv3x3_winograd_f32(x, u, o, pad, epi))
    }
}

/// How a convolution is computed. Both keep float32 accuracy; the matrix products run on
/// AMX wherever the CPU has it and the layer has at least 32 output channels (measured
/// per layer, 2 threads: 1.1-1.7x for Winograd, 1.5-2.9x for 1x1, from 1/2 to 1/32
/// resolution; `examples/conv_bench.rs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernel {
    /// Matrix products on the weights as they are (the decoder's bottleneck at 1/32: its
    /// 61 MB of weights would grow by ~100 MB as packed Winograd filters): on AMX
    /// [`crate::ops::conv2d_amx`], else shifted or im2col products; 1x1 stride-1
    /// convolutions as one matrix product.
    Direct,
    /// Stride-1 3x3 by Winograd F(2x2,3x3).
    Winograd,
    /// Stride-1 3x3 by Winograd F(4x4,3x3) with float32 products; with AMX, `Winograd`.
    /// F(4x4)'s float32 rounding is 4-7x F(2x2)'s per layer, so it serves only the layers
    /// where the golden test shows it affordable: the decoder's FFMs at 1/4 resolution
    /// (`ffm0_*`) and the heads' first convolutions (`adapt_conv.0`), together 55% of a
    /// 426x560 forward before, run 1.4-1.7x faster. Measured against the float64 golden,
    /// the worst figure as a share of its bound (both cases, folded and unfolded) stays
    /// at 0.52-0.54 (depth_feat's max before, depth_offset's p99 after); with `ffm1_*` too
    /// it would be 0.63, and a simulation put the whole decoder at 0.92 (depth_final's
    /// p99) and the encoder's 3x3s at 0.60 (depth_feat).
    Winograd4,
    /// Winograd with float32 products; with AMX, `Direct` (the encoder's layer3 and layer4
    /// at 1/16 and 1/32: there the packed Winograd filters, 210 MiB, and making them at
    /// load time cost more than the 2.25x multiplications, +15 ms per 426x560 forward).
    WinogradWithoutAmx,
}

/// A 2-D convolution with an optional per-channel bias (added after the convolution).
struct Conv2d {
    w: ConvWeights,
    b: Option<Tensor>,
    cfg: Conv2dConfig,
}

impl Conv2d {
    /// `kernel`: the algorithm asked for; each falls back to the direct convolution where
    /// it does not apply (not stride-1 3x3, not CPU/f32, `P3D_CONV3X3=direct`).
    fn new(w: Tensor, b: Option<Tensor>, cfg: Conv2dConfig, kernel: Kernel) -> Self {
        let dims = w.dims().to_vec();
        let cpu_f32 = dims.len() == 4 && w.device().is_cpu() && w.dtype() == DType::F32;
        let (amx, winograd) = (
            Self::amx(&dims, cpu_f32),
            Self::winograd(&dims, &cfg, kernel, cpu_f32),
        );
        let w = if winograd && amx {
            match crate::ops::winograd_filter(&w) {
                Ok(u) => match crate::ops::WinogradAmxFilter::new(&u) {
                    Ok(f) => ConvWeights::WinogradAmx(f),
                    Err(_) => ConvWeights::Winograd(WinogradF32 {
                        tile: Tile::F2x2,
                        filter: F32Weights::Made(u, dims[0]),
                    }),
                },
                Err(_) => ConvWeights::Direct(w),
            }
        } else if winograd {
            match WinogradF32::make(&w, Self::float_tile(kernel)) {
                Ok(u) => ConvWeights::Winograd(u),
                Err(_) => ConvWeights::Direct(w),
            }
        } else if amx && Self::one_by_one(&dims, &cfg) {
            match crate::ops::amx_1x1_weights(&w) {
                Ok(packed) => ConvWeights::Amx1x1(packed),
                Err(_) => ConvWeights::Direct(w),
            }
        } else if cpu_f32 && !amx && Self::as_is(&dims, &cfg) {
            match w.contiguous() {
                Ok(w) => Self::float_as_is(F32Weights::Made(w, dims[0]), &dims),
                Err(_) => ConvWeights::Direct(w),
            }
        } else if amx && dims[2] == dims[3] {
            // The decoder's bottleneck at 1/32 and the encoder's stride-2 layers: 159 ms at
            // 426x560 with float32 products, 82 ms this way (P3D_PROFILE).
            ConvWeights::AmxIm2col(w)
        } else {
            ConvWeights::Direct(w)
        };
        Self { w, b, cfg }
    }

    /// Whether the products run on AMX: they pay off from 32 output channels (its blocks
    /// are 32 rows).
    fn amx(dims: &[usize], cpu_f32: bool) -> bool {
        cpu_f32 && dims[0] >= 32 && crate::amx::available()
    }

    /// Whether the convolution runs as Winograd F(2x2,3x3).
    fn winograd(dims: &[usize], cfg: &Conv2dConfig, kernel: Kernel, cpu_f32: bool) -> bool {
        let wanted = match kernel {
            Kernel::Direct => false,
            Kernel::Winograd | Kernel::Winograd4 => true,
            Kernel::WinogradWithoutAmx => !Self::amx(dims, cpu_f32),
        };
        wanted && cpu_f32 && cfg.stride == 1 && dims[2..] == [3, 3] && crate::ops::winograd_enabled()
    }

    /// The tile of a float32 Winograd layer asked for as `kernel`.
    fn float_tile(kernel: Kernel) -> Tile {
        match kernel {
            Kernel::Winograd4 => Tile::F4x4,
            _ => Tile::F2x2,
        }
    }

    /// Whether a CPU/f32 layer off AMX and off Winograd multiplies by its weights as they
    /// are, from a slice (so the prepared file may hold them): 1x1 stride-1 layers, and
    /// stride-1 k x k ones. (The stride-2 ones, 23 MB in ResNet-101, go through candle's
    /// matrix product on a tensor.)
    fn as_is(dims: &[usize], cfg: &Conv2dConfig) -> bool {
        Self::one_by_one(dims, cfg) || (cfg.stride == 1 && dims[2] == dims[3] && dims[2] > 1)
    }

    /// The [`Self::as_is`] weights `m` of shape `dims` as the op that uses them.
    fn float_as_is(m: F32Weights, dims: &[usize]) -> ConvWeights {
        if dims[2] == 1 {
            ConvWeights::Matrix(m)
        } else {
            ConvWeights::Shifted(m, dims[2])
        }
    }

    /// Whether it is a plain matrix product (1x1, stride 1, no padding).
    fn one_by_one(dims: &[usize], cfg: &Conv2dConfig) -> bool {
        dims[2..] == [1, 1] && cfg.stride == 1 && cfg.padding == 0
    }

    /// [`Self::new`] for the weight `key` of shape `dims`, read (`weight`) only if needed:
    /// an AMX layer's packed operands, or without AMX a Winograd layer's float32 filter or
    /// the weights of the layers that use them as they are ([`Self::as_is`]), come from
    /// `build.prepared` when it holds them (mapped from a file: the same bits, none of the
    /// splitting, packing, transforming or copying), and the ones made here are recorded
    /// there for the next process. (What is looked up here is part of the prepared file's
    /// layout fingerprint: `prepared::layout_fingerprint`.)
    #[allow(clippy::too_many_arguments)]
    fn build(
        build: Build,
        key: &str,
        dims: [usize; 4],
        cpu_f32: bool,
        weight: impl FnOnce() -> Result<Tensor>,
        b: Option<Tensor>,
        cfg: Conv2dConfig,
        kernel: Kernel,
    ) -> Result<Self> {
        let (o, c) = (dims[0], dims[1]);
        let Some(prepared) = build.prepared else {
            return Ok(Self::new(weight()?, b, cfg, kernel));
        };
        if !Self::amx(&dims, cpu_f32) {
            // Off AMX (no AMX, or under 32 outputs) the float32 Winograd filters and the
            // weights used as they are are prepared.
            if cpu_f32 && !Self::winograd(&dims, &cfg, kernel, cpu_f32) && Self::as_is(&dims, &cfg) {
                let cols = c * dims[2] * dims[3];
                if let Some(m) = prepared.matrix_f32(key, o, cols) {
                    return Ok(Self {
                        w: Self::float_as_is(F32Weights::Mapped(m, o), &dims),
                        b,
                        cfg,
                    });
                }
                let conv = Self::new(weight()?, b, cfg, kernel);
                if let ConvWeights::Matrix(m) | ConvWeights::Shifted(m, _) = &conv.w {
                    let _ = m.with(|w, o| {
                        prepared.record_matrix_f32(key, o, cols, w);
                        Ok(())
                    });
                }
                return Ok(conv);
            }
            if !Self::winograd(&dims, &cfg, kernel, cpu_f32) {
                return Ok(Self::new(weight()?, b, cfg, kernel));
            }
            let tile = Self::float_tile(kernel);
            if let Some(u) = prepared.winograd_f32(key, o, c, tile.positions()) {
                return Ok(Self {
                    w: ConvWeights::Winograd(WinogradF32 {
                        tile,
                        filter: F32Weights::Mapped(u, o),
                    }),
                    b,
                    cfg,
                });
            }
            let conv = Self::new(weight()?, b, cfg, kernel);
            if let ConvWeights::Winograd(u) = &conv.w {
                let _ = u.filter.with(|u, o| {
                    prepared.record_winograd_f32(key, o, c, u);
                    Ok(())
                });
            }
            return Ok(conv);
        }
        let mapped = if Self::winograd(&dims, &cfg, kernel, cpu_f32) {
            prepared
                .winograd(key, o, c)
                .and_then(crate::ops::WinogradAmxFilter::from_parts)
                .map(ConvWeights::WinogradAmx)
        } else if Self::one_by_one(&dims, &cfg) {
            prepared.matrix(key, o, c).map(ConvWeights::Amx1x1)
        } else {
            None
        };
        if let Some(w) = mapped {
            return Ok(Self { w, b, cfg });
        }
        let conv = Self::new(weight()?, b, cfg, kernel);
        match &conv.w {
            ConvWeights::WinogradAmx(f) => prepared.record_winograd(key, f.parts()),
            ConvWeights::Amx1x1(a) => prepared.record_matrix(key, a),
            _ => {}
        }
        Ok(conv)
    }

    /// The convolution alone. (The model's forward casts its input to the model's device
    /// and dtype, CPU/f32 for Winograd weights.)
    fn conv(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let kind = || {
            let st = crate::profile::stage_name();
            match &self.w {
                ConvWeights::Winograd(u) => format!("{st} conv 3x3 stride 1 ({})", u.tile.name()),
                ConvWeights::WinogradAmx(_) => format!("{st} conv 3x3 stride 1 (Winograd, AMX)"),
                ConvWeights::Amx1x1(_) => format!("{st} conv 1x1 stride 1 (AMX)"),
                ConvWeights::Matrix(_) => format!("{st} conv 1x1 stride 1"),
                ConvWeights::Shifted(_, k) => format!("{st} conv {k}x{k} stride 1"),
                ConvWeights::AmxIm2col(w) => {
                    let k = w.dims().get(3).copied().unwrap_or(0);
                    format!(
                        "{st} conv {k}x{k} stride {} (AMX, im2col by blocks)",
                        self.cfg.stride
                    )
                }
                ConvWeights::Direct(w) => {
                    let k = w.dims().get(3).copied().unwrap_or(0);
                    format!("{st} conv {k}x{k} stride {}", self.cfg.stride)
                }
            }
        };
        crate::profile::time(kind, || match &self.w {
            ConvWeights::Winograd(u) => u.conv(x, self.cfg.padding, None),
            ConvWeights::WinogradAmx(f) => crate::ops::conv3x3_winograd_amx(x, f, self.cfg.padding, None),
            ConvWeights::Amx1x1(w) => crate::ops::conv1x1_amx(x, w, None),
            ConvWeights::Matrix(m) => m.conv(x, None),
            ConvWeights::Shifted(m, k) => m.conv_shifted(x, *k, self.cfg.padding, None),
            ConvWeights::AmxIm2col(w) => {
                crate::ops::conv2d_amx(x, w, self.cfg.stride, self.cfg.padding, None)
            }
            ConvWeights::Direct(w) => crate::ops::conv2d(x, w, self.cfg.stride, self.cfg.padding),
        })
    }

    /// The convolution, its bias and `act`, the last two fused in one pass.
    fn forward_act(&self, x: &Tensor, act: Act) -> candle_core::Result<Tensor> {
        if self.b.is_none() && act == Act::None {
            return self.conv(x);
        }
        self.conv_affine(x, None, None, act)
    }

    /// The convolution, then its bias, `x * scale + shift` (an unfolded BatchNorm) and
    /// `act`: applied as the output is written where the algorithm allows (Winograd and the
    /// AMX ones),
    /// else in one pass over the fresh output. The same arithmetic either way.
    fn conv_affine(
        &self,
        x: &Tensor,
        scale: Option<&Tensor>,
        shift: Option<&Tensor>,
        act: Act,
    ) -> candle_core::Result<Tensor> {
        let st = crate::profile::stage_name();
        let (stride, pad) = (self.cfg.stride, self.cfg.padding);
        let epi = || crate::ops::Epilogue::new(self.b.as_ref(), scale, shift, act);
        match &self.w {
            ConvWeights::Winograd(u) => {
                let epi = epi()?;
                crate::profile::time(
                    || {
                        format!(
                            "{st} conv 3x3 stride 1 ({}) + bias/BatchNorm/activation",
                            u.tile.name()
                        )
                    },
                    || u.conv(x, pad, Some(&epi)),
                )
            }
            ConvWeights::WinogradAmx(f) => {
                let epi = epi()?;
                crate::profile::time(
                    || format!("{st} conv 3x3 stride 1 (Winograd, AMX) + bias/BatchNorm/activation"),
                    || crate::ops::conv3x3_winograd_amx(x, f, pad, Some(&epi)),
                )
            }
            ConvWeights::Amx1x1(w) => {
                let epi = epi()?;
                crate::profile::time(
                    || format!("{st} conv 1x1 stride 1 (AMX) + bias/BatchNorm/activation"),
                    || crate::ops::conv1x1_amx(x, w, Some(&epi)),
                )
            }
            ConvWeights::Matrix(m) => {
                let epi = epi()?;
                crate::profile::time(
                    || format!("{st} conv 1x1 stride 1 + bias/BatchNorm/activation"),
                    || m.conv(x, Some(&epi)),
                )
            }
            ConvWeights::Shifted(m, k) => {
                let epi = epi()?;
                crate::profile::time(
                    || format!("{st} conv {k}x{k} stride 1 + bias/BatchNorm/activation"),
                    || m.conv_shifted(x, *k, pad, Some(&epi)),
                )
            }
            ConvWeights::AmxIm2col(w) => {
                let epi = epi()?;
                let k = w.dims().get(3).copied().unwrap_or(0);
                crate::profile::time(
                    || {
                        format!("{st} conv {k}x{k} stride {stride} (AMX, im2col by blocks) + bias/BatchNorm/activation")
                    },
                    || crate::ops::conv2d_amx(x, w, stride, pad, Some(&epi)),
                )
            }
            _ => crate::ops::channel_affine_owned(self.conv(x)?, self.b.as_ref(), scale, shift, act),
        }
    }

    /// [`Self::conv_affine`] of `cat([upsample_bilinear2x(low), extra], 1)`. The Winograd
    /// kernels read that input as they go, never forming it (same values); the others get
    /// it formed.
    fn conv_affine_up2x(
        &self,
        low: &Tensor,
        extra: Option<&Tensor>,
        scale: Option<&Tensor>,
        shift: Option<&Tensor>,
        act: Act,
    ) -> candle_core::Result<Tensor> {
        let st = crate::profile::stage_name();
        let pad = self.cfg.padding;
        match &self.w {
            ConvWeights::WinogradAmx(f) => {
                let epi = crate::ops::Epilogue::new(self.b.as_ref(), scale, shift, act)?;
                crate::profile::time(
                    || {
                        format!("{st} conv 3x3 stride 1 (Winograd, AMX, input upsampled as read) + bias/BatchNorm/activation")
                    },
                    || crate::ops::conv3x3_winograd_amx_up2x(low, extra, f, pad, Some(&epi)),
                )
            }
            ConvWeights::Winograd(u) => {
                let epi = crate::ops::Epilogue::new(self.b.as_ref(), scale, shift, act)?;
                crate::profile::time(
                    || {
                        format!(
                            "{st} conv 3x3 stride 1 ({}, input upsampled as read) + bias/BatchNorm/activation",
                            u.tile.name()
                        )
                    },
                    || u.conv_up2x(low, extra, pad, Some(&epi)),
                )
            }
            _ => {
                let up = upsample_bilinear2x(low)?;
                let x = match extra {
                    Some(e) => Tensor::cat(&[&up, e], 1)?,
                    None => up,
                };
                self.conv_affine(&x, scale, shift, act)
            }
        }
    }
}

impl Module for Conv2d {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.forward_act(x, Act::None)
    }
}

use crate::config::{Confidence, P3DepthConfig};
use crate::error::{P3dError, Result};
use crate::ops::{
    add_act_owned, grid_sample, repeat_interleave2d, resize_nearest, upsample_bilinear2x, Act, Padding,
};
use crate::prepared::Prepared;

/// `EPSILON` of the official `plane_param_layers.py`.
pub const PLANE_EPS: f64 = 1e-6;
/// PyTorch's BatchNorm2d default eps.
pub const BN_EPS: f64 = 1e-5;
pub use crate::config::MIN_INPUT_SIZE;

fn conv_cfg(stride: usize, padding: usize) -> Conv2dConfig {
    Conv2dConfig {
        padding,
        stride,
        ..Default::default()
    }
}

/// A convolution followed by an eval-mode BatchNorm: either folded into the convolution
/// (`w' = w * g/sqrt(var+eps)`, `b' = (b - mean) * g/sqrt(var+eps) + beta`, computed in
/// f64), or kept as PyTorch evaluates it (`conv(x) * alpha + beta'`, alpha and beta' in the
/// model dtype).
struct ConvBn {
    conv: Conv2d,
    post: Option<(Tensor, Tensor)>,
}

impl ConvBn {
    fn forward_act(&self, x: &Tensor, act: Act) -> candle_core::Result<Tensor> {
        match &self.post {
            None => self.conv.forward_act(x, act),
            Some((a, t)) => self.conv.conv_affine(x, Some(a), Some(t), act),
        }
    }

    /// [`Self::forward_act`] of `cat([upsample_bilinear2x(low), extra], 1)`
    /// ([`Conv2d::conv_affine_up2x`]).
    fn forward_act_up2x(
        &self,
        low: &Tensor,
        extra: Option<&Tensor>,
        act: Act,
    ) -> candle_core::Result<Tensor> {
        let (a, t) = self.post.as_ref().map(|(a, t)| (a, t)).unzip();
        self.conv.conv_affine_up2x(low, extra, a, t, act)
    }
}

impl Module for ConvBn {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.forward_act(x, Act::None)
    }
}

#[allow(clippy::too_many_arguments)]
fn conv_bn(
    build: Build,
    conv: VarBuilder,
    bn: VarBuilder,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    padding: usize,
    bias: bool,
    kernel: Kernel,
) -> Result<ConvBn> {
    let (key, dims) = (format!("{}.weight", conv.prefix()), [cout, cin, k, k]);
    let cpu_f32 = conv.device().is_cpu() && conv.dtype() == DType::F32;
    let dtype = conv.dtype();
    let b = if bias { Some(conv.get(cout, "bias")?) } else { None };
    let gamma = bn.get(cout, "weight")?;
    let beta = bn.get(cout, "bias")?;
    let mean = bn.get(cout, "running_mean")?;
    let var = bn.get(cout, "running_var")?;
    let cfg = conv_cfg(stride, padding);
    if !build.fold {
        // PyTorch's eval BatchNorm on CPU: invstd = 1/sqrt(var + eps), alpha = invstd * w,
        // beta' = b - mean * alpha, y = x * alpha + beta', all in the tensor dtype.
        let f = |t: &Tensor| t.to_dtype(DType::F32);
        let invstd = (f(&var)? + BN_EPS)?.sqrt()?.recip()?;
        let alpha = invstd.mul(&f(&gamma)?)?;
        let shift = (f(&beta)? - f(&mean)?.mul(&alpha)?)?;
        let (alpha, shift) = (alpha.to_dtype(dtype)?, shift.to_dtype(dtype)?);
        let weight = || Ok(conv.get((cout, cin, k, k), "weight")?);
        return Ok(ConvBn {
            conv: Conv2d::build(build, &key, dims, cpu_f32, weight, b, cfg, kernel)?,
            post: Some((alpha.reshape((1, cout, 1, 1))?, shift.reshape((1, cout, 1, 1))?)),
        });
    }
    let f64v = |t: &Tensor| -> Result<Tensor> { Ok(t.to_dtype(DType::F64)?) };
    let scale = f64v(&gamma)?.div(&(f64v(&var)? + BN_EPS)?.sqrt()?)?;
    let b0 = match &b {
        Some(b) => f64v(b)?,
        None => Tensor::zeros(cout, DType::F64, conv.device())?,
    };
    let bf = ((b0 - f64v(&mean)?)?.mul(&scale)? + f64v(&beta)?)?.to_dtype(dtype)?;
    let weight = || -> Result<Tensor> {
        let w = conv.get((cout, cin, k, k), "weight")?;
        Ok(f64v(&w)?
            .broadcast_mul(&scale.reshape((cout, 1, 1, 1))?)?
            .to_dtype(dtype)?)
    };
    Ok(ConvBn {
        conv: Conv2d::build(build, &key, dims, cpu_f32, weight, Some(bf), cfg, kernel)?,
        post: None,
    })
}

#[allow(clippy::too_many_arguments)]
fn conv(
    build: Build,
    vb: VarBuilder,
    cin: usize,
    cout: usize,
    k: usize,
    padding: usize,
    bias: bool,
    kernel: Kernel,
) -> Result<Conv2d> {
    let (key, dims) = (format!("{}.weight", vb.prefix()), [cout, cin, k, k]);
    let cpu_f32 = vb.device().is_cpu() && vb.dtype() == DType::F32;
    let b = if bias { Some(vb.get(cout, "bias")?) } else { None };
    let weight = || Ok(vb.get((cout, cin, k, k), "weight")?);
    Conv2d::build(
        build,
        &key,
        dims,
        cpu_f32,
        weight,
        b,
        conv_cfg(1, padding),
        kernel,
    )
}

/// What building the network needs besides the weights: whether BatchNorm is folded, and
/// the prepared AMX operands to map instead of making, or to record ([`Prepared`]).
#[derive(Clone, Copy)]
struct Build<'a> {
    fold: bool,
    prepared: Option<&'a Prepared>,
}

impl Build<'_> {
    /// Unfolded, nothing prepared.
    const PLAIN: Build<'static> = Build {
        fold: false,
        prepared: None,
    };
}

// ---------------------------------------------------------------------------------------
// Encoder

struct Bottleneck {
    conv1: ConvBn,
    conv2: ConvBn,
    conv3: ConvBn,
    downsample: Option<ConvBn>,
}

impl Bottleneck {
    fn new(
        build: Build,
        vb: VarBuilder,
        inplanes: usize,
        planes: usize,
        stride: usize,
        down: bool,
    ) -> Result<Self> {
        let out = planes * 4;
        let conv1 = conv_bn(
            build,
            vb.pp("conv1"),
            vb.pp("bn1"),
            inplanes,
            planes,
            1,
            1,
            0,
            false,
            Kernel::Direct,
        )?;
        // torchvision "v1.5": the stride sits on the 3x3 convolution. The stride-1 ones go
        // through Winograd too (7% of the multiplications, at 1/4 to 1/32 resolution), but
        // on AMX only in layer1 and layer2 (see `Kernel::WinogradWithoutAmx`).
        let kernel = if planes >= 256 {
            Kernel::WinogradWithoutAmx
        } else {
            Kernel::Winograd
        };
        let conv2 = conv_bn(
            build,
            vb.pp("conv2"),
            vb.pp("bn2"),
            planes,
            planes,
            3,
            stride,
            1,
            false,
            kernel,
        )?;
        let conv3 = conv_bn(
            build,
            vb.pp("conv3"),
            vb.pp("bn3"),
            planes,
            out,
            1,
            1,
            0,
            false,
            Kernel::Direct,
        )?;
        let downsample = if down {
            let d = vb.pp("downsample");
            Some(conv_bn(
                build,
                d.pp("0"),
                d.pp("1"),
                inplanes,
                out,
                1,
                stride,
                0,
                false,
                Kernel::Direct,
            )?)
        } else {
            None
        };
        Ok(Self {
            conv1,
            conv2,
            conv3,
            downsample,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.conv1.forward_act(x, Act::Relu)?;
        let y = self.conv2.forward_act(&y, Act::Relu)?;
        let y = self.conv3.forward(&y)?;
        let skip = match &self.downsample {
            Some(d) => d.forward(x)?,
            None => x.clone(),
        };
        // y is conv3's fresh output.
        Ok(add_act_owned(y, &skip, Act::Relu)?)
    }
}

/// The official Bottleneck ResNet encoder (`StructRank_utils/resnet.py`) returning the
/// outputs of layer1..layer4 (strides 4, 8, 16, 32; 256, 512, 1024, 2048 channels).
pub struct ResNetEncoder {
    conv1: ConvBn,
    layers: Vec<Vec<Bottleneck>>,
}

impl ResNetEncoder {
    /// `fold`: fold the BatchNorms into the convolutions (see [`ModelOptions`]).
    pub fn new(vb: VarBuilder, blocks: [usize; 4], fold: bool) -> Result<Self> {
        Self::build(vb, blocks, Build { fold, ..Build::PLAIN })
    }

    fn build(vb: VarBuilder, blocks: [usize; 4], build: Build) -> Result<Self> {
        let conv1 = conv_bn(
            build,
            vb.pp("conv1"),
            vb.pp("bn1"),
            3,
            64,
            7,
            2,
            3,
            false,
            Kernel::Direct,
        )?;
        let mut inplanes = 64;
        let mut layers = Vec::with_capacity(4);
        for (li, (&n, planes)) in blocks.iter().zip([64, 128, 256, 512]).enumerate() {
            let stride = if li == 0 { 1 } else { 2 };
            let lvb = vb.pp(format!("layer{}", li + 1));
            let mut layer = Vec::with_capacity(n);
            for i in 0..n {
                let (s, down) = if i == 0 { (stride, true) } else { (1, false) };
                layer.push(Bottleneck::new(build, lvb.pp(i), inplanes, planes, s, down)?);
                inplanes = planes * 4;
            }
            layers.push(layer);
        }
        Ok(Self { conv1, layers })
    }

    /// Returns `[layer1, layer2, layer3, layer4]`.
    pub fn forward(&self, x: &Tensor) -> Result<Vec<Tensor>> {
        let x = self.conv1.forward_act(x, Act::Relu)?;
        // MaxPool2d(3, stride 2, padding 1). The input is post-ReLU (>= 0), so zero padding
        // gives exactly PyTorch's -inf padding.
        let x = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
        let mut x = x.max_pool2d_with_stride(3, 2)?;
        let mut feats = Vec::with_capacity(4);
        for layer in &self.layers {
            for block in layer {
                x = block.forward(&x)?;
            }
            feats.push(x.clone());
        }
        Ok(feats)
    }
}

// ---------------------------------------------------------------------------------------
// Decoder blocks (StructRank_utils/networks.py)

/// Feature transfer block.
struct Ftb {
    conv1: Conv2d,
    conv_a: ConvBn, // conv_branch.1 with conv_branch.2 (BN) folded in
    conv_b: Conv2d, // conv_branch.4
}

impl Ftb {
    /// `kernel`: how its 3x3 convolutions are computed (see [`Kernel`]).
    fn new(build: Build, vb: VarBuilder, cin: usize, mid: usize, kernel: Kernel) -> Result<Self> {
        let br = vb.pp("conv_branch");
        Ok(Self {
            conv1: conv(build, vb.pp("conv1"), cin, mid, 3, 1, true, kernel)?,
            conv_a: conv_bn(build, br.pp("1"), br.pp("2"), mid, mid, 3, 1, 1, true, kernel)?,
            conv_b: conv(build, br.pp("4"), mid, mid, 3, 1, true, kernel)?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        // Official quirk: conv_branch starts with ELU(inplace=True), which overwrites
        // conv1(x) before the residual add, so the skip *and* the branch both start from
        // y = ELU(conv1 x), and ELU is applied to y once.
        let y = self.conv1.forward_act(x, Act::Elu)?;
        let br = self.conv_b.forward(&self.conv_a.forward_act(&y, Act::Elu)?)?;
        // br is conv_b's fresh output; y + br = br + y.
        Ok(add_act_owned(br, &y, Act::Elu)?)
    }
}

/// Feature fusion module.
struct Ffm {
    ftb1: Ftb,
    ftb2: Ftb,
}

impl Ffm {
    fn new(build: Build, vb: VarBuilder, cin: usize, mid: usize, out: usize, kernel: Kernel) -> Result<Self> {
        Ok(Self {
            ftb1: Ftb::new(build, vb.pp("ftb1"), cin, mid, kernel)?,
            ftb2: Ftb::new(build, vb.pp("ftb2"), mid, out, kernel)?,
        })
    }

    fn forward(&self, low: &Tensor, high: &Tensor) -> Result<Tensor> {
        Ok(upsample_bilinear2x(&self.forward_before_upsampling(low, high)?)?)
    }

    /// The module's output before its closing bilinear x2 upsampling.
    fn forward_before_upsampling(&self, low: &Tensor, high: &Tensor) -> Result<Tensor> {
        let x = self.ftb1.forward(low)?;
        let (_, _, h, w) = x.dims4()?;
        // Legacy nearest resize of the coarser input when the sizes differ (odd inputs).
        let high = resize_nearest(high, h, w)?;
        // x is ftb1's fresh output.
        self.ftb2.forward(&add_act_owned(x, &high, Act::None)?)
    }
}

/// Adaptive output module: conv3x3 -> BN -> ELU -> conv3x3 -> bilinear x2.
struct Ao {
    conv0: ConvBn,
    conv3: Conv2d,
}

impl Ao {
    fn new(build: Build, vb: VarBuilder, cin: usize, out: usize) -> Result<Self> {
        let ac = vb.pp("adapt_conv");
        Ok(Self {
            // F(4x4) where there is no AMX (see `Kernel::Winograd4`).
            conv0: conv_bn(
                build,
                ac.pp("0"),
                ac.pp("1"),
                cin,
                cin / 2,
                3,
                1,
                1,
                true,
                Kernel::Winograd4,
            )?,
            conv3: conv(build, ac.pp("3"), cin / 2, out, 3, 1, true, Kernel::Winograd)?,
        })
    }

    /// The module on `cat([upsample_bilinear2x(low), extra], 1)`, the preceding FFM's
    /// output (before its upsampling) with the guidance maps appended: the first
    /// convolution reads that 1/2-resolution input as it goes (same values), so it is
    /// never formed.
    fn forward_up2x(&self, low: &Tensor, extra: Option<&Tensor>) -> Result<Tensor> {
        let y = self.conv0.forward_act_up2x(low, extra, Act::Elu)?;
        Ok(upsample_bilinear2x(&self.conv3.forward(&y)?)?)
    }
}

/// `local_planar_guidance(256, r, MAX_DEPTH)`: per-cell plane -> r x r depth patch.
struct Lpg {
    reduce: Conv2d,
    ratio: usize,
    max_depth: f64,
}

impl Lpg {
    fn new(vb: VarBuilder, cin: usize, ratio: usize, max_depth: f64) -> Result<Self> {
        Ok(Self {
            reduce: conv(
                Build::PLAIN,
                vb.pp("reduce_feat"),
                cin,
                4,
                1,
                0,
                false,
                Kernel::Direct,
            )?,
            ratio,
            max_depth,
        })
    }

    /// Returns the (N, 1, H*r, W*r) depth.
    fn forward(&self, feat: &Tensor) -> Result<Tensor> {
        let plane = self.reduce.forward(feat)?;
        self.depth_from_plane(&plane, feat.device(), feat.dtype())
    }

    /// [`Self::forward`] of `upsample_bilinear2x(low)`, the same values, with the
    /// upsampled features (61 MB at 426x560, the forward's peak when formed whole) formed
    /// 16 rows at a time for the 1x1 reduction. Each output column's product is the
    /// same, whatever the block (tested: `lpg_of_upsampled_features_in_blocks`).
    fn forward_up2x(&self, low: &Tensor) -> Result<Tensor> {
        const ROWS: usize = 16;
        let (_, _, h, w) = low.dims4()?;
        let (oh, ow) = (2 * h, 2 * w);
        let parts = (0..oh)
            .step_by(ROWS)
            .map(|y0| {
                let up = crate::profile::time(
                    || "decoder bilinear x2 upsampling (lpg2's input, by rows)".into(),
                    || crate::ops::upsample_bilinear_rows(low, oh, ow, y0..(y0 + ROWS).min(oh)),
                )?;
                self.reduce.forward(&up)
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        let plane = Tensor::cat(&parts, 2)?;
        self.depth_from_plane(&plane, low.device(), low.dtype())
    }

    /// The reduced (N, 4, H, W) features as planes, and their depth patches.
    fn depth_from_plane(&self, plane: &Tensor, dev: &Device, dtype: DType) -> Result<Tensor> {
        let (_, _, h, w) = plane.dims4()?;
        let r = self.ratio;
        let (p, q, rr, s) = split4(plane)?;
        let norm = (p.sqr()? + q.sqr()? + rr.sqr()?)?
            .affine(1.0, PLANE_EPS)?
            .sqrt()?;
        let p = p.div(&norm)?;
        let q = q.div(&norm)?;
        let rr = rr.div(&norm)?;
        let s = s.mul(&norm)?;
        let planes = Tensor::cat(&[p, q, rr, s], 1)?;
        let planes = repeat_interleave2d(&planes, r)?;
        let (p, q, rr, s) = split4(&planes)?;
        let rf = r as f32;
        let local = |i: usize| ((i % r) as f32 - (rf - 1.0) * 0.5) / rf;
        let u: Vec<f32> = (0..w * r).map(local).collect();
        let v: Vec<f32> = (0..h * r).map(local).collect();
        let u = Tensor::from_vec(u, (1, 1, 1, w * r), dev)?.to_dtype(dtype)?;
        let v = Tensor::from_vec(v, (1, 1, h * r, 1), dev)?.to_dtype(dtype)?;
        let disp = (p.broadcast_mul(&u)? + q.broadcast_mul(&v)?)?.add(&rr)?.mul(&s)?;
        let disp = disp.maximum(1.0 / self.max_depth)?;
        Ok(disp.recip()?)
    }
}

fn split4(x: &Tensor) -> Result<(Tensor, Tensor, Tensor, Tensor)> {
    Ok((
        x.narrow(1, 0, 1)?,
        x.narrow(1, 1, 1)?,
        x.narrow(1, 2, 1)?,
        x.narrow(1, 3, 1)?,
    ))
}

struct Decoder {
    conv: Ftb,
    conv1: Conv2d,
    ffm2_depth: Ffm,
    ffm1_depth: Ffm,
    ffm0_depth: Ffm,
    outconv_depth: Ao,
    lpg: Option<[Lpg; 4]>, // lpg5, lpg4, lpg3, lpg2
    ffm2_offset: Ffm,
    ffm1_offset: Ffm,
    ffm0_offset: Ffm,
    outconv_offset: Ao,
}

struct DecoderOut {
    depth_feat: Tensor,
    offset_feat: Tensor,
}

impl Decoder {
    fn new(vb: VarBuilder, cfg: &P3DepthConfig, build: Build) -> Result<Self> {
        let inch = [256, 512, 1024, 2048];
        let mid = [256, 256, 256, 512];
        let ms = cfg.multiscale_adjustment;
        let lpg = if ms {
            let l = |name: &str, r| Lpg::new(vb.pp(name), 256, r, cfg.max_depth);
            Some([l("lpg5", 8)?, l("lpg4", 4)?, l("lpg3", 2)?, l("lpg2", 1)?])
        } else {
            None
        };
        let ao_in = if ms { inch[0] + 4 } else { inch[0] };
        Ok(Self {
            // The bottleneck's convolutions (at 1/32 resolution, 2% of the multiplications,
            // 61 MB of weights) stay direct: Winograd on AMX would add ~100 MB.
            conv: Ftb::new(build, vb.pp("conv"), inch[3], mid[3], Kernel::Direct)?,
            conv1: conv(build, vb.pp("conv1"), mid[3], mid[2], 3, 1, true, Kernel::Direct)?,
            ffm2_depth: Ffm::new(
                build,
                vb.pp("ffm2_depth"),
                inch[2],
                mid[2],
                mid[2],
                Kernel::Winograd,
            )?,
            ffm1_depth: Ffm::new(
                build,
                vb.pp("ffm1_depth"),
                inch[1],
                mid[1],
                mid[1],
                Kernel::Winograd,
            )?,
            ffm0_depth: Ffm::new(
                build,
                vb.pp("ffm0_depth"),
                inch[0],
                mid[0],
                mid[0],
                Kernel::Winograd4,
            )?,
            outconv_depth: Ao::new(build, vb.pp("outconv_depth"), ao_in, 4)?,
            lpg,
            ffm2_offset: Ffm::new(
                build,
                vb.pp("ffm2_offset"),
                inch[2],
                mid[2],
                mid[2],
                Kernel::Winograd,
            )?,
            ffm1_offset: Ffm::new(
                build,
                vb.pp("ffm1_offset"),
                inch[1],
                mid[1],
                mid[1],
                Kernel::Winograd,
            )?,
            ffm0_offset: Ffm::new(
                build,
                vb.pp("ffm0_offset"),
                inch[0],
                mid[0],
                mid[0],
                Kernel::Winograd4,
            )?,
            outconv_offset: Ao::new(build, vb.pp("outconv_offset"), inch[0], 4)?,
        })
    }

    /// Takes the encoder features by value so that each intermediate is dropped after
    /// its last use: at 352x1216, the full-resolution features of both branches alive
    /// together set the forward's peak memory. Same arithmetic in any order.
    fn forward(&self, f: Vec<Tensor>) -> Result<DecoderOut> {
        let [f0, f1, f2, f3]: [Tensor; 4] = f.try_into().map_err(|f: Vec<Tensor>| {
            P3dError::Input(format!("expected 4 encoder features, got {}", f.len()))
        })?;
        let b = self.conv.forward(&f3)?;
        drop(f3);
        let b = upsample_bilinear2x(&self.conv1.forward(&b)?)?;

        // The offset branch first: only its head's output outlives it.
        let offset_feat = {
            let o4 = self.ffm2_offset.forward(&f2, &b)?;
            let o3 = self.ffm1_offset.forward(&f1, &o4)?;
            drop(o4);
            let o2 = self.ffm0_offset.forward_before_upsampling(&f0, &o3)?;
            drop(o3);
            self.outconv_offset.forward_up2x(&o2, None)?
        };

        let d4 = self.ffm2_depth.forward(&f2, &b)?;
        drop(f2);
        // Each guidance map as soon as its input exists (they are 1-channel).
        let guide = |i: usize, x: &Tensor| -> Result<Option<Tensor>> {
            Ok(match &self.lpg {
                Some(l) => Some(l[i].forward(x)?),
                None => None,
            })
        };
        let g5 = guide(0, &b)?;
        drop(b);
        let g4 = guide(1, &d4)?;
        let d3 = self.ffm1_depth.forward(&f1, &d4)?;
        drop((f1, d4));
        let g3 = guide(2, &d3)?;
        // ffm0's output before its upsampling: the head reads it upsampled as it goes.
        let d2_low = self.ffm0_depth.forward_before_upsampling(&f0, &d3)?;
        drop((f0, d3));
        // The guidance maps, appended to the upsampled d2 (the official concatenation).
        let guides = match (&self.lpg, g3, g4, g5) {
            (Some(lpg), Some(g3), Some(g4), Some(g5)) => {
                let g2 = lpg[3].forward_up2x(&d2_low)?;
                let (_, _, h, w) = g2.dims4()?;
                let g2 = resize_nearest(&g2, h, w)?;
                let g3 = resize_nearest(&g3, h, w)?;
                let g4 = resize_nearest(&g4, h, w)?;
                let g5 = resize_nearest(&g5, h, w)?;
                Some(crate::profile::time(
                    || "decoder concatenation (guidance maps)".into(),
                    || Tensor::cat(&[&g2, &g3, &g4, &g5], 1),
                )?)
            }
            _ => None,
        };
        let depth_feat = self.outconv_depth.forward_up2x(&d2_low, guides.as_ref())?;
        Ok(DecoderOut {
            depth_feat,
            offset_feat,
        })
    }
}

// ---------------------------------------------------------------------------------------
// Plane geometry

/// The official `get_coords(1, H, W, fix_axis)` as (U, V) of shape (1, 1, 1, W) and
/// (1, 1, H, 1), evaluated in f32 in the official order of operations.
///
/// `fix_axis=false` (the plane-to-disparity coordinates) gives
/// `U(x) = 2*((x-(W-1)/2)/max(W,H))/(W-1) - 1`, about -1 everywhere: a quirk the released
/// weights learned, copied here. `fix_axis=true` gives the `grid_sample` grid
/// `2x/(W-1) - 1`.
pub fn get_coords(h: usize, w: usize, fix_axis: bool, dev: &Device) -> Result<(Tensor, Tensor)> {
    let m = h.max(w) as f32;
    let axis = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|i| {
                let mut c = i as f32;
                if !fix_axis {
                    c = (c - ((n as f32 - 1.0) / 2.0)) / m;
                }
                c /= (n - 1) as f32;
                (c - 0.5) * 2.0
            })
            .collect()
    };
    let u = Tensor::from_vec(axis(w), (1, 1, 1, w), dev)?;
    let v = Tensor::from_vec(axis(h), (1, 1, h, 1), dev)?;
    Ok((u, v))
}

/// `(p*U + q*V + r) * s` clamped to >= 1/max_depth (`pqrs2depth`, `parameterized_disparity`).
fn plane_disparity(
    p: &Tensor,
    q: &Tensor,
    r: &Tensor,
    s: &Tensor,
    u: &Tensor,
    v: &Tensor,
    max_depth: f64,
) -> Result<Tensor> {
    let d = (p.broadcast_mul(u)? + q.broadcast_mul(v)?)?.add(r)?.mul(s)?;
    Ok(d.maximum(1.0 / max_depth)?)
}

// ---------------------------------------------------------------------------------------
// The network

/// Every intermediate of one forward pass (batch N, output size H x W = 4x the stride-4
/// feature map, e.g. 108x140 for a 106x140 input).
#[derive(Debug, Clone)]
pub struct P3DepthOutput {
    /// Encoder layer4 (N, 2048, h/32, w/32).
    pub encoder_layer4: Tensor,
    /// Raw output of the depth head: the 4 plane-coefficient channels (N, 4, H, W).
    pub depth_feat: Tensor,
    /// Raw output of the offset head (N, 4, H, W): seed logit, 2 offset channels, unused.
    pub offset_feat: Tensor,
    /// `sigmoid(offset_feat[:, 0])` (N, 1, H, W).
    pub seed_map: Tensor,
    /// Initial offsets `tanh(offset_feat[:, 1:3]) * OFFSET_THRESHOLD` (N, H, W, 2).
    pub offset: Tensor,
    /// Offsets after the refinement steps (N, H, W, 2), normalised grid units, x first.
    pub offset_refined: Tensor,
    /// Sampling coordinates `clamp(grid + offset_refined, -1, 1)` (N, H, W, 2).
    pub ocoords: Tensor,
    /// `grid_sample(seed_map, ocoords)` (zeros padding), the confidence of USE_CONFIDENCE 2.
    pub seed_map_offset: Tensor,
    /// Normalised plane coefficients p, q, r and the raw scale s (each N, 1, H, W).
    pub p: Tensor,
    pub q: Tensor,
    pub r: Tensor,
    pub s: Tensor,
    /// Depth from the planes at each pixel (N, 1, H, W), metres.
    pub depth_init: Tensor,
    /// Depth from the planes sampled at the offset seed pixels (N, 1, H, W).
    pub depth_offset: Tensor,
    /// The fused prediction (N, 1, H, W).
    pub depth_final: Tensor,
    /// The confidence map used for the fusion (`None` for USE_CONFIDENCE 0).
    pub confidence: Option<Tensor>,
}

/// How the network is built from its weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ModelOptions {
    /// Fold each eval-mode BatchNorm into the preceding convolution (one pass less per
    /// convolution). Off by default: the unfolded form evaluates BatchNorm exactly as
    /// PyTorch does (`x * alpha + beta`), which keeps this network, whose calibrated
    /// BatchNorms amplify rounding differences, closest to the reference outputs.
    pub fold_batchnorm: bool,
}

/// Keeps glibc's allocator from returning the forward's large tensors to the kernel.
///
/// By default glibc serves allocations above its (dynamic) mmap threshold with fresh
/// `mmap`s and trims the heap top above 2x that, so most activation buffers of a forward
/// pass are new pages, zeroed by the kernel on first touch: measured at 426x560, 1.5 s of
/// system time in a process's first forward and 0.3-0.7 s in each later one. With the
/// threshold at its maximum (32 MiB) and trimming off, freed buffers are reused. Called
/// once, when a model is built; a process-wide setting, harmless for other allocations.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: mallopt only changes allocator parameters; the values are in range.
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
                libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            }
        });
    }
}

/// The P3Depth network.
pub struct P3Depth {
    cfg: P3DepthConfig,
    encoder: ResNetEncoder,
    decoder: Decoder,
    device: Device,
    dtype: DType,
}

impl P3Depth {
    /// Builds the network from a [`VarBuilder`] whose paths are the official key names
    /// without prefix (`encoder.conv1.weight`, `decoder.lpg2.reduce_feat.weight`, ...), with
    /// the default [`ModelOptions`]. Shapes are checked per tensor (a mismatch names the
    /// key); use [`crate::weights::load_model`] or [`P3Depth::from_state_dict`] for strict
    /// checking of a whole checkpoint (missing and unexpected keys).
    pub fn new(vb: VarBuilder, cfg: &P3DepthConfig) -> Result<Self> {
        Self::new_with_options(vb, cfg, ModelOptions::default())
    }

    pub fn new_with_options(vb: VarBuilder, cfg: &P3DepthConfig, opts: ModelOptions) -> Result<Self> {
        Self::new_prepared(vb, cfg, opts, None)
    }

    /// [`Self::new_with_options`], the AMX layers' packed operands taken from `prepared`
    /// where it holds them, and recorded into it where it is recording
    /// ([`crate::prepared`]; [`crate::weights::load_model_prepared`] manages one per
    /// checkpoint).
    pub fn new_prepared(
        vb: VarBuilder,
        cfg: &P3DepthConfig,
        opts: ModelOptions,
        prepared: Option<&Prepared>,
    ) -> Result<Self> {
        cfg.validate()?;
        tune_allocator();
        crate::profile::enable_from_env();
        let device = vb.device().clone();
        let dtype = vb.dtype();
        let build = Build {
            fold: opts.fold_batchnorm,
            prepared,
        };
        // Encoder and decoder built side by side: a layer's build has serial parts (the copy
        // out of the weights file, small layers' packing) that leave the other thread idle.
        // The encoder stays on the calling thread: the memory its build frees (the originals,
        // the Winograd filters) is then in this thread's glibc arena, where the forward's
        // activations reuse it. Built wholly on pool threads (`rayon::join`, or the blocks in
        // parallel), the load took 0.52-0.62 s instead of 0.63-0.75 s but the forward's peak
        // RSS rose by 20-60 MiB at 426x560 (this way: +8-15 MiB over the serial build).
        let mut decoder = None;
        let encoder = rayon::in_place_scope(|s| {
            s.spawn(|_| decoder = Some(Decoder::new(vb.pp("decoder"), cfg, build)));
            ResNetEncoder::build(vb.pp("encoder"), cfg.backbone.blocks(), build)
        });
        let (encoder, decoder) = (encoder?, decoder.expect("decoder built")?);
        Ok(Self {
            cfg: cfg.clone(),
            encoder,
            decoder,
            device,
            dtype,
        })
    }

    pub fn config(&self) -> &P3DepthConfig {
        &self.cfg
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Output (H, W) for an input of (h, w): 4 times the stride-4 map, `4*ceil(ceil(h/2)/2)`.
    pub fn output_size(h: usize, w: usize) -> (usize, usize) {
        let down = |n: usize| (n - 1) / 2 + 1;
        (4 * down(down(h)), 4 * down(down(w)))
    }

    /// Preprocesses interleaved 8-bit RGB ([`crate::preprocess_rgb8`]) and runs the network.
    pub fn infer_rgb8(&self, rgb: &[u8], h: usize, w: usize) -> Result<P3DepthOutput> {
        let x = crate::preprocess::preprocess_rgb8(rgb, h, w, &self.device)?;
        self.forward(&x)
    }

    /// Runs the network on an ImageNet-normalised (N, 3, H, W) f32 image.
    pub fn forward(&self, x: &Tensor) -> Result<P3DepthOutput> {
        let (_, c, h, w) = x
            .dims4()
            .map_err(|_| P3dError::Input(format!("expected an (N, 3, H, W) image, got {:?}", x.dims())))?;
        if c != 3 {
            return Err(P3dError::Input(format!("expected 3 channels, got {c}")));
        }
        if h < MIN_INPUT_SIZE || w < MIN_INPUT_SIZE {
            return Err(P3dError::ImageTooSmall {
                h,
                w,
                min: MIN_INPUT_SIZE,
            });
        }
        let x = x.to_dtype(self.dtype)?.to_device(&self.device)?;
        use crate::profile::{set_stage, time, Stage};
        set_stage(Stage::Encoder);
        let feats = time(|| "encoder (total)".into(), || self.encoder.forward(&x))?;
        set_stage(Stage::Decoder);
        let layer4 = feats[3].clone();
        let dec = time(|| "decoder (total)".into(), || self.decoder.forward(feats))?;
        set_stage(Stage::Head);
        time(
            || "head: planes, offsets, refinement, fusion (total)".into(),
            || P3DepthOutput::from_features(&self.cfg, layer4, dec.depth_feat, dec.offset_feat),
        )
    }
}

impl P3DepthOutput {
    /// The part of the forward pass after the two decoder heads: plane normalisation,
    /// `depth_init`, seeds and offsets, the iterative refinement, the offset resampling of
    /// the planes and the confidence fusion. `depth_feat` and `offset_feat` are the raw
    /// (N, 4, H, W) head outputs; `encoder_layer4` is only stored.
    pub fn from_features(
        cfg: &P3DepthConfig,
        encoder_layer4: Tensor,
        depth_feat: Tensor,
        offset_feat: Tensor,
    ) -> Result<Self> {
        let (_, c4, fh, fw) = depth_feat.dims4()?;
        if c4 != 4 || offset_feat.dims() != depth_feat.dims() || fh < 2 || fw < 2 {
            return Err(P3dError::Input(format!(
                "expected (N, 4, H>=2, W>=2) depth and offset features, got {:?} and {:?}",
                depth_feat.dims(),
                offset_feat.dims()
            )));
        }
        let dev = depth_feat.device().clone();
        let dev = &dev;
        let dtype = depth_feat.dtype();
        let dec = DecoderOut {
            depth_feat,
            offset_feat,
        };
        // parameterized_disparity
        let (p, q, r, s) = split4(&dec.depth_feat)?;
        let norm = (p.sqr()? + q.sqr()? + r.sqr()?)?.affine(1.0, PLANE_EPS)?.sqrt()?;
        let p = p.div(&norm)?;
        let q = q.div(&norm)?;
        let r = r.div(&norm)?;
        let (_, _, oh, ow) = p.dims4()?;
        let (u, v) = get_coords(oh, ow, false, dev)?;
        let (u, v) = (u.to_dtype(dtype)?, v.to_dtype(dtype)?);
        let disp_init = plane_disparity(&p, &q, &r, &s, &u, &v, cfg.max_depth)?;
        let depth_init = disp_init.recip()?;

        // Offsets and seeds.
        let seed_map = candle_nn::ops::sigmoid(&dec.offset_feat.narrow(1, 0, 1)?)?;
        let mut offset = (dec.offset_feat.narrow(1, 1, 2)?.tanh()? * cfg.offset_threshold)?;
        let offset0 = offset.permute((0, 2, 3, 1))?.contiguous()?;
        let (gu, gv) = get_coords(oh, ow, true, dev)?;
        let (gu, gv) = (gu.to_dtype(dtype)?, gv.to_dtype(dtype)?);
        let n = dec.depth_feat.dim(0)?;
        let grid = Tensor::stack(
            &[
                gu.squeeze(1)?.broadcast_as((n, oh, ow))?,
                gv.squeeze(1)?.broadcast_as((n, oh, ow))?,
            ],
            D::Minus1,
        )?;
        let coords_of = |off_nchw: &Tensor| -> Result<Tensor> {
            let o = off_nchw.permute((0, 2, 3, 1))?;
            Ok((&grid + o)?.clamp(-1.0, 1.0)?.contiguous()?)
        };
        let mut ocoords = coords_of(&offset)?;
        for _ in 0..cfg.iterative_refinement {
            offset = (&offset + grid_sample(&offset, &ocoords, Padding::Zeros)?)?;
            ocoords = coords_of(&offset)?;
        }
        let offset_refined = offset.permute((0, 2, 3, 1))?.contiguous()?;
        let seed_map_offset = grid_sample(&seed_map, &ocoords, Padding::Zeros)?;

        // Planes sampled at the seed pixels (border padding), same formula, no
        // renormalisation.
        let pqrs = Tensor::cat(&[&p, &q, &r, &s], 1)?;
        let pqrs_off = grid_sample(&pqrs, &ocoords, Padding::Border)?;
        let (po, qo, ro, so) = split4(&pqrs_off)?;
        let disp_offset = plane_disparity(&po, &qo, &ro, &so, &u, &v, cfg.max_depth)?;
        let depth_offset = disp_offset.recip()?;

        let (depth_final, confidence) = match cfg.use_confidence {
            Confidence::None => ((&depth_init + &depth_offset)?, None),
            c => {
                let conf = if c == Confidence::Seed {
                    seed_map.clone()
                } else {
                    seed_map_offset.clone()
                };
                let fused = (conf.affine(-1.0, 1.0)?.mul(&depth_init)? + conf.mul(&depth_offset)?)?;
                (fused, Some(conf))
            }
        };

        Ok(P3DepthOutput {
            encoder_layer4,
            depth_feat: dec.depth_feat,
            offset_feat: dec.offset_feat,
            seed_map,
            offset: offset0,
            offset_refined,
            ocoords,
            seed_map_offset,
            p,
            q,
            r,
            s,
            depth_init,
            depth_offset,
            depth_final,
            confidence,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// lpg2 on the upsampled features formed by blocks of rows gives the same bits as on
    /// the whole upsampled image (sizes whose rows are not a multiple of the block).
    #[test]
    fn lpg_of_upsampled_features_in_blocks() {
        let dev = Device::Cpu;
        for (c, h, w) in [(256, 21, 30), (8, 3, 5), (16, 9, 2)] {
            let w4 = (Tensor::randn(0f32, 1., (4, c, 1, 1), &dev).unwrap() / (c as f64).sqrt()).unwrap();
            let lpg = Lpg {
                reduce: Conv2d::new(w4, None, conv_cfg(1, 0), Kernel::Direct),
                ratio: 1,
                max_depth: 10.0,
            };
            let low = Tensor::randn(0f32, 1., (2, c, h, w), &dev).unwrap();
            let bits = |t: Tensor| -> Vec<u32> {
                let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
                v.into_iter().map(f32::to_bits).collect()
            };
            let whole = lpg.forward(&upsample_bilinear2x(&low).unwrap()).unwrap();
            let blocks = lpg.forward_up2x(&low).unwrap();
            assert_eq!(whole.dims(), blocks.dims());
            assert!(bits(whole) == bits(blocks), "{c} channels at {h}x{w}");
        }
    }
}
