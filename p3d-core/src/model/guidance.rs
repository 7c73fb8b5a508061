//! The decoders' blocks (`StructRank_utils/networks.py`): the feature transfer block
//! [`Ftb`], the feature fusion module [`Ffm`] (an encoder feature merged with the coarser
//! decoder output), the adaptive output head [`Ao`], and the local planar guidance [`Lpg`]
//! (`local_planar_guidance`: a feature map as one plane per cell, each expanded to an
//! r x r depth patch), whose maps the depth head takes as extra input channels.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::VarBuilder;

use super::conv::{conv, conv_bn, Build, Conv2d, ConvBn, Kernel};
use super::planes::{split4, PLANE_EPS};
use crate::error::Result;
use crate::ops::{add_act_owned, repeat_interleave2d, resize_nearest, upsample_bilinear2x, Act};

/// Feature transfer block.
pub(super) struct Ftb {
    conv1: Conv2d,
    conv_a: ConvBn, // conv_branch.1 with conv_branch.2 (BN) folded in
    conv_b: Conv2d, // conv_branch.4
}

impl Ftb {
    /// `kernel`: how its 3x3 convolutions are computed (see [`Kernel`]).
    pub(super) fn new(build: Build, vb: VarBuilder, cin: usize, mid: usize, kernel: Kernel) -> Result<Self> {
        let br = vb.pp("conv_branch");
        Ok(Self {
            conv1: conv(build, vb.pp("conv1"), cin, mid, 3, 1, true, kernel)?,
            conv_a: conv_bn(build, br.pp("1"), br.pp("2"), mid, mid, 3, 1, 1, true, kernel)?,
            conv_b: conv(build, br.pp("4"), mid, mid, 3, 1, true, kernel)?,
        })
    }

    pub(super) fn forward(&self, x: &Tensor) -> Result<Tensor> {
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
pub(super) struct Ffm {
    ftb1: Ftb,
    ftb2: Ftb,
}

impl Ffm {
    pub(super) fn new(
        build: Build,
        vb: VarBuilder,
        cin: usize,
        mid: usize,
        out: usize,
        kernel: Kernel,
    ) -> Result<Self> {
        Ok(Self {
            ftb1: Ftb::new(build, vb.pp("ftb1"), cin, mid, kernel)?,
            ftb2: Ftb::new(build, vb.pp("ftb2"), mid, out, kernel)?,
        })
    }

    pub(super) fn forward(&self, low: &Tensor, high: &Tensor) -> Result<Tensor> {
        Ok(upsample_bilinear2x(&self.forward_before_upsampling(low, high)?)?)
    }

    /// The module's output before its closing bilinear x2 upsampling.
    pub(super) fn forward_before_upsampling(&self, low: &Tensor, high: &Tensor) -> Result<Tensor> {
        let x = self.ftb1.forward(low)?;
        let (_, _, h, w) = x.dims4()?;
        // Legacy nearest resize of the coarser input when the sizes differ (odd inputs).
        let high = resize_nearest(high, h, w)?;
        // x is ftb1's fresh output.
        self.ftb2.forward(&add_act_owned(x, &high, Act::None)?)
    }
}

/// Adaptive output module: conv3x3 -> BN -> ELU -> conv3x3 -> bilinear x2.
pub(super) struct Ao {
    conv0: ConvBn,
    conv3: Conv2d,
}

impl Ao {
    pub(super) fn new(build: Build, vb: VarBuilder, cin: usize, out: usize) -> Result<Self> {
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
    pub(super) fn forward_up2x(&self, low: &Tensor, extra: Option<&Tensor>) -> Result<Tensor> {
        let y = self.conv0.forward_act_up2x(low, extra, Act::Elu)?;
        Ok(upsample_bilinear2x(&self.conv3.forward(&y)?)?)
    }
}

/// `local_planar_guidance(256, r, MAX_DEPTH)`: per-cell plane -> r x r depth patch.
pub(super) struct Lpg {
    reduce: Conv2d,
    ratio: usize,
    max_depth: f64,
}

impl Lpg {
    pub(super) fn new(vb: VarBuilder, cin: usize, ratio: usize, max_depth: f64) -> Result<Self> {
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
    pub(super) fn forward(&self, feat: &Tensor) -> Result<Tensor> {
        let plane = self.reduce.forward(feat)?;
        self.depth_from_plane(&plane, feat.device(), feat.dtype())
    }

    /// [`Self::forward`] of `upsample_bilinear2x(low)`, the same values, with the
    /// upsampled features (61 MB at 426x560, the forward's peak when formed whole) formed
    /// 16 rows at a time for the 1x1 reduction. Each output column's product is the
    /// same, whatever the block (tested: `lpg_of_upsampled_features_in_blocks`).
    pub(super) fn forward_up2x(&self, low: &Tensor) -> Result<Tensor> {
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

#[cfg(test)]
mod tests {
    use super::super::conv::conv_cfg;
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
