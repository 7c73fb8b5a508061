//! The network's convolution layers and how each is computed. [`Conv2d`] picks per layer,
//! at load time, a kernel of [`crate::ops`] ([`Kernel`]: Winograd F(2x2,3x3) or F(4x4,3x3),
//! 1x1 as one matrix product, shifted or im2col products, on float32 `gemm` or on AMX) and
//! keeps the weights in the form that kernel reads, made at load time or mapped from a
//! prepared-weights file ([`crate::prepared`]); [`ConvBn`] is a convolution with its
//! eval-mode BatchNorm, folded or kept as PyTorch evaluates it.

use candle_core::{DType, Module, Tensor};
use candle_nn::{Conv2dConfig, VarBuilder};

use crate::error::Result;
use crate::ops::{upsample_bilinear2x, Act};
use crate::prepared::Prepared;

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
pub(super) enum Kernel {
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
pub(super) struct Conv2d {
    w: ConvWeights,
    b: Option<Tensor>,
    cfg: Conv2dConfig,
}

impl Conv2d {
    /// `kernel`: the algorithm asked for; each falls back to the direct convolution where
    /// it does not apply (not stride-1 3x3, not CPU/f32, `P3D_CONV3X3=direct`).
    pub(super) fn new(w: Tensor, b: Option<Tensor>, cfg: Conv2dConfig, kernel: Kernel) -> Self {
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
    pub(super) fn forward_act(&self, x: &Tensor, act: Act) -> candle_core::Result<Tensor> {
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

/// PyTorch's BatchNorm2d default eps.
pub const BN_EPS: f64 = 1e-5;

pub(super) fn conv_cfg(stride: usize, padding: usize) -> Conv2dConfig {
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
pub(super) struct ConvBn {
    conv: Conv2d,
    post: Option<(Tensor, Tensor)>,
}

impl ConvBn {
    pub(super) fn forward_act(&self, x: &Tensor, act: Act) -> candle_core::Result<Tensor> {
        match &self.post {
            None => self.conv.forward_act(x, act),
            Some((a, t)) => self.conv.conv_affine(x, Some(a), Some(t), act),
        }
    }

    /// [`Self::forward_act`] of `cat([upsample_bilinear2x(low), extra], 1)`
    /// ([`Conv2d::conv_affine_up2x`]).
    pub(super) fn forward_act_up2x(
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
pub(super) fn conv_bn(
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
pub(super) fn conv(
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
pub(super) struct Build<'a> {
    pub(super) fold: bool,
    pub(super) prepared: Option<&'a Prepared>,
}

impl Build<'_> {
    /// Unfolded, nothing prepared.
    pub(super) const PLAIN: Build<'static> = Build {
        fold: false,
        prepared: None,
    };
}
