//! The P3Depth network (`StructRankNetPQRS` with PQRS and OFFSET on), as the official
//! code computes it in eval mode. BatchNorm is evaluated as PyTorch does (`x * alpha +
//! beta`) or, with [`ModelOptions::fold_batchnorm`], folded into the preceding convolution.
//!
//! Module and key names follow the official checkpoint (without the Lightning `net.`
//! prefix): `encoder.layer3.22.conv2.weight`, `decoder.ffm0_depth.ftb1.conv_branch.2.bias`,
//! `decoder.lpg5.reduce_feat.weight`, ...
//!
//! The forward pass, block by block (one file each):
//!
//! 1. `encoder`: the ResNet encoder, features at strides 4 to 32;
//! 2. `decoder`: the two decoder branches (depth and offset) of feature fusion modules,
//!    built from the blocks in `guidance` (FTB, FFM, the output heads and the local
//!    planar guidance);
//! 3. `planes`: the depth branch's output as normalised planes, and `depth_init`;
//! 4. `offsets`: the offset branch's seed map and offsets, and their cascaded refinement;
//! 5. `planes` again: the planes read at the seeds, `depth_offset`;
//! 6. `fusion`: the confidence fusion of the two depths.
//!
//! `conv` holds the convolution layers all blocks are made of.

mod conv;
mod decoder;
mod encoder;
mod fusion;
mod guidance;
mod offsets;
mod planes;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

use crate::config::P3DepthConfig;
pub use crate::config::MIN_INPUT_SIZE;
use crate::error::{P3dError, Result};
use crate::prepared::Prepared;
use conv::Build;
pub use conv::BN_EPS;
use decoder::Decoder;
pub use encoder::ResNetEncoder;
use offsets::Seeds;
use planes::Planes;
pub use planes::{get_coords, PLANE_EPS};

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
    /// The paper's pipeline: the encoder, the two decoder branches, then
    /// [`P3DepthOutput::from_features`] (planes, seeds and offsets, refinement, fusion).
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
        // Planes: (p, q, r) normalised, each pixel's depth from its own plane.
        let planes = Planes::from_features(&depth_feat)?;
        let depth_init = planes.depth(cfg.max_depth)?;
        // Offsets and seeds, then the cascaded refinement of the offsets.
        let seeds = Seeds::from_features(&offset_feat, cfg.offset_threshold)?;
        let refined = seeds.refine(cfg.iterative_refinement)?;
        // The planes of the seed pixels, and the fusion of the two depths.
        let depth_offset = planes.depth_at(&refined.ocoords, cfg.max_depth)?;
        let (depth_final, confidence) = fusion::fuse(
            cfg.use_confidence,
            &seeds.seed_map,
            &refined.seed_map_offset,
            &depth_init,
            &depth_offset,
        )?;
        let Planes { p, q, r, s, .. } = planes;
        Ok(P3DepthOutput {
            encoder_layer4,
            depth_feat,
            offset_feat,
            seed_map: seeds.seed_map,
            offset: seeds.offset0,
            offset_refined: refined.offset_refined,
            ocoords: refined.ocoords,
            seed_map_offset: refined.seed_map_offset,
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
