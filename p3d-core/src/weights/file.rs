//! A weights file, memory-mapped and indexed ([`WeightsFile`]): `.safetensors` (read here)
//! or a PyTorch zip ([`super::torch`]), recognised by content; each tensor copied out only
//! when it is taken. Also the safetensors writer and the conversion of any checkpoint to it.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use candle_core::{Device, Tensor};

use super::check::{canonical_key, canonicalize, is_ignored_key};
use super::stored::{file_err, StateDict, Stored};
use super::torch::{index_torch_zip, zip_tensor, ZipEntry};
use crate::error::Result;

/// Maps a weights file into memory (read only): its tensors are read in place, without a
/// whole-file read buffer.
fn map_file(path: &Path) -> Result<memmap2::Mmap> {
    let f = std::fs::File::open(path).map_err(|e| file_err(path, e.to_string()))?;
    // SAFETY: the mapping is only read. If another process truncates the file meanwhile,
    // reading the lost pages faults (SIGBUS), as with any memory-mapped reader; weights files
    // are not written while being loaded.
    unsafe { memmap2::Mmap::map(&f) }.map_err(|e| file_err(path, format!("cannot map: {e}")))
}

/// The place of every tensor in a mapped safetensors file (the header checked: every
/// tensor lies inside the file).
fn index_safetensors(path: &Path, map: &memmap2::Mmap) -> Result<HashMap<String, Stored>> {
    let bytes: &[u8] = map;
    if bytes.len() < 8 {
        return Err(file_err(path, "truncated safetensors file (no header)"));
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap());
    if n > (bytes.len() as u64 - 8) {
        return Err(file_err(
            path,
            format!(
                "truncated safetensors file: header says {n} bytes, file has {}",
                bytes.len() - 8
            ),
        ));
    }
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| file_err(path, format!("invalid safetensors file (truncated?): {e}")))?;
    // Every tensor is read: start the kernel's read-ahead of the whole file (a no-op when it
    // is cached).
    let _ = map.advise(memmap2::Advice::WillNeed);
    Ok(st
        .tensors()
        .into_iter()
        .map(|(name, view)| {
            let data = view.data();
            let stored = Stored::Safetensors {
                dtype: view.dtype(),
                shape: view.shape().to_vec(),
                start: data.as_ptr() as usize - bytes.as_ptr() as usize,
                len: data.len(),
            };
            (name, stored)
        })
        .collect())
}

/// Reads every tensor of a weights file as stored (keys untouched, `net.coords` and
/// `num_batches_tracked` included): `.safetensors`, or a PyTorch zip (`torch.save`,
/// `.pth`/`.pt`/`.ckpt`), either a plain state dict or a checkpoint dict holding it under
/// `state_dict` (Lightning) / `model_state_dict` / `model`. The format is recognised by
/// content, not extension.
pub fn read_state_dict(path: impl AsRef<Path>) -> Result<StateDict> {
    WeightsFile::open(path)?.into_state_dict()
}

/// The mapped bytes that [`Stored`] entries point into.
pub(super) struct Mapped {
    path: std::path::PathBuf,
    map: Option<memmap2::Mmap>,
    zip: HashMap<String, ZipEntry>,
}

impl Mapped {
    /// Copies one tensor out of the file (the only copy a weight goes through before its
    /// layer converts it).
    pub(super) fn read(&self, name: &str, stored: Stored) -> Result<Tensor> {
        let bytes: &[u8] = self.map.as_deref().unwrap_or(&[]);
        let err = |e: String| file_err(&self.path, format!("tensor {name}: {e}"));
        match stored {
            Stored::Tensor(t) => Ok(t),
            Stored::Safetensors {
                dtype,
                shape,
                start,
                len,
            } => {
                let view = safetensors::tensor::TensorView::new(dtype, shape, &bytes[start..start + len])
                    .map_err(|e| err(e.to_string()))?;
                candle_core::safetensors::Load::load(&view, &Device::Cpu).map_err(|e| err(e.to_string()))
            }
            Stored::Zip(info) => {
                let entry = self
                    .zip
                    .get(&info.path)
                    .ok_or_else(|| err(format!("storage {} missing from the archive", info.path)))?;
                zip_tensor(&info, &bytes[entry.start..entry.start + entry.len]).map_err(err)
            }
        }
    }
}

/// A weights file, memory-mapped, each tensor read out of the mapping only when it is
/// taken: building the network from it ([`model_from_weights_file`](crate::weights::model_from_weights_file)) holds one layer's
/// float32 copy at a time instead of a copy of the whole model (338 MB for ResNet-101),
/// which on a VM costs a page fault per 4 KiB. `.safetensors` or a PyTorch zip, recognised
/// by content (see [`read_state_dict`]); the file's structure is checked when opened.
pub struct WeightsFile {
    pub(super) mapped: Mapped,
    pub(super) tensors: HashMap<String, Stored>,
}

impl WeightsFile {
    /// Maps and indexes `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mut head = [0u8; 8];
        let n = {
            let mut f = std::fs::File::open(path).map_err(|e| file_err(path, e.to_string()))?;
            let mut n = 0;
            while n < 8 {
                match f.read(&mut head[n..]) {
                    Ok(0) => break,
                    Ok(k) => n += k,
                    Err(e) => return Err(file_err(path, e.to_string())),
                }
            }
            n
        };
        if n == 0 {
            return Err(file_err(path, "empty file"));
        }
        if head[0] == 0x80 {
            return Err(file_err(
                path,
                "legacy (pre-1.6, non-zip) PyTorch pickle; re-save it with a recent torch.save",
            ));
        }
        if !head.starts_with(b"PK") && n < 8 {
            return Err(file_err(path, "unknown or truncated weights file"));
        }
        let map = map_file(path)?;
        let (zip, tensors) = if head.starts_with(b"PK") {
            index_torch_zip(path, &map)?
        } else {
            (HashMap::new(), index_safetensors(path, &map)?)
        };
        Ok(Self {
            mapped: Mapped {
                path: path.to_path_buf(),
                map: Some(map),
                zip,
            },
            tensors,
        })
    }

    /// A state dict already in memory, as a weights source.
    pub fn from_state_dict(sd: StateDict) -> Self {
        Self {
            mapped: Mapped {
                path: "<state dict>".into(),
                map: None,
                zip: HashMap::new(),
            },
            tensors: sd.into_iter().map(|(k, t)| (k, Stored::Tensor(t))).collect(),
        }
    }

    /// Tensor names, as stored.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// A tensor's shape, without reading it.
    pub fn shape(&self, key: &str) -> Option<&[usize]> {
        self.tensors.get(key).map(Stored::shape)
    }

    /// Canonical keys (see [`canonicalize`]).
    pub fn canonicalize(mut self) -> Self {
        self.tensors = std::mem::take(&mut self.tensors)
            .into_iter()
            .filter_map(|(k, v)| {
                let c = canonical_key(&k).to_string();
                (!is_ignored_key(&c)).then_some((c, v))
            })
            .collect();
        self
    }

    /// Reads every tensor (one copy per tensor, on all threads).
    pub fn into_state_dict(self) -> Result<StateDict> {
        use rayon::prelude::*;
        let mapped = &self.mapped;
        self.tensors
            .into_par_iter()
            .map(|(name, stored)| {
                let t = mapped.read(&name, stored)?;
                Ok((name, t))
            })
            .collect()
    }

    pub(super) fn shape_index(&self) -> HashMap<&str, &[usize]> {
        self.tensors
            .iter()
            .map(|(k, v)| (k.as_str(), v.shape()))
            .collect()
    }
}

/// Writes a state dict as safetensors (tensors made contiguous).
pub fn save_safetensors(sd: &StateDict, path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    let sd: HashMap<String, Tensor> = sd
        .iter()
        .map(|(k, v)| Ok((k.clone(), v.contiguous()?)))
        .collect::<Result<_>>()?;
    candle_core::safetensors::save(&sd, path).map_err(|e| file_err(path, e.to_string()))
}

/// Converts any supported checkpoint to `.safetensors` with canonical keys (prefixes
/// stripped, `coords`/`num_batches_tracked` dropped, values as stored). Returns the number
/// of tensors written.
pub fn convert_checkpoint(input: impl AsRef<Path>, output: impl AsRef<Path>) -> Result<usize> {
    let sd = canonicalize(read_state_dict(input)?);
    save_safetensors(&sd, output)?;
    Ok(sd.len())
}
