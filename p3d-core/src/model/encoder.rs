//! The encoder: the official Bottleneck ResNet (`StructRank_utils/resnet.py`, torchvision
//! "v1.5"), whose layer1..layer4 features (strides 4, 8, 16 and 32) both decoders take.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use super::conv::{conv_bn, Build, ConvBn, Kernel};
use crate::error::Result;
use crate::ops::{add_act_owned, Act};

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
    /// `fold`: fold the BatchNorms into the convolutions (see [`ModelOptions`](super::ModelOptions)).
    pub fn new(vb: VarBuilder, blocks: [usize; 4], fold: bool) -> Result<Self> {
        Self::build(vb, blocks, Build { fold, ..Build::PLAIN })
    }

    pub(super) fn build(vb: VarBuilder, blocks: [usize; 4], build: Build) -> Result<Self> {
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
