//! Prepared weights: a network's split and packed AMX operands, or on CPUs without AMX its
//! float32 Winograd filters and 1x1 weights, kept in a file so that the next process
//! loading the same checkpoint maps them instead of making (or copying) them.
//!
//! Building the network splits every AMX layer's weights into three bfloat16 parts and
//! packs them ([`crate::amx`]; 400 MB for ResNet-101): 0.25 s of two cores, more than half
//! of it the kernel zeroing fresh pages. Without AMX it transforms every stride-1 3x3
//! weight into Winograd filters, in float64 (0.35-0.58 s on the AVX2 machine of
//! BENCHMARKS.md), and copies the 1x1 weights out of the checkpoint (~150 MB of fresh
//! pages, ~40 000 page faults). The same operands mapped from a file in the page cache cost a
//! few milliseconds, which is what a one-image process (`p3d-tools infer` in a shell loop)
//! waits for before its first depth map.
//!
//! One file per checkpoint and build, `<dir>/<id>.p3dprep`, the id a hash of the
//! checkpoint's canonical path, size and modification time, the BatchNorm folding, this
//! format's version and a fingerprint of how this build lays the operands out (the identity
//! is stored in the file too and compared). Written to a
//! temporary file and renamed, so no process sees half a file; the [`KEEP`] most recently
//! used files are kept. A file that does not match, or an entry whose size is not what its layer needs,
//! is not used: that layer's operands are made from the checkpoint as without a cache.
//!
//! Layout: `b"P3DPREP1"`, the index's offset and length (u64 little-endian), then the
//! packed lines of each layer at 64-byte aligned offsets, then the index (JSON: identity,
//! and per weight key its kind, m, k and offset).

use std::collections::HashMap;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::amx::PackedA;
use crate::error::{P3dError, Result};

const MAGIC: &[u8; 8] = b"P3DPREP1";
/// Files kept in a cache directory (the most recently written or mapped).
pub const KEEP: usize = 2;
const HEADER: u64 = 64;

/// What a layer's prepared operands are.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kind {
    /// A Winograd filter's 16 packed O x C matrices, one after the other.
    Winograd,
    /// One packed O x C matrix (a 1x1 convolution).
    Matrix,
    /// A float32 Winograd filter (`ops::winograd_filter`'s (16, O, C), little-endian), for
    /// CPUs without AMX: making it is a float64 transform of every 3x3 weight.
    WinogradF32,
    /// The same for F(4x4,3x3): `ops::winograd4_filter`'s (36, O, C).
    Winograd4F32,
    /// A float32 convolution's weights as they are, (O, C k k), for CPUs without AMX: the
    /// 1x1 layers and the decoder's bottleneck (~210 MB of ResNet-101's P3Depth), mapped
    /// instead of copied out of the checkpoint.
    MatrixF32,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Winograd => "winograd",
            Kind::Matrix => "matrix",
            Kind::WinogradF32 => "winograd-f32",
            Kind::Winograd4F32 => "winograd4-f32",
            Kind::MatrixF32 => "matrix-f32",
        }
    }

    /// Bytes of an entry of this kind for an m x k matrix (64-byte lines for AMX operands).
    fn bytes(self, m: usize, k: usize) -> usize {
        match self {
            Kind::Winograd => 16 * PackedA::lines_for(m, k) * 64,
            Kind::Matrix => PackedA::lines_for(m, k) * 64,
            Kind::WinogradF32 | Kind::Winograd4F32 => self.float_filter_positions() * m * k * 4,
            Kind::MatrixF32 => m * k * 4,
        }
    }

    /// The positions (matrices) of a float32 Winograd filter of this kind.
    fn float_filter_positions(self) -> usize {
        match self {
            Kind::Winograd4F32 => 36,
            _ => 16,
        }
    }

    /// The float32 Winograd filter kind with `positions` matrices.
    fn float_filter(positions: usize) -> Option<Kind> {
        match positions {
            16 => Some(Kind::WinogradF32),
            36 => Some(Kind::Winograd4F32),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    kind: Kind,
    m: usize,
    k: usize,
    offset: u64,
}

/// The prepared operands of one build: mapped from an existing file, or recorded into a
/// new one as the layers make them ([`Self::finish`] writes it).
pub struct Prepared {
    path: PathBuf,
    mode: Mode,
}

enum Mode {
    Load {
        map: Arc<memmap2::Mmap>,
        entries: HashMap<String, Entry>,
    },
    Record {
        identity: String,
        tmp: PathBuf,
        writer: Mutex<Writer>,
    },
}

struct Writer {
    file: std::io::BufWriter<std::fs::File>,
    pos: u64,
    entries: HashMap<String, Entry>,
    failed: Option<String>,
}

/// Float32 values inside a prepared file's mapping, which this keeps alive.
pub struct MappedF32 {
    map: Arc<memmap2::Mmap>,
    offset: usize,
    len: usize,
}

impl MappedF32 {
    pub fn as_slice(&self) -> &[f32] {
        // SAFETY: `Prepared::winograd_f32` checked that offset..offset + 4 * len lies in the
        // mapping and is f32-aligned; any bits are a valid f32; the file is only ever
        // replaced by rename, never written in place, so the mapping does not change.
        unsafe { std::slice::from_raw_parts(self.map.as_ptr().add(self.offset).cast::<f32>(), self.len) }
    }
}

/// What [`Prepared::finish`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PreparedStatus {
    /// The operands were mapped from this file.
    Loaded(PathBuf),
    /// They were made and written to this file, for the next process.
    Written(PathBuf),
    /// They were made; the file could not be written (the reason).
    NotWritten(String),
}

impl Prepared {
    /// The prepared file for `checkpoint` built with `fold` in `dir`: mapped if it exists
    /// and matches, else a new one to record into. Errors only if neither works (the
    /// directory cannot be created or written).
    pub fn open(dir: &Path, checkpoint: &Path, fold: bool) -> Result<Self> {
        let err = |what: String| {
            move |source: std::io::Error| P3dError::Io {
                context: what,
                source,
            }
        };
        let canonical = std::fs::canonicalize(checkpoint).map_err(err(checkpoint.display().to_string()))?;
        let meta = std::fs::metadata(&canonical).map_err(err(checkpoint.display().to_string()))?;
        let mtime = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        let identity = format!(
            "p3dprep 2; amx bf16x3 lines, float32 winograd filters; layout {:016x}; p3d-core {}; checkpoint {}; size {}; mtime_ns {mtime}; fold_batchnorm {fold}",
            layout_fingerprint(),
            env!("CARGO_PKG_VERSION"),
            canonical.display(),
            meta.len()
        );
        let path = dir.join(format!(
            "{:016x}.p3dprep",
            crate::hash::fnv1a64(identity.as_bytes())
        ));
        if let Some((map, entries)) = Self::read(&path, &identity) {
            // Marked as used, for the eviction of the least recently used files.
            if let Ok(f) = std::fs::File::options().append(true).open(&path) {
                let _ = f.set_modified(std::time::SystemTime::now());
            }
            return Ok(Self {
                path,
                mode: Mode::Load { map, entries },
            });
        }
        std::fs::create_dir_all(dir).map_err(err(dir.display().to_string()))?;
        let tmp = dir.join(format!(
            ".{}.{}.tmp",
            path.file_name().unwrap_or_default().to_string_lossy(),
            std::process::id()
        ));
        let file = std::fs::File::create(&tmp).map_err(err(tmp.display().to_string()))?;
        let mut file = std::io::BufWriter::with_capacity(1 << 20, file);
        file.write_all(&[0u8; HEADER as usize])
            .map_err(err(tmp.display().to_string()))?;
        Ok(Self {
            path,
            mode: Mode::Record {
                identity,
                tmp,
                writer: Mutex::new(Writer {
                    file,
                    pos: HEADER,
                    entries: HashMap::new(),
                    failed: None,
                }),
            },
        })
    }

    /// Maps `path` and reads its index, if it is a complete prepared file for `identity`.
    fn read(path: &Path, identity: &str) -> Option<(Arc<memmap2::Mmap>, HashMap<String, Entry>)> {
        let file = std::fs::File::open(path).ok()?;
        // SAFETY: the file is only ever replaced by rename, never written in place.
        let map = unsafe { memmap2::Mmap::map(&file) }.ok()?;
        if map.len() < HEADER as usize || &map[..8] != MAGIC {
            return None;
        }
        let u64_at = |i: usize| u64::from_le_bytes(map[i..i + 8].try_into().unwrap()) as usize;
        let (at, len) = (u64_at(8), u64_at(16));
        let index: serde_json::Value = serde_json::from_slice(map.get(at..at.checked_add(len)?)?).ok()?;
        if index.get("identity")?.as_str()? != identity {
            return None;
        }
        let mut entries = HashMap::new();
        for (key, e) in index.get("entries")?.as_object()? {
            let kind = match e.get("kind")?.as_str()? {
                "winograd" => Kind::Winograd,
                "matrix" => Kind::Matrix,
                "winograd-f32" => Kind::WinogradF32,
                "winograd4-f32" => Kind::Winograd4F32,
                "matrix-f32" => Kind::MatrixF32,
                _ => return None,
            };
            let field = |f: &str| e.get(f).and_then(|v| v.as_u64());
            let entry = Entry {
                kind,
                m: field("m")? as usize,
                k: field("k")? as usize,
                offset: field("offset")?,
            };
            entries.insert(key.clone(), entry);
        }
        Some((Arc::new(map), entries))
    }

    /// The mapped operands of `key` if the file has them as `kind` of an m x k matrix.
    fn mapped(&self, key: &str, kind: Kind, m: usize, k: usize) -> Option<Vec<PackedA>> {
        let Mode::Load { map, entries } = &self.mode else {
            return None;
        };
        let e = entries.get(key)?;
        if e.kind != kind || (e.m, e.k) != (m, k) {
            return None;
        }
        let step = PackedA::lines_for(m, k) * 64;
        (0..kind.bytes(m, k) / step)
            .map(|i| PackedA::from_mapped(map.clone(), e.offset as usize + i * step, m, k))
            .collect()
    }

    /// A Winograd filter's 16 packed O x C matrices for weight `key`, if the file has them.
    pub fn winograd(&self, key: &str, o: usize, c: usize) -> Option<Vec<PackedA>> {
        self.mapped(key, Kind::Winograd, o, c)
    }

    /// A 1x1 convolution's packed O x C matrix for weight `key`, if the file has it.
    pub fn matrix(&self, key: &str, o: usize, c: usize) -> Option<PackedA> {
        self.mapped(key, Kind::Matrix, o, c)?.pop()
    }

    /// The float32 Winograd filter (`positions`, O, C) for weight `key` (16 positions for
    /// F(2x2,3x3), 36 for F(4x4,3x3)), if the file has it: a view of the mapping, not a
    /// copy.
    pub fn winograd_f32(&self, key: &str, o: usize, c: usize, positions: usize) -> Option<MappedF32> {
        self.mapped_f32(key, Kind::float_filter(positions)?, o, c)
    }

    /// The float32 weights (O x C k k) of the convolution `key`, if the file has them: a
    /// view of the mapping, not a copy.
    pub fn matrix_f32(&self, key: &str, o: usize, c: usize) -> Option<MappedF32> {
        self.mapped_f32(key, Kind::MatrixF32, o, c)
    }

    fn mapped_f32(&self, key: &str, kind: Kind, o: usize, c: usize) -> Option<MappedF32> {
        let Mode::Load { map, entries } = &self.mode else {
            return None;
        };
        let e = entries.get(key)?;
        if e.kind != kind || (e.m, e.k) != (o, c) {
            return None;
        }
        let offset = usize::try_from(e.offset).ok()?;
        let bytes = kind.bytes(o, c);
        let end = offset.checked_add(bytes)?;
        // Entries start 64-byte aligned in a page-aligned mapping, so the floats are aligned.
        let aligned = (map.as_ptr() as usize + offset).is_multiple_of(std::mem::align_of::<f32>());
        (end <= map.len() && aligned && cfg!(target_endian = "little")).then(|| MappedF32 {
            map: map.clone(),
            offset,
            len: bytes / 4,
        })
    }

    /// Records the 16 matrices of a Winograd filter made for `key` (recording mode only).
    pub fn record_winograd(&self, key: &str, parts: &[PackedA]) {
        if parts.len() == 16 {
            self.record_parts(key, Kind::Winograd, parts)
        }
    }

    /// Records a 1x1 convolution's packed matrix made for `key` (recording mode only).
    pub fn record_matrix(&self, key: &str, a: &PackedA) {
        self.record_parts(key, Kind::Matrix, std::slice::from_ref(a))
    }

    /// Records the float32 Winograd filter `u` (16 or 36, O, C) made for `key` (recording
    /// mode only).
    pub fn record_winograd_f32(&self, key: &str, o: usize, c: usize, u: &[f32]) {
        let kind = (o * c > 0 && u.len().is_multiple_of(o * c))
            .then(|| Kind::float_filter(u.len() / (o * c)))
            .flatten();
        if let Some(kind) = kind {
            self.record_f32(key, kind, o, c, u);
        }
    }

    /// Records the float32 weights `w` (O x C k k) of the convolution `key` (recording mode
    /// only).
    pub fn record_matrix_f32(&self, key: &str, o: usize, c: usize, w: &[f32]) {
        if w.len() == o * c {
            self.record_f32(key, Kind::MatrixF32, o, c, w);
        }
    }

    fn record_f32(&self, key: &str, kind: Kind, o: usize, c: usize, u: &[f32]) {
        if !cfg!(target_endian = "little") {
            return;
        }
        // SAFETY: f32 has no padding; its bytes are read as they are in memory.
        let bytes = unsafe { std::slice::from_raw_parts(u.as_ptr().cast::<u8>(), 4 * u.len()) };
        self.record(key, kind, (o, c), &[bytes]);
    }

    fn record_parts(&self, key: &str, kind: Kind, parts: &[PackedA]) {
        let Some(first) = parts.first() else { return };
        let (m, k) = (first.rows(), first.cols());
        if parts.iter().any(|p| (p.rows(), p.cols()) != (m, k)) {
            return;
        }
        let bytes: Vec<&[u8]> = parts.iter().map(|p| p.as_bytes()).collect();
        self.record(key, kind, (m, k), &bytes);
    }

    /// Appends one entry (`chunks`, `kind.bytes(m, k)` in all), padded to 64 bytes so the
    /// next entry starts aligned.
    fn record(&self, key: &str, kind: Kind, (m, k): (usize, usize), chunks: &[&[u8]]) {
        let Mode::Record { writer, .. } = &self.mode else {
            return;
        };
        let len: usize = chunks.iter().map(|c| c.len()).sum();
        if len != kind.bytes(m, k) {
            return;
        }
        let mut w = writer.lock().unwrap_or_else(|e| e.into_inner());
        if w.failed.is_some() {
            return;
        }
        let offset = w.pos;
        let pad = len.next_multiple_of(64) - len;
        let written = chunks
            .iter()
            .chain(std::iter::once(&&[0u8; 64][..pad]))
            .try_fold(0u64, |n, c| w.file.write_all(c).map(|()| n + c.len() as u64));
        match written {
            Ok(n) => {
                w.pos += n;
                w.entries.insert(key.to_string(), Entry { kind, m, k, offset });
            }
            Err(e) => w.failed = Some(e.to_string()),
        }
    }

    /// Completes a recording (the index, then the rename; older files beyond [`KEEP`] are
    /// removed), or reports the file that was mapped.
    pub fn finish(self) -> PreparedStatus {
        let Mode::Record {
            identity,
            tmp,
            writer,
        } = self.mode
        else {
            return PreparedStatus::Loaded(self.path);
        };
        let w = writer.into_inner().unwrap_or_else(|e| e.into_inner());
        let result = (|| -> std::io::Result<()> {
            if let Some(e) = w.failed {
                return Err(std::io::Error::other(e));
            }
            let entries: serde_json::Map<String, serde_json::Value> = w
                .entries
                .iter()
                .map(|(key, e)| {
                    let v =
                        serde_json::json!({"kind": e.kind.name(), "m": e.m, "k": e.k, "offset": e.offset});
                    (key.clone(), v)
                })
                .collect();
            let index = serde_json::to_vec(&serde_json::json!({"identity": identity, "entries": entries}))?;
            let mut file = w.file.into_inner().map_err(|e| e.into_error())?;
            file.write_all(&index)?;
            file.seek(SeekFrom::Start(0))?;
            let mut head = Vec::with_capacity(24);
            head.extend_from_slice(MAGIC);
            head.extend_from_slice(&w.pos.to_le_bytes());
            head.extend_from_slice(&(index.len() as u64).to_le_bytes());
            file.write_all(&head)?;
            drop(file);
            std::fs::rename(&tmp, &self.path)
        })();
        match result {
            Ok(()) => {
                if let Some(dir) = self.path.parent() {
                    evict(dir, &self.path);
                }
                PreparedStatus::Written(self.path)
            }
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                PreparedStatus::NotWritten(format!("{}: {e}", self.path.display()))
            }
        }
    }
}

/// A fingerprint of how this build makes prepared operands: one small probe layer made
/// each way the model makes them (the float32 Winograd filters of both tile sizes, the
/// F(2x2) one's 16 packed AMX matrices, a packed 1x1 matrix), its bytes hashed, and the
/// names of the kinds it maps. A build that transforms, packs or maps differently gets
/// another identity, so the files an older build wrote are not used, with no version
/// number to remember to bump.
fn layout_fingerprint() -> u64 {
    static FINGERPRINT: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *FINGERPRINT.get_or_init(|| {
        // Off the 16 x 32 tiles, so that the padding is covered too.
        let (o, c) = (17, 33);
        let w: Vec<f32> = (0..o * c * 9)
            .map(|i| (i * 7919 % 1009) as f32 / 1009.0 - 0.5)
            .collect();
        let mut bytes = Vec::new();
        if let Ok(w) = candle_core::Tensor::from_vec(w.clone(), (o, c, 3, 3), &candle_core::Device::Cpu) {
            if let Ok(u4) = crate::ops::winograd4_filter(&w) {
                if let Ok(v) = u4.flatten_all().and_then(|u| u.to_vec1::<f32>()) {
                    bytes.extend(v.iter().flat_map(|x| x.to_le_bytes()));
                }
            }
            if let Ok(u) = crate::ops::winograd_filter(&w) {
                if let Ok(v) = u.flatten_all().and_then(|u| u.to_vec1::<f32>()) {
                    bytes.extend(v.iter().flat_map(|x| x.to_le_bytes()));
                }
                if let Ok(f) = crate::ops::WinogradAmxFilter::new(&u) {
                    f.parts()
                        .iter()
                        .for_each(|p| bytes.extend_from_slice(p.as_bytes()));
                }
            }
        }
        bytes.extend_from_slice(PackedA::new(&w, o, c, c).as_bytes());
        // And what this build maps, which no probe shows for weights kept as they are: a
        // build that prepares other layers makes old files anew. (Edit the rule's text when
        // `Conv2d::build` changes which layers it looks up.)
        for kind in [
            Kind::Winograd,
            Kind::Matrix,
            Kind::WinogradF32,
            Kind::Winograd4F32,
            Kind::MatrixF32,
        ] {
            bytes.extend_from_slice(kind.name().as_bytes());
        }
        bytes.extend_from_slice(b"matrix-f32: 1x1 stride 1 and k x k stride 1, off Winograd and AMX");
        crate::hash::fnv1a64(&bytes)
    })
}

/// Removes all but the newest [`KEEP`] prepared files of `dir` (`keep` is never removed).
fn evict(dir: &Path, keep: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    let mut files: Vec<(std::time::SystemTime, PathBuf)> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "p3dprep") && p != keep)
        .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
        .collect();
    files.sort();
    let excess = (files.len() + 1).saturating_sub(KEEP);
    for (_, p) in files.into_iter().take(excess) {
        let _ = std::fs::remove_file(p);
    }
}

/// The default directory: `$P3D_CACHE_DIR`, else `$XDG_CACHE_HOME/p3d-tools`, else
/// `$HOME/.cache/p3d-tools`; none when `P3D_CACHE=off` or no home is known.
pub fn default_dir() -> Option<PathBuf> {
    if std::env::var("P3D_CACHE").is_ok_and(|v| v == "off") {
        return None;
    }
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    var("P3D_CACHE_DIR")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("p3d-tools")))
        .or_else(|| var("HOME").map(|d| d.join(".cache").join("p3d-tools")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file is mapped by the next process only if it was made by a build that lays the
    /// operands out the same way: the same file, its identity's layout fingerprint changed
    /// (as an older build's would be), is made anew.
    #[test]
    fn a_file_from_a_build_with_another_layout_is_not_used() {
        let dir = std::env::temp_dir().join(format!("p3dprep-layout-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ckpt = dir.join("w.safetensors");
        std::fs::write(&ckpt, b"weights").unwrap();
        let p = Prepared::open(&dir, &ckpt, false).unwrap();
        p.record_winograd_f32("conv", 1, 1, &[0.5; 16]);
        p.record_winograd_f32("conv4", 1, 1, &[0.25; 36]);
        let one_by_one: Vec<f32> = (0..6).map(|i| i as f32 - 2.5).collect();
        p.record_matrix_f32("conv1x1", 2, 3, &one_by_one);
        p.record_matrix_f32("wrong-size", 2, 3, &[1.0; 5]);
        let PreparedStatus::Written(path) = p.finish() else {
            panic!("not written")
        };
        let p = Prepared::open(&dir, &ckpt, false).unwrap();
        assert!(
            matches!(p.mode, Mode::Load { .. }),
            "the same build maps its file"
        );
        assert_eq!(p.winograd_f32("conv", 1, 1, 16).unwrap().as_slice(), &[0.5; 16]);
        // Each tile size's filter is found as that size only.
        assert_eq!(p.winograd_f32("conv4", 1, 1, 36).unwrap().as_slice(), &[0.25; 36]);
        assert!(p.winograd_f32("conv4", 1, 1, 16).is_none());
        assert!(p.winograd_f32("conv", 1, 1, 36).is_none());
        // A 1x1 layer's weights are found as that kind and shape only.
        assert_eq!(p.matrix_f32("conv1x1", 2, 3).unwrap().as_slice(), &one_by_one[..]);
        assert!(p.matrix_f32("conv1x1", 3, 2).is_none());
        assert!(p.winograd_f32("conv1x1", 2, 3, 16).is_none());
        assert!(p.matrix_f32("conv", 1, 1).is_none());
        assert!(p.matrix_f32("wrong-size", 2, 3).is_none(), "not recorded");

        let ours = format!("layout {:016x}", layout_fingerprint());
        let other = format!("layout {:016x}", !layout_fingerprint());
        let text = std::fs::read(&path).unwrap();
        let at = text
            .windows(ours.len())
            .position(|w| w == ours.as_bytes())
            .expect("the identity holds the fingerprint");
        let mut older = text.clone();
        older[at..at + other.len()].copy_from_slice(other.as_bytes());
        std::fs::write(&path, &older).unwrap();
        let p = Prepared::open(&dir, &ckpt, false).unwrap();
        assert!(
            matches!(p.mode, Mode::Record { .. }),
            "another layout's file is not used"
        );
        assert!(p.winograd_f32("conv", 1, 1, 16).is_none());
        drop(p);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Eviction keeps the file just written and the most recently used others, up to KEEP,
    /// and leaves files that are not prepared weights alone.
    #[test]
    fn eviction_keeps_the_most_recently_used() {
        let dir = std::env::temp_dir().join(format!("p3dprep-evict-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t0 = std::time::SystemTime::now() - std::time::Duration::from_secs(100);
        let names = ["a.p3dprep", "b.p3dprep", "c.p3dprep", "d.p3dprep", "notes.txt"];
        for (i, name) in names.iter().enumerate() {
            let f = std::fs::File::create(dir.join(name)).unwrap();
            // a is the oldest, d the newest.
            f.set_modified(t0 + std::time::Duration::from_secs(10 * i as u64))
                .unwrap();
        }
        // "a" was just written (it is kept whatever its time).
        evict(&dir, &dir.join("a.p3dprep"));
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        std::fs::remove_dir_all(&dir).unwrap();
        let mut want = vec!["a.p3dprep", "notes.txt"];
        want.extend(["d.p3dprep"].iter().take(KEEP - 1));
        want.sort();
        assert_eq!(left, want);
    }
}
