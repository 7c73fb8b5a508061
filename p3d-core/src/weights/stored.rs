//! What the readers share: the state dict type, where one tensor of a weights file lies
//! ([`Stored`]), and the error that names the file.

use std::collections::HashMap;
use std::path::Path;

use candle_core::Tensor;

use crate::error::P3dError;

/// A state dict: tensor name -> tensor.
pub type StateDict = HashMap<String, Tensor>;

pub(super) fn file_err(path: &Path, reason: impl Into<String>) -> P3dError {
    P3dError::WeightsFile {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Where one tensor of a weights file lies.
pub(super) enum Stored {
    Safetensors {
        dtype: safetensors::Dtype,
        shape: Vec<usize>,
        /// Byte range in the mapped file.
        start: usize,
        len: usize,
    },
    /// A stored (uncompressed) storage entry of a torch zip.
    Zip(candle_core::pickle::TensorInfo),
    /// Read already: a compressed zip storage, or a state dict given in memory.
    Tensor(Tensor),
}

impl Stored {
    pub(super) fn shape(&self) -> &[usize] {
        match self {
            Stored::Safetensors { shape, .. } => shape,
            Stored::Zip(info) => info.layout.dims(),
            Stored::Tensor(t) => t.dims(),
        }
    }
}
