//! Weights: the architecture's parameter schema, reading `.safetensors` / `.pth` / `.ckpt`
//! files, key normalisation, strict checking, conversion and the deterministic test
//! weights `p3d-testweights-v1`.
//!
//! One file per seam: `schema` (the parameter keys and shapes), `check` (key
//! normalisation, the strict check, the architecture from the keys), `file` (a mapped
//! weights file: safetensors read and written there, PyTorch zips by `torch`, both indexed
//! into `stored`), `load` (the network from a file or state dict), `testweights`.

mod check;
mod file;
mod load;
mod schema;
mod stored;
mod testweights;
mod torch;

pub use crate::hash::fnv1a64;
pub use check::{canonical_key, canonicalize, check_state_dict, infer_architecture, is_ignored_key};
pub use file::{convert_checkpoint, read_state_dict, save_safetensors, WeightsFile};
pub use load::{
    load_model, load_model_auto, load_model_prepared, model_from_state_dict,
    model_from_state_dict_with_options, model_from_weights_file, model_from_weights_file_prepared,
};
pub use schema::{schema, ParamKind, ParamSpec};
pub use stored::StateDict;
pub use testweights::{
    testweights_from_file, testweights_stream, testweights_tensor, testweights_v1, TESTWEIGHTS_SPEC,
};
