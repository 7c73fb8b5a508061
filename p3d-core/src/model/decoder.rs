//! The decoder's two branches: a shared bottleneck on the encoder's 1/32 features, then per
//! branch three feature fusion modules up to 1/4 resolution and an adaptive output head,
//! upsampled to the output size. The depth branch gives the 4 plane-coefficient channels
//! (its head also reads the local planar guidance maps, with MULTISCALE_ADJUSTMENT), the
//! offset branch the seed logit and the 2 offset channels.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use super::conv::{conv, Build, Conv2d, Kernel};
use super::guidance::{Ao, Ffm, Ftb, Lpg};
use crate::config::P3DepthConfig;
use crate::error::{P3dError, Result};
use crate::ops::{resize_nearest, upsample_bilinear2x};

/// The decoder (`decoder.*`): the bottleneck, the offset and the depth branch.
pub(super) struct Decoder {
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

/// The raw (N, 4, H, W) outputs of the two heads.
pub(super) struct DecoderOut {
    pub(super) depth_feat: Tensor,
    pub(super) offset_feat: Tensor,
}

impl Decoder {
    pub(super) fn new(vb: VarBuilder, cfg: &P3DepthConfig, build: Build) -> Result<Self> {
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
    pub(super) fn forward(&self, f: Vec<Tensor>) -> Result<DecoderOut> {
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
