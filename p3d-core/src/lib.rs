//! `p3d-core`: the P3Depth network (Patil et al., CVPR 2022) on candle.
//!
//! * [`P3DepthConfig`] mirrors the official yaml (`MODEL.*`, `DATA.MAX_DEPTH`).
//! * [`P3Depth`] is the network; [`P3Depth::forward`] returns a [`P3DepthOutput`] with every
//!   intermediate (planes, offsets, seed/confidence map, initial/offset/final depth).
//! * [`weights`] reads `.safetensors`, `.pth` and Lightning `.ckpt` files, checks them
//!   strictly, converts them, and generates the deterministic test weights
//!   `p3d-testweights-v1`.
//! * [`ops`] holds `grid_sample`, the PyTorch-exact resizes and the convolutions (Winograd
//!   F(2x2,3x3), 1x1 as one matrix product).
//! * [`amx`] runs those matrix products on Intel AMX at float32 accuracy (the bf16x3 split)
//!   where the CPU has it; `P3D_AMX=off` keeps them on float32 `gemm`.
//! * [`preprocess`] turns RGB pixels into the normalised input tensor.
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
