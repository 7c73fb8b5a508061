//! The PyTorch zip reader (`torch.save`: `.pth`, `.pt`, Lightning `.ckpt`): the pickle is
//! parsed (safely: candle's reader, no code run) and the state dict found in it; only its
//! storages are checked and read, in place where they are stored uncompressed.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use candle_core::{Device, Tensor};

use super::stored::{file_err, Stored};
use crate::error::Result;

/// Keys that may hold the state dict inside a checkpoint dict, in order of preference.
const NESTED_KEYS: [&str; 4] = ["state_dict", "model_state_dict", "model", "net"];

/// Where a stored (not compressed) zip entry's bytes lie in the mapped file.
pub(super) struct ZipEntry {
    pub(super) start: usize,
    pub(super) len: usize,
}

type TorchZip<'a> = zip::ZipArchive<std::io::Cursor<&'a [u8]>>;

/// Opens a mapped torch zip (`torch.save`: `.pth`, `.pt`, `.ckpt`).
///
/// Quirk of the zip crate (9.x), copied around here only: its archive-offset detection
/// takes the central directory to start at the end record minus the directory's size, but
/// torch writes a zip64 end record and locator (76 bytes) between the two, so when the first
/// directory header is itself 76 bytes long (`<stem>/data.pkl` with a 21-character file
/// stem, e.g. `model_epoch_24_nyu_v2.pth`) it lands on the second header and rejects the
/// archive. torch.save writes nothing before the archive, so offset 0 is tried first; the
/// detection remains the fallback for archives behind a prefix.
fn open_torch_zip<'a>(path: &Path, bytes: &'a [u8]) -> Result<TorchZip<'a>> {
    use zip::read::{ArchiveOffset, Config};
    let at_start = Config {
        archive_offset: ArchiveOffset::Known(0),
    };
    zip::ZipArchive::with_config(at_start, std::io::Cursor::new(bytes))
        .or_else(|_| zip::ZipArchive::new(std::io::Cursor::new(bytes)))
        .map_err(|e| {
            file_err(
                path,
                format!("not a complete PyTorch zip archive (truncated?): {e}"),
            )
        })
}

/// One entry of a torch zip, where its data lies (bounds checked) and its CRC-32.
struct RawEntry {
    start: usize,
    len: usize,
    crc: u32,
    stored: bool,
}

/// Finds one entry. Only the entries asked for are looked up: finding where an entry's
/// data starts reads its local header, which lies next to its data, so a lookup of every
/// entry would touch the whole file (from disk, when it is not cached).
fn zip_entry(path: &Path, zip: &mut TorchZip, name: &str, file_len: usize) -> Result<Option<RawEntry>> {
    let Some(i) = zip.index_for_name(name) else {
        return Ok(None);
    };
    let entry = zip
        .by_index_raw(i)
        .map_err(|e| file_err(path, format!("damaged zip entry {name} (truncated?): {e}")))?;
    let start = entry
        .data_start()
        .ok_or_else(|| file_err(path, format!("damaged zip entry {name}")))? as usize;
    let len = entry.compressed_size() as usize;
    if start.checked_add(len).is_none_or(|end| end > file_len) {
        return Err(file_err(path, format!("cannot read {name} (truncated?)")));
    }
    Ok(Some(RawEntry {
        start,
        len,
        crc: entry.crc32(),
        stored: entry.compression() == zip::CompressionMethod::Stored,
    }))
}

/// Reads a whole zip entry through the zip crate (decompressed, CRC-checked at its end).
fn read_zip_entry(path: &Path, zip: &mut TorchZip, name: &str) -> Result<Vec<u8>> {
    let mut entry = zip
        .by_name(name)
        .map_err(|e| file_err(path, format!("damaged zip entry {name}: {e}")))?;
    // Not sized from the header's claim: a damaged one can say 4 GiB (found by fuzzing).
    let mut out = Vec::new();
    entry
        .read_to_end(&mut out)
        .map_err(|e| file_err(path, format!("cannot read {name} (damaged or truncated?): {e}")))?;
    Ok(out)
}

/// Every pickle of a torch zip (`<dir>/data.pkl`, normally one), parsed, with its folder
/// (storage entries are named `<dir>/data/<key>`). A scripted module's pickle gives its
/// attribute dict, as candle's reader does.
fn torch_pickles(
    path: &Path,
    zip: &mut TorchZip,
) -> Result<Vec<(std::path::PathBuf, candle_core::pickle::Object)>> {
    use candle_core::pickle::{Object, Stack};
    let names: Vec<String> = zip
        .file_names()
        .filter_map(|n| n.ok())
        .filter(|n| n.ends_with("data.pkl"))
        .map(|n| n.into_owned())
        .collect();
    let is_torch_module = |callable: &Object| {
        matches!(callable, Object::Reduce { callable, .. }
            if matches!(&**callable, Object::Class { module_name, class_name }
                if module_name == "__torch__" && class_name == "Module"))
    };
    let mut out = Vec::new();
    for name in names {
        let data = read_zip_entry(path, zip, &name)?;
        let mut stack = Stack::empty();
        let obj = stack
            .read_loop(&mut std::io::Cursor::new(&data))
            .and_then(|()| stack.finalize())
            .map_err(|e| file_err(path, format!("cannot read the pickle {name}: {e}")))?;
        let obj = match obj {
            Object::Build { callable, args } if is_torch_module(&callable) => *args,
            obj => obj,
        };
        let dir = std::path::PathBuf::from(name.strip_suffix(".pkl").unwrap_or(&name));
        out.push((dir, obj));
    }
    Ok(out)
}

/// The tensors of a pickled dict (other values skipped), or none if `obj` is no dict.
fn pickled_tensors(obj: &candle_core::pickle::Object, dir: &Path) -> Vec<candle_core::pickle::TensorInfo> {
    use candle_core::pickle::Object;
    let Object::Dict(items) = obj else {
        return Vec::new();
    };
    items
        .iter()
        // Only a reduce can be a tensor: the other values (a training checkpoint's whole
        // optimizer state among them) are not copied to find that out.
        .filter(|(_, v)| matches!(v, Object::Reduce { .. }))
        .filter_map(|(k, v)| v.clone().into_tensor_info(k.clone(), dir).ok().flatten())
        .collect()
}

/// `obj[key]` for a pickled dict with string keys.
fn pickled_get<'a>(
    obj: &'a candle_core::pickle::Object,
    key: &str,
) -> Option<&'a candle_core::pickle::Object> {
    use candle_core::pickle::Object;
    match obj {
        Object::Dict(items) => items
            .iter()
            .find(|(k, _)| matches!(k, Object::Unicode(s) if s == key))
            .map(|(_, v)| v),
        _ => None,
    }
}

/// The byte range (inside its zip entry of `entry_len` bytes) of one tensor of a torch zip,
/// and whether it is column-major; errors name what does not fit.
fn zip_tensor_range(
    info: &candle_core::pickle::TensorInfo,
    entry_len: usize,
) -> std::result::Result<(usize, usize, bool), String> {
    let layout = &info.layout;
    let fortran = layout.is_fortran_contiguous();
    if !layout.is_contiguous() && !fortran {
        return Err(format!("cannot retrieve non-contiguous tensors {layout:?}"));
    }
    let numel: usize = layout.dims().iter().product();
    // candle's pickle reader stores the storage offset in bytes.
    let first = layout.start_offset();
    let end = first + numel * info.dtype.size_in_bytes();
    if end > entry_len {
        return Err(format!(
            "storage {} has {entry_len} bytes, the tensor needs {end}",
            info.path
        ));
    }
    Ok((first, end, fortran && layout.dims().len() > 1))
}

/// One tensor of a torch zip, read from its storage entry's bytes.
pub(super) fn zip_tensor(
    info: &candle_core::pickle::TensorInfo,
    entry: &[u8],
) -> std::result::Result<Tensor, String> {
    let (first, end, fortran) = zip_tensor_range(info, entry.len())?;
    let raw = &entry[first..end];
    let dims = info.layout.dims();
    let rank = dims.len();
    let t = if fortran {
        // Column-major storage: read it as the reversed shape, then transpose back.
        let rev: Vec<usize> = dims.iter().rev().copied().collect();
        Tensor::from_raw_buffer(raw, info.dtype, &rev, &Device::Cpu)
            .and_then(|t| t.permute((0..rank).rev().collect::<Vec<_>>()))
            .and_then(|t| t.contiguous())
    } else {
        Tensor::from_raw_buffer(raw, info.dtype, dims, &Device::Cpu)
    };
    t.map_err(|e| e.to_string())
}

/// The tensors of a mapped torch zip: its pickle is read and its state dict found (the top
/// level, or under one of [`NESTED_KEYS`]). Only the storages that state dict uses are
/// checked (in the file, CRC-32 on all threads) and read ahead; the rest of a training
/// checkpoint, e.g. its optimizer state (twice the weights for Adam), is never read. Stored
/// storages are read in place when taken; a compressed one (rare) is decompressed now.
pub(super) fn index_torch_zip(
    path: &Path,
    map: &memmap2::Mmap,
) -> Result<(HashMap<String, ZipEntry>, HashMap<String, Stored>)> {
    use rayon::prelude::*;
    let bytes: &[u8] = map;
    let mut zip = open_torch_zip(path, bytes)?;
    let pickles = torch_pickles(path, &mut zip)?;
    let infos = std::iter::once(None)
        .chain(NESTED_KEYS.iter().map(|k| Some(*k)))
        .map(|key| {
            pickles
                .iter()
                .flat_map(|(dir, obj)| match key {
                    None => pickled_tensors(obj, dir),
                    Some(k) => pickled_get(obj, k)
                        .map(|o| pickled_tensors(o, dir))
                        .unwrap_or_default(),
                })
                .collect::<Vec<_>>()
        })
        .find(|infos| !infos.is_empty())
        .ok_or_else(|| {
            file_err(
                path,
                "no tensors found in the checkpoint (neither a state dict nor a dict with \
                 'state_dict')",
            )
        })?;

    // The storages the state dict uses, each looked up once (tensors may share one).
    let mut used: HashMap<String, RawEntry> = HashMap::new();
    let mut decompressed: HashMap<String, Vec<u8>> = HashMap::new();
    let mut tensors = HashMap::with_capacity(infos.len());
    for info in infos {
        let name = info.name.clone();
        let tensor_err = |e: String| file_err(path, format!("tensor {name}: {e}"));
        if !used.contains_key(&info.path) {
            let raw = zip_entry(path, &mut zip, &info.path, bytes.len())?
                .ok_or_else(|| tensor_err(format!("storage {} missing from the archive", info.path)))?;
            used.insert(info.path.clone(), raw);
        }
        let raw = &used[&info.path];
        let stored = if raw.stored {
            // Checked now, so that taking it later cannot fail on the layout.
            zip_tensor_range(&info, raw.len).map_err(tensor_err)?;
            Stored::Zip(info)
        } else {
            if !decompressed.contains_key(&info.path) {
                let data = read_zip_entry(path, &mut zip, &info.path)?;
                decompressed.insert(info.path.clone(), data);
            }
            Stored::Tensor(zip_tensor(&info, &decompressed[&info.path]).map_err(tensor_err)?)
        };
        tensors.insert(name, stored);
    }
    let stored: Vec<(String, RawEntry)> = used.into_iter().filter(|(_, e)| e.stored).collect();
    for (_, e) in &stored {
        let _ = map.advise_range(memmap2::Advice::WillNeed, e.start, e.len);
    }
    stored.par_iter().try_for_each(|(name, e)| {
        if crc32fast::hash(&bytes[e.start..e.start + e.len]) != e.crc {
            return Err(file_err(
                path,
                format!("cannot read {name}: CRC mismatch (damaged or truncated?)"),
            ));
        }
        Ok(())
    })?;
    let entries = stored
        .into_iter()
        .map(|(name, e)| {
            (
                name,
                ZipEntry {
                    start: e.start,
                    len: e.len,
                },
            )
        })
        .collect();
    Ok((entries, tensors))
}
