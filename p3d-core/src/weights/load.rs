//! The network built from a weights file or a state dict, strictly checked first, each
//! tensor handed to its layer once and then forgotten ([`TakeOnce`]); with a
//! prepared-weights cache for [`load_model_prepared`].

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

use super::check::{check_shapes, infer_from_keys};
use super::file::{Mapped, WeightsFile};
use super::stored::{StateDict, Stored};
use crate::config::P3DepthConfig;
use crate::error::Result;
use crate::model::{ModelOptions, P3Depth};
use crate::prepared::{Prepared, PreparedStatus};

/// Builds the network from a state dict (any prefix), checking it strictly first.
pub fn model_from_state_dict(sd: StateDict, cfg: &P3DepthConfig, device: &Device) -> Result<P3Depth> {
    model_from_state_dict_with_options(sd, cfg, device, ModelOptions::default())
}

/// [`model_from_state_dict`] with explicit [`ModelOptions`].
pub fn model_from_state_dict_with_options(
    sd: StateDict,
    cfg: &P3DepthConfig,
    device: &Device,
    opts: ModelOptions,
) -> Result<P3Depth> {
    model_from_weights_file(WeightsFile::from_state_dict(sd), cfg, device, opts)
}

/// Builds the network from a mapped weights file (any prefix), checking it strictly first;
/// each tensor is copied out of the file as its layer is built.
pub fn model_from_weights_file(
    file: WeightsFile,
    cfg: &P3DepthConfig,
    device: &Device,
    opts: ModelOptions,
) -> Result<P3Depth> {
    model_from_weights_file_prepared(file, cfg, device, opts, None)
}

/// [`model_from_weights_file`] with the AMX operands from (or recorded into) `prepared`
/// ([`P3Depth::new_prepared`]).
pub fn model_from_weights_file_prepared(
    file: WeightsFile,
    cfg: &P3DepthConfig,
    device: &Device,
    opts: ModelOptions,
    prepared: Option<&Prepared>,
) -> Result<P3Depth> {
    cfg.validate()?;
    let file = file.canonicalize();
    check_shapes(&file.shape_index(), cfg)?;
    let vb = VarBuilder::from_backend(
        Box::new(TakeOnce {
            mapped: file.mapped,
            tensors: std::sync::Mutex::new(file.tensors),
        }),
        DType::F32,
        device.clone(),
    );
    P3Depth::new_prepared(vb, cfg, opts, prepared)
}

/// The weights as a [`VarBuilder`] backend that hands each tensor out once and forgets
/// it: the network converts most weights (Winograd filters, packed AMX operands), and an
/// original kept until the whole network is built would hold its memory, so that each
/// converted layer needed fresh pages (the page faults were half of the build time). A
/// tensor still in the mapped file is copied out only now, into memory the previous
/// layer's original just gave back.
struct TakeOnce {
    mapped: Mapped,
    tensors: std::sync::Mutex<HashMap<String, Stored>>,
}

impl TakeOnce {
    fn take(&self, name: &str) -> candle_core::Result<Tensor> {
        let stored = {
            let mut map = self.tensors.lock().unwrap_or_else(|e| e.into_inner());
            map.remove(name).ok_or_else(|| {
                candle_core::Error::CannotFindTensor {
                    path: name.to_string(),
                }
                .bt()
            })?
        };
        self.mapped
            .read(name, stored)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }
}

impl candle_nn::var_builder::SimpleBackend for TakeOnce {
    fn get(
        &self,
        s: candle_core::Shape,
        name: &str,
        _: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let t = self.take(name)?;
        if t.shape() != &s {
            candle_core::bail!("shape mismatch for {name}: expected {s:?}, got {:?}", t.shape());
        }
        t.to_device(dev)?.to_dtype(dtype)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        self.take(name)?.to_device(dev)?.to_dtype(dtype)
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.tensors
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .contains_key(name)
    }
}

/// Maps a weights file ([`WeightsFile`]) and builds the network from it.
pub fn load_model(path: impl AsRef<Path>, cfg: &P3DepthConfig, device: &Device) -> Result<P3Depth> {
    model_from_weights_file(WeightsFile::open(path)?, cfg, device, ModelOptions::default())
}

/// As [`load_model`], with the backbone and MULTISCALE_ADJUSTMENT taken from the weights
/// ([`infer_architecture`](crate::weights::infer_architecture)); the numeric settings (MAX_DEPTH, ...) come from `base`.
pub fn load_model_auto(path: impl AsRef<Path>, base: &P3DepthConfig, device: &Device) -> Result<P3Depth> {
    let file = WeightsFile::open(path)?.canonicalize();
    let cfg = infer_from_keys(|k| file.shape(k).is_some(), file.keys(), base);
    model_from_weights_file(file, &cfg, device, ModelOptions::default())
}

/// [`load_model_auto`] with a prepared-weights cache in `cache_dir` ([`crate::prepared`]):
/// the AMX layers' packed operands (without AMX, the float32 Winograd filters) are mapped
/// from the file an earlier process made for this checkpoint, or made as usual and written
/// there for the next one. The same network, bit for bit. Off the CPU, or with `cache_dir` None, this is
/// `load_model_auto` (status None). A cache that cannot be written is reported in the
/// status, not an error.
pub fn load_model_prepared(
    path: impl AsRef<Path>,
    base: &P3DepthConfig,
    device: &Device,
    cache_dir: Option<&Path>,
) -> Result<(P3Depth, Option<PreparedStatus>)> {
    let path = path.as_ref();
    let file = WeightsFile::open(path)?.canonicalize();
    let cfg = infer_from_keys(|k| file.shape(k).is_some(), file.keys(), base);
    let opts = ModelOptions::default();
    let prepared = match cache_dir {
        Some(dir) if device.is_cpu() => {
            Some(Prepared::open(dir, path, opts.fold_batchnorm).map_err(|e| e.to_string()))
        }
        _ => None,
    };
    let model = model_from_weights_file_prepared(
        file,
        &cfg,
        device,
        opts,
        prepared.as_ref().and_then(|p| p.as_ref().ok()),
    )?;
    let status = prepared.map(|p| match p {
        Ok(p) => p.finish(),
        Err(e) => PreparedStatus::NotWritten(e),
    });
    Ok((model, status))
}

impl P3Depth {
    /// See [`model_from_state_dict`].
    pub fn from_state_dict(sd: StateDict, cfg: &P3DepthConfig, device: &Device) -> Result<Self> {
        model_from_state_dict(sd, cfg, device)
    }

    /// See [`load_model`].
    pub fn from_file(path: impl AsRef<Path>, cfg: &P3DepthConfig, device: &Device) -> Result<Self> {
        load_model(path, cfg, device)
    }
}
