//! `p3d-core`: the P3Depth network (Patil et al., CVPR 2022) on candle.
//!
//! The modules, in the order the data flows through them:
//!
//! * [`config`]: [`P3DepthConfig`] mirrors the official yaml (`MODEL.*`, `DATA.MAX_DEPTH`);
//!   [`MIN_INPUT_SIZE`].
//! * [`preprocess`] turns RGB pixels into the normalised input tensor, and outputs back into
//!   plain vectors.
//! * [`weights`] reads `.safetensors`, `.pth` and Lightning `.ckpt` files, checks them
//!   strictly against the schema, converts them, builds the network from them, and
//!   generates the deterministic test weights `p3d-testweights-v1`; [`prepared`] keeps a
//!   checkpoint's converted operands in a file for the next process.
//! * [`model`]: [`P3Depth`], one file per block of the paper (encoder, decoder and its
//!   guidance blocks, planes, offsets and refinement, fusion, and the convolution layers);
//!   [`P3Depth::forward`] returns a [`P3DepthOutput`] with every intermediate (planes,
//!   offsets, seed/confidence map, initial/offset/final depth).
//! * [`ops`]: the CPU kernels, one file per family: `grid_sample` and the PyTorch-exact
//!   resizes, the convolutions (direct, Winograd F(2x2,3x3) and F(4x4,3x3), 1x1 as one
//!   matrix product, AMX), the fused bias/BatchNorm/activation.
//! * [`amx`] runs those matrix products on Intel AMX at float32 accuracy (the bf16x3 split)
//!   where the CPU has it; `P3D_AMX=off` keeps them on float32 `gemm`.
//! * [`profile`] times the forward's stages (`P3D_PROFILE=1`); [`error`] is the error type.
//!
//! Typical use (the CLI's `infer`):
//!
//! ```text
//! let cfg = P3DepthConfig::nyu();                       // or ::kitti(), or fields by hand
//! let model = p3d_core::load_model_auto("p3depth.ckpt", &cfg, &Device::Cpu)?;
//! let out = model.infer_rgb8(&rgb, h, w)?;              // or model.forward(&normalised)
//! let (oh, ow, depth) = p3d_core::preprocess::map_to_vec(&out.depth_final)?;
//! // out.confidence, out.offset_refined, out.p/q/r/s, out.depth_init, ... likewise
//! ```
//!
//! A whole forward, runnable: the test weights for the smallest backbone (ResNet-50; the
//! BatchNorm statistics, which the spec does not generate, set to the identity) on a small
//! image.
//!
//! ```rust
//! use p3d_core::weights::{model_from_state_dict, schema, ParamKind};
//! use p3d_core::{Backbone, DType, Device, P3Depth, P3DepthConfig, StateDict, Tensor};
//!
//! # fn main() -> p3d_core::Result<()> {
//! let cfg = P3DepthConfig { backbone: Backbone::ResNet50, ..P3DepthConfig::nyu() };
//! let mut bn = StateDict::new();
//! for p in schema(&cfg).into_iter().filter(|p| p.kind.is_batchnorm()) {
//!     let t = match p.kind {
//!         ParamKind::BnWeight | ParamKind::BnRunningVar => Tensor::ones(p.shape, DType::F32, &Device::Cpu)?,
//!         _ => Tensor::zeros(p.shape, DType::F32, &Device::Cpu)?,
//!     };
//!     bn.insert(p.key, t);
//! }
//! let sd = p3d_core::testweights_v1(&cfg, &bn)?;
//! let model = model_from_state_dict(sd, &cfg, &Device::Cpu)?;
//!
//! let (h, w) = (38, 50); // at least MIN_INPUT_SIZE on each side
//! let rgb = vec![128u8; h * w * 3];
//! let out = model.infer_rgb8(&rgb, h, w)?;
//! assert_eq!(P3Depth::output_size(h, w), (40, 52));
//! assert_eq!(out.depth_final.dims(), &[1, 1, 40, 52]);
//! let (oh, ow, depth) = p3d_core::map_to_vec(&out.depth_final)?;
//! assert_eq!((oh, ow, depth.len()), (40, 52, 40 * 52));
//! // Depths come from disparities of at least 1/MAX_DEPTH.
//! assert!(depth.iter().all(|d| d.is_finite() && *d > 0.0));
//! # Ok(())
//! # }
//! ```
//!
//! The output is `P3Depth::output_size(h, w)` = 4*ceil(h/4) x 4*ceil(w/4), as in the
//! official model (e.g. 108x140 for a 106x140 input); inputs must be at least
//! [`MIN_INPUT_SIZE`] pixels on each side.
//!
//! The port is faithful to the official code, quirks included (in-place ELU in the FTB
//! block, legacy nearest resizes, the `get_coords` pixel coordinates); see the comments at
//! each quirk.

pub mod amx;
pub mod config;
pub mod error;
mod hash;
pub mod model;
pub mod ops;
pub mod prepared;
pub mod preprocess;
pub mod profile;
pub mod weights;

pub use candle_core::{DType, Device, Tensor};
pub use candle_nn::VarBuilder;
pub use config::{Backbone, Confidence, P3DepthConfig};
pub use error::{P3dError, Result};
pub use model::{ModelOptions, P3Depth, P3DepthOutput, MIN_INPUT_SIZE};
pub use prepared::PreparedStatus;
pub use preprocess::{
    map_to_vec, offsets_to_vecs, preprocess_rgb8, preprocess_rgb_f32, IMAGENET_MEAN, IMAGENET_STD,
};
pub use weights::{
    convert_checkpoint, load_model, load_model_auto, load_model_prepared, model_from_weights_file,
    read_state_dict, testweights_from_file, testweights_v1, StateDict, WeightsFile,
};
