//! Weights: the architecture's parameter schema, reading `.safetensors` / `.pth` / `.ckpt`
//! files, key normalisation, strict checking, conversion and the deterministic test
//! weights `p3d-testweights-v1`.

use std::collections::{BTreeSet, HashMap};
use std::io::Read;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

use crate::config::{Backbone, P3DepthConfig};
use crate::error::{P3dError, Result, ShapeMismatch};
use crate::model::{ModelOptions, P3Depth};
use crate::prepared::{Prepared, PreparedStatus};

/// A state dict: tensor name -> tensor.
pub type StateDict = HashMap<String, Tensor>;

/// What a parameter is, for the test-weight spec and BN folding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    ConvWeight,
    ConvBias,
    BnWeight,
    BnBias,
    BnRunningMean,
    BnRunningVar,
}

impl ParamKind {
    pub fn is_batchnorm(self) -> bool {
        matches!(
            self,
            ParamKind::BnWeight | ParamKind::BnBias | ParamKind::BnRunningMean | ParamKind::BnRunningVar
        )
    }
}

/// One entry of the architecture's state dict (canonical key, without `net.`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamSpec {
    pub key: String,
    pub shape: Vec<usize>,
    pub kind: ParamKind,
}

struct SchemaBuilder(Vec<ParamSpec>);

impl SchemaBuilder {
    fn conv(&mut self, prefix: &str, cin: usize, cout: usize, k: usize, bias: bool) {
        self.0.push(ParamSpec {
            key: format!("{prefix}.weight"),
            shape: vec![cout, cin, k, k],
            kind: ParamKind::ConvWeight,
        });
        if bias {
            self.0.push(ParamSpec {
                key: format!("{prefix}.bias"),
                shape: vec![cout],
                kind: ParamKind::ConvBias,
            });
        }
    }

    fn bn(&mut self, prefix: &str, c: usize) {
        for (name, kind) in [
            ("weight", ParamKind::BnWeight),
            ("bias", ParamKind::BnBias),
            ("running_mean", ParamKind::BnRunningMean),
            ("running_var", ParamKind::BnRunningVar),
        ] {
            self.0.push(ParamSpec {
                key: format!("{prefix}.{name}"),
                shape: vec![c],
                kind,
            });
        }
    }

    fn ftb(&mut self, p: &str, cin: usize, mid: usize) {
        self.conv(&format!("{p}.conv1"), cin, mid, 3, true);
        self.conv(&format!("{p}.conv_branch.1"), mid, mid, 3, true);
        self.bn(&format!("{p}.conv_branch.2"), mid);
        self.conv(&format!("{p}.conv_branch.4"), mid, mid, 3, true);
    }

    fn ffm(&mut self, p: &str, cin: usize, mid: usize, out: usize) {
        self.ftb(&format!("{p}.ftb1"), cin, mid);
        self.ftb(&format!("{p}.ftb2"), mid, out);
    }

    fn ao(&mut self, p: &str, cin: usize, out: usize) {
        self.conv(&format!("{p}.adapt_conv.0"), cin, cin / 2, 3, true);
        self.bn(&format!("{p}.adapt_conv.1"), cin / 2);
        self.conv(&format!("{p}.adapt_conv.3"), cin / 2, out, 3, true);
    }
}

/// Every parameter the configured architecture has, in the official module order, with
/// canonical keys (the official names without the Lightning `net.` prefix; `coords` and
/// `num_batches_tracked` are not parameters of the port).
pub fn schema(cfg: &P3DepthConfig) -> Vec<ParamSpec> {
    let mut s = SchemaBuilder(Vec::new());
    s.conv("encoder.conv1", 3, 64, 7, false);
    s.bn("encoder.bn1", 64);
    let mut inplanes = 64;
    for (li, (&n, planes)) in cfg.backbone.blocks().iter().zip([64, 128, 256, 512]).enumerate() {
        for i in 0..n {
            let p = format!("encoder.layer{}.{i}", li + 1);
            s.conv(&format!("{p}.conv1"), inplanes, planes, 1, false);
            s.bn(&format!("{p}.bn1"), planes);
            s.conv(&format!("{p}.conv2"), planes, planes, 3, false);
            s.bn(&format!("{p}.bn2"), planes);
            s.conv(&format!("{p}.conv3"), planes, planes * 4, 1, false);
            s.bn(&format!("{p}.bn3"), planes * 4);
            if i == 0 {
                s.conv(&format!("{p}.downsample.0"), inplanes, planes * 4, 1, false);
                s.bn(&format!("{p}.downsample.1"), planes * 4);
            }
            inplanes = planes * 4;
        }
    }
    s.ftb("decoder.conv", 2048, 512);
    s.conv("decoder.conv1", 512, 256, 3, true);
    s.ffm("decoder.ffm2_depth", 1024, 256, 256);
    s.ffm("decoder.ffm1_depth", 512, 256, 256);
    s.ffm("decoder.ffm0_depth", 256, 256, 256);
    if cfg.multiscale_adjustment {
        s.ao("decoder.outconv_depth", 260, 4);
        for l in ["lpg5", "lpg4", "lpg3", "lpg2"] {
            s.conv(&format!("decoder.{l}.reduce_feat"), 256, 4, 1, false);
        }
    } else {
        s.ao("decoder.outconv_depth", 256, 4);
    }
    s.ffm("decoder.ffm2_offset", 1024, 256, 256);
    s.ffm("decoder.ffm1_offset", 512, 256, 256);
    s.ffm("decoder.ffm0_offset", 256, 256, 256);
    s.ao("decoder.outconv_offset", 256, 4);
    s.0
}

// ---------------------------------------------------------------------------------------
// Keys

/// Strips the `module.` (DataParallel) and `net.` (Lightning module) prefixes.
pub fn canonical_key(key: &str) -> &str {
    let k = key.strip_prefix("module.").unwrap_or(key);
    k.strip_prefix("net.").unwrap_or(k)
}

/// True for state-dict entries the port ignores: `net.coords` (a cached coordinate
/// buffer) and BatchNorm `num_batches_tracked` counters.
pub fn is_ignored_key(canonical: &str) -> bool {
    canonical == "coords" || canonical.ends_with("num_batches_tracked")
}

/// Canonicalises the keys (see [`canonical_key`]) and drops the ignored entries.
pub fn canonicalize(sd: StateDict) -> StateDict {
    sd.into_iter()
        .filter_map(|(k, v)| {
            let c = canonical_key(&k).to_string();
            (!is_ignored_key(&c)).then_some((c, v))
        })
        .collect()
}

/// Compares a canonical state dict with the architecture, PyTorch `strict=True` style.
pub fn check_state_dict(sd: &StateDict, cfg: &P3DepthConfig) -> Result<()> {
    check_shapes(&sd.iter().map(|(k, t)| (k.as_str(), t.dims())).collect(), cfg)
}

/// [`check_state_dict`] on names and shapes.
fn check_shapes(shapes: &HashMap<&str, &[usize]>, cfg: &P3DepthConfig) -> Result<()> {
    let spec = schema(cfg);
    let mut missing = Vec::new();
    let mut mismatched = Vec::new();
    for p in &spec {
        match shapes.get(p.key.as_str()) {
            None => missing.push(p.key.clone()),
            Some(dims) if *dims != p.shape.as_slice() => mismatched.push(ShapeMismatch {
                key: p.key.clone(),
                expected: p.shape.clone(),
                found: dims.to_vec(),
            }),
            Some(_) => {}
        }
    }
    let known: BTreeSet<&str> = spec.iter().map(|p| p.key.as_str()).collect();
    let mut unexpected: Vec<String> = shapes
        .keys()
        .filter(|k| !known.contains(*k))
        .map(|k| k.to_string())
        .collect();
    unexpected.sort();
    if missing.is_empty() && unexpected.is_empty() && mismatched.is_empty() {
        Ok(())
    } else {
        Err(P3dError::StateDictMismatch {
            missing,
            unexpected,
            shapes: mismatched,
        })
    }
}

/// Guesses the structural part of the configuration from a canonical state dict: the
/// backbone (from the number of layer2/layer3 blocks) and whether the lpg modules exist.
/// The numeric settings (MAX_DEPTH, ...) are not stored in weights and stay as in `base`.
pub fn infer_architecture(sd: &StateDict, base: &P3DepthConfig) -> P3DepthConfig {
    infer_from_keys(|k| sd.contains_key(k), sd.keys().map(String::as_str), base)
}

/// [`infer_architecture`] on the names alone.
fn infer_from_keys<'a>(
    has: impl Fn(&str) -> bool,
    mut keys: impl Iterator<Item = &'a str>,
    base: &P3DepthConfig,
) -> P3DepthConfig {
    let count = |layer: &str| {
        (0..)
            .take_while(|i| has(&format!("encoder.{layer}.{i}.conv1.weight")))
            .count()
    };
    let backbone = match (count("layer2"), count("layer3")) {
        (4, 6) => Backbone::ResNet50,
        (4, 23) => Backbone::ResNet101,
        (8, 36) => Backbone::ResNet152,
        _ => base.backbone,
    };
    let multiscale = if keys.any(|k| k.starts_with("decoder.")) {
        has("decoder.lpg2.reduce_feat.weight")
    } else {
        base.multiscale_adjustment
    };
    P3DepthConfig {
        backbone,
        multiscale_adjustment: multiscale,
        ..base.clone()
    }
}

// ---------------------------------------------------------------------------------------
// Files

fn file_err(path: &Path, reason: impl Into<String>) -> P3dError {
    P3dError::WeightsFile {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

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

/// Keys that may hold the state dict inside a checkpoint dict, in order of preference.
const NESTED_KEYS: [&str; 4] = ["state_dict", "model_state_dict", "model", "net"];

/// Where a stored (not compressed) zip entry's bytes lie in the mapped file.
struct ZipEntry {
    start: usize,
    len: usize,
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
fn zip_tensor(info: &candle_core::pickle::TensorInfo, entry: &[u8]) -> std::result::Result<Tensor, String> {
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
fn index_torch_zip(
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

/// Reads every tensor of a weights file as stored (keys untouched, `net.coords` and
/// `num_batches_tracked` included): `.safetensors`, or a PyTorch zip (`torch.save`,
/// `.pth`/`.pt`/`.ckpt`), either a plain state dict or a checkpoint dict holding it under
/// `state_dict` (Lightning) / `model_state_dict` / `model`. The format is recognised by
/// content, not extension.
pub fn read_state_dict(path: impl AsRef<Path>) -> Result<StateDict> {
    WeightsFile::open(path)?.into_state_dict()
}

/// Where one tensor of a weights file lies.
enum Stored {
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
    fn shape(&self) -> &[usize] {
        match self {
            Stored::Safetensors { shape, .. } => shape,
            Stored::Zip(info) => info.layout.dims(),
            Stored::Tensor(t) => t.dims(),
        }
    }
}

/// The mapped bytes that [`Stored`] entries point into.
struct Mapped {
    path: std::path::PathBuf,
    map: Option<memmap2::Mmap>,
    zip: HashMap<String, ZipEntry>,
}

impl Mapped {
    /// Copies one tensor out of the file (the only copy a weight goes through before its
    /// layer converts it).
    fn read(&self, name: &str, stored: Stored) -> Result<Tensor> {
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
/// taken: building the network from it ([`model_from_weights_file`]) holds one layer's
/// float32 copy at a time instead of a copy of the whole model (338 MB for ResNet-101),
/// which on a VM costs a page fault per 4 KiB. `.safetensors` or a PyTorch zip, recognised
/// by content (see [`read_state_dict`]); the file's structure is checked when opened.
pub struct WeightsFile {
    mapped: Mapped,
    tensors: HashMap<String, Stored>,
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

    fn shape_index(&self) -> HashMap<&str, &[usize]> {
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
/// ([`infer_architecture`]); the numeric settings (MAX_DEPTH, ...) come from `base`.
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

// ---------------------------------------------------------------------------------------
// p3d-testweights-v1

/// Name of the deterministic test-weight spec.
pub const TESTWEIGHTS_SPEC: &str = "p3d-testweights-v1";

pub use crate::hash::fnv1a64;

/// The spec's value stream for `key` (with its `net.` prefix): element i (0-based) is
/// `2u - 1` from SplitMix64 at counter i+1.
pub fn testweights_stream(key: &str, numel: usize) -> Vec<f64> {
    let seed = fnv1a64(key.as_bytes());
    (1..=numel as u64)
        .map(|i| {
            let mut z = seed.wrapping_add(i.wrapping_mul(0x9E3779B97F4A7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^= z >> 31;
            let u = (z >> 11) as f64 * (1.0f64 / (1u64 << 53) as f64);
            2.0 * u - 1.0
        })
        .collect()
}

/// Generates one tensor of the spec: 4-D `x*sqrt(3/fan_in)`, 1-D `0.05*x`.
pub fn testweights_tensor(key: &str, shape: &[usize]) -> Result<Tensor> {
    let numel: usize = shape.iter().product();
    let xs = testweights_stream(key, numel);
    let vals: Vec<f32> = match shape.len() {
        4 => {
            let fan_in = (shape[1] * shape[2] * shape[3]) as f64;
            let a = (3.0 / fan_in).sqrt();
            xs.iter().map(|x| (x * a) as f32).collect()
        }
        1 => xs.iter().map(|x| (0.05 * x) as f32).collect(),
        r => {
            return Err(P3dError::Config(format!(
                "{TESTWEIGHTS_SPEC}: no rule for a {r}-D tensor ({key})"
            )))
        }
    };
    Ok(Tensor::from_vec(vals, shape, &Device::Cpu)?)
}

/// The deterministic test weights `p3d-testweights-v1` for `cfg` (canonical keys).
///
/// Tensors present in `explicit` (canonical or `net.`-prefixed keys; the golden file's
/// BatchNorm tensors and `decoder.outconv_depth.adapt_conv.3.bias`) are taken from it;
/// every other parameter is generated from its official key (with the `net.` prefix). The
/// BatchNorm tensors cannot be generated and must be in `explicit`.
pub fn testweights_v1(cfg: &P3DepthConfig, explicit: &StateDict) -> Result<StateDict> {
    let explicit: HashMap<&str, &Tensor> = explicit.iter().map(|(k, v)| (canonical_key(k), v)).collect();
    let mut out = StateDict::new();
    let mut missing = Vec::new();
    let mut shapes = Vec::new();
    for p in schema(cfg) {
        if let Some(t) = explicit.get(p.key.as_str()) {
            if t.dims() != p.shape.as_slice() {
                shapes.push(ShapeMismatch {
                    key: p.key.clone(),
                    expected: p.shape.clone(),
                    found: t.dims().to_vec(),
                });
                continue;
            }
            out.insert(p.key.clone(), (*t).clone());
        } else if p.kind.is_batchnorm() {
            missing.push(p.key.clone());
        } else {
            let t = testweights_tensor(&format!("net.{}", p.key), &p.shape)?;
            out.insert(p.key, t);
        }
    }
    if !missing.is_empty() || !shapes.is_empty() {
        return Err(P3dError::StateDictMismatch {
            missing,
            unexpected: vec![],
            shapes,
        });
    }
    Ok(out)
}

/// Reads the `weights.*` tensors of a golden file (such as `p3depth_forward.safetensors`)
/// and completes them with [`testweights_v1`].
pub fn testweights_from_file(path: impl AsRef<Path>, cfg: &P3DepthConfig) -> Result<StateDict> {
    let sd = read_state_dict(path)?;
    let explicit: StateDict = sd
        .into_iter()
        .filter_map(|(k, v)| k.strip_prefix("weights.").map(|k| (k.to_string(), v)))
        .collect();
    testweights_v1(cfg, &explicit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_in_range() {
        let xs = testweights_stream("net.encoder.conv1.weight", 1000);
        assert!(xs.iter().all(|x| (-1.0..1.0).contains(x)));
        let mean: f64 = xs.iter().sum::<f64>() / 1000.0;
        assert!(mean.abs() < 0.1);
    }

    #[test]
    fn schema_resnet101_counts() {
        let s = schema(&P3DepthConfig::nyu());
        assert!(s.iter().any(|p| p.key == "encoder.layer3.22.bn3.running_var"));
        assert!(!s.iter().any(|p| p.key == "encoder.layer3.23.conv1.weight"));
        let ao = s
            .iter()
            .find(|p| p.key == "decoder.outconv_depth.adapt_conv.0.weight")
            .unwrap();
        assert_eq!(ao.shape, vec![130, 260, 3, 3]);
    }

    #[test]
    fn keys_canonical() {
        assert_eq!(canonical_key("net.encoder.bn1.weight"), "encoder.bn1.weight");
        assert_eq!(
            canonical_key("module.net.encoder.bn1.weight"),
            "encoder.bn1.weight"
        );
        assert_eq!(canonical_key("module.encoder.bn1.weight"), "encoder.bn1.weight");
        assert_eq!(canonical_key("encoder.bn1.weight"), "encoder.bn1.weight");
        assert!(is_ignored_key("coords"));
        assert!(is_ignored_key("encoder.bn1.num_batches_tracked"));
    }
}
