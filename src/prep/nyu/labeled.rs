//! Reading `nyu_depth_v2_labeled.mat`: the HDF5 file checked before anything
//! is allocated (chunk sizes, the root heap, element types), then one frame at
//! a time, transposed from MATLAB's column-major order to row-major.
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::prep::nyu::bts::bts_depth_mm;
use crate::prep::nyu::split::{DepthKind, Rgb, DEPTH_PNG_SCALE};
use hdf5::types::{FloatSize, IntSize, Reference, TypeDescriptor};
use std::path::{Path, PathBuf};

/// The version of the HDF5 C library this program runs, as the library itself
/// reports it (`H5get_libversion`). It is the copy hdf5-metno-src builds from
/// its bundled sources and links statically (hdf5-metno's `static` feature),
/// not a system libhdf5: 1.10.8's crashes on damaged files are why
/// (RELIABILITY.md, `nyu_mat`). `p3d-tools --version` prints it.
pub fn hdf5_version() -> (u8, u8, u8) {
    hdf5::library_version()
}

/// An open `nyu_depth_v2_labeled.mat` (or any HDF5 file with the same layout).
pub struct LabeledSet {
    path: PathBuf,
    file: hdf5::File,
    images: hdf5::Dataset,
    frames: usize,
    width: usize,
    height: usize,
}

impl std::fmt::Debug for LabeledSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LabeledSet")
            .field("path", &self.path)
            .field("frames", &self.frames)
            .field("width", &self.width)
            .field("height", &self.height)
            .finish()
    }
}

/// A chunked dataset may not have more chunks than its file could index (a
/// chunk-index entry takes well over 8 bytes; floor 4096): the HDF5 library
/// walks every chunk of a read, and damaged chunk dimensions of 1 x 1 made a
/// frame read take seconds (found by fuzzing).
fn check_chunks(path: &Path, ds: &hdf5::Dataset, name: &str, file_len: u64) -> Result<()> {
    let Some(chunk) = ds.chunk() else {
        return Ok(());
    };
    let shape = ds.shape();
    let count = shape
        .iter()
        .zip(&chunk)
        .try_fold(1usize, |a, (&d, &c)| a.checked_mul(d.div_ceil(c.max(1))));
    let limit = (file_len as usize / 8).max(4096);
    if count.is_none_or(|n| n > limit) {
        return Err(Error::format(
            path,
            format!(
                "dataset `{name}` of shape {shape:?} in chunks of {chunk:?} has more chunks than the \
                 file can index (damaged file?)"
            ),
        ));
    }
    Ok(())
}

/// HDF5 2.x reads a local heap's free list by following each free block's
/// `next` offset to the end marker, with no guard against a loop: a free block
/// that leads back to one already listed (two fuzzed inputs: offset 48 -> 48 in
/// the root group's heap) makes `H5HL__fl_deserialize` allocate a list node per
/// turn until memory runs out (7-15 s to the fuzzer's 4 GiB; the whole machine's
/// memory without a limit). Every lookup by name (`images`, `depths`, ...) reads
/// the root group's heap, so its free list is walked here first, by the format's
/// rules, and a loop is an error. What this does not know (superblock v2/v3,
/// object header v2, a symbol-table message in a continuation block, a group
/// without a local heap) and any damage the library itself stops at is left to
/// the library.
fn check_root_heap(path: &Path, len: u64) -> Result<()> {
    let Ok(mut file) = std::fs::File::open(path) else {
        return Ok(()); // the library reports it
    };
    match root_heap_loop(&mut file, len) {
        Ok(Some((heap, block))) => Err(Error::format(
            path,
            format!(
                "the root group's local heap (address {heap}) has a free list that loops back to \
                 offset {block} (damaged file?)"
            ),
        )),
        _ => Ok(()),
    }
}

/// The first free-list offset that the root group's local heap lists twice, with
/// the heap's address; `None` where the list ends, or where the library's own
/// checks end the walk with an error.
fn root_heap_loop(file: &mut std::fs::File, len: u64) -> std::io::Result<Option<(u64, u64)>> {
    use std::io::{Read, Seek, SeekFrom};
    fn read_at(file: &mut std::fs::File, at: u64, buf: &mut [u8]) -> std::io::Result<()> {
        file.seek(SeekFrom::Start(at))?;
        file.read_exact(buf)
    }
    fn le(b: &[u8]) -> u64 {
        b.iter().rev().fold(0, |a, &x| (a << 8) | x as u64)
    }
    // The superblock is at 0 or at 512 * 2^k (after a user block; MATLAB's is
    // 512), and every address is relative to where it is.
    let mut base = 0u64;
    let mut sig = [0u8; 8];
    loop {
        if base.saturating_add(8) > len {
            return Ok(None);
        }
        read_at(file, base, &mut sig)?;
        if &sig == b"\x89HDF\r\n\x1a\n" {
            break;
        }
        base = if base == 0 { 512 } else { base * 2 };
    }
    let mut sb = [0u8; 104];
    read_at(file, base, &mut sb)?;
    let (version, o, l) = (sb[8], sb[13] as usize, sb[14] as usize);
    if version > 1 || !matches!(o, 2 | 4 | 8) || !matches!(l, 2 | 4 | 8) {
        return Ok(None);
    }
    // Base, free-space, end-of-file and driver addresses, then the root group's
    // symbol-table entry: link name offset, object header address, cache type,
    // reserved, and a scratch pad that caches the B-tree and heap addresses.
    let entry = 24 + if version == 1 { 4 } else { 0 } + 4 * o;
    let header = le(&sb[entry + o..entry + 2 * o]);
    let cache_type = le(&sb[entry + 2 * o..entry + 2 * o + 4]);
    let mut heaps = Vec::new();
    if cache_type == 1 {
        heaps.push(le(&sb[entry + 2 * o + 8 + o..entry + 2 * o + 8 + 2 * o]));
    }
    // The root object header (version 1): its symbol-table message (type 0x11:
    // B-tree address, heap address) is the one the library reads.
    let mut prefix = [0u8; 16];
    if let Some(at) = base.checked_add(header) {
        if read_at(file, at, &mut prefix).is_ok() && prefix[0] == 1 {
            let size = (le(&prefix[8..12]) as usize).min(1 << 16);
            let mut msgs = vec![0u8; size];
            if read_at(file, at + 16, &mut msgs).is_ok() {
                let mut p = 0;
                while p + 8 <= size {
                    let (kind, n) = (le(&msgs[p..p + 2]), le(&msgs[p + 2..p + 4]) as usize);
                    if kind == 0x11 && p + 8 + 2 * o <= size {
                        heaps.push(le(&msgs[p + 8 + o..p + 8 + 2 * o]));
                    }
                    p += 8 + n;
                }
            }
        }
    }
    heaps.dedup();
    for heap in heaps {
        // "HEAP", version 0, 3 reserved, data size, free-list head, data address.
        let mut h = vec![0u8; 8 + 2 * l + o];
        let Some(at) = base.checked_add(heap) else {
            continue;
        };
        if read_at(file, at, &mut h).is_err() || &h[..5] != b"HEAP\0" {
            continue;
        }
        let (size, mut free) = (le(&h[8..8 + l]), le(&h[8 + l..8 + 2 * l]));
        let Some(data) = base.checked_add(le(&h[8 + 2 * l..])) else {
            continue;
        };
        let mut listed = std::collections::HashSet::new();
        let mut block = vec![0u8; 2 * l];
        // 1 ends the list. Each block starts with the next block's offset and its
        // own size; the library refuses a block beyond the data, a next offset of
        // 0 and a size beyond the data, so only a loop goes on for ever.
        while free != 1 {
            if free.checked_add(2 * l as u64).is_none_or(|end| end > size) {
                break;
            }
            if !listed.insert(free) {
                return Ok(Some((heap, free)));
            }
            if read_at(file, data.saturating_add(free), &mut block).is_err() {
                break;
            }
            let (next, n) = (le(&block[..l]), le(&block[l..]));
            if next == 0 || free.checked_add(n).is_none_or(|end| end > size) {
                break;
            }
            free = next;
        }
    }
    Ok(None)
}

/// The largest frame [`LabeledSet::open`] accepts (NYU's are 640 x 480).
pub const MAX_FRAME_PIXELS: usize = 1 << 26;

impl LabeledSet {
    /// Opens the file and checks `images` (N x 3 x W x H uint8 in HDF5 order).
    /// The depth datasets are checked by [`LabeledSet::check_depth`] and on first use.
    pub fn open(path: &Path) -> Result<Self> {
        let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
        if meta.is_dir() {
            return Err(Error::format(path, "is a directory, not a .mat file"));
        }
        check_root_heap(path, meta.len())?;
        let file = hdf5::File::with_options()
            // Each dataset gets a 64 MiB chunk cache: frames are read one at a
            // time, and a compressed chunk that spans several of them is then
            // decompressed once rather than once per frame and channel.
            .with_fapl(|p| p.chunk_cache(4099, 64 << 20, 1.0))
            .open(path)
            .map_err(|e| Error::format(path, not_hdf5_reason(path, &e)))?;
        if !file.link_exists("images") {
            return Err(Error::format(
                path,
                "no dataset `images` (the RGB frames): is this nyu_depth_v2_labeled.mat?",
            ));
        }
        let images = file
            .dataset("images")
            .map_err(|e| Error::format(path, format!("dataset `images`: {e}")))?;
        let shape = images.shape();
        if shape.len() != 4 || shape[1] != 3 || shape[2] == 0 || shape[3] == 0 {
            return Err(Error::format(
                path,
                format!(
                    "dataset `images` has HDF5 shape {shape:?}; expected N x 3 x 640 x 480 \
                     (MATLAB's 480 x 640 x 3 x N)"
                ),
            ));
        }
        check_type(path, &images, "images", "uint8", |t| {
            matches!(t, TypeDescriptor::Unsigned(IntSize::U1))
        })?;
        // Frames are read whole: a damaged shape must be an error, not a request
        // for terabytes (found by fuzzing; the depth datasets must match it).
        // Nor may it claim more pixels than its bytes can hold: deflate packs at
        // most 1032:1 and photos far less, so beyond 256 bytes per file byte it
        // is damage (a plausible-looking 8192 x 8192 header took the HDF5
        // library 20 s to fill).
        let budget = (meta.len() as usize).saturating_mul(256).saturating_add(1 << 20);
        let claimed = shape[..3].iter().try_fold(shape[3], |a, &d| a.checked_mul(d));
        if shape[2]
            .checked_mul(shape[3])
            .is_none_or(|p| p > MAX_FRAME_PIXELS)
            || claimed.is_none_or(|c| c > budget)
        {
            return Err(Error::format(
                path,
                format!(
                    "dataset `images` has HDF5 shape {shape:?}: {} frames of {} x {} are more \
                     than a {}-byte file holds, or beyond the {MAX_FRAME_PIXELS}-pixel frame \
                     limit (damaged file?)",
                    shape[0],
                    shape[3],
                    shape[2],
                    meta.len()
                ),
            ));
        }
        check_chunks(path, &images, "images", meta.len())?;
        Ok(LabeledSet {
            path: path.to_path_buf(),
            file,
            images,
            frames: shape[0],
            width: shape[2],
            height: shape[3],
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// N, the number of frames in `images`.
    pub fn frame_count(&self) -> usize {
        self.frames
    }

    /// Frame width (640 in the official file).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Frame height (480 in the official file).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Checks that the depth dataset exists and is N x W x H float32/float64.
    pub fn check_depth(&self, kind: DepthKind) -> Result<()> {
        self.depth_dataset(kind).map(|_| ())
    }

    pub(super) fn depth_dataset(&self, kind: DepthKind) -> Result<hdf5::Dataset> {
        let name = kind.dataset();
        if !self.file.link_exists(name) {
            return Err(Error::format(
                &self.path,
                format!(
                    "no dataset `{name}` (the {} depth maps): is this nyu_depth_v2_labeled.mat?",
                    kind.name()
                ),
            ));
        }
        let ds = self
            .file
            .dataset(name)
            .map_err(|e| Error::format(&self.path, format!("dataset `{name}`: {e}")))?;
        let shape = ds.shape();
        if shape != [self.frames, self.width, self.height] {
            return Err(Error::format(
                &self.path,
                format!(
                    "dataset `{name}` has HDF5 shape {shape:?}; `images` ({:?}) needs {:?}",
                    self.images.shape(),
                    [self.frames, self.width, self.height]
                ),
            ));
        }
        check_type(&self.path, &ds, name, "float32 or float64", |t| {
            matches!(t, TypeDescriptor::Float(FloatSize::U4 | FloatSize::U8))
        })?;
        let len = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        check_chunks(&self.path, &ds, name, len)?;
        Ok(ds)
    }

    pub(super) fn check_index(&self, index: usize) -> Result<usize> {
        if index == 0 || index > self.frames {
            return Err(Error::Invalid(format!(
                "{}: frame {index} does not exist (the file has frames 1..={})",
                self.path.display(),
                self.frames
            )));
        }
        Ok(index - 1)
    }

    /// Frame `index` (1-based) of `images`, transposed to row-major H x W x 3.
    pub fn read_rgb(&self, index: usize) -> Result<Rgb> {
        let k = self.check_index(index)?;
        let (w, h) = (self.width, self.height);
        let mut data = vec![0u8; w * h * 3];
        for ch in 0..3 {
            let plane = self
                .images
                .read_slice_2d::<u8, _>((k, ch, .., ..))
                .map_err(|e| self.read_error("images", index, e))?;
            let plane = plane
                .as_slice()
                .ok_or_else(|| self.layout_error("images", index))?;
            // plane[col * h + row] is MATLAB's images(row, col, ch, k).
            for (col, column) in plane.chunks_exact(h).enumerate() {
                for (row, &v) in column.iter().enumerate() {
                    data[(row * w + col) * 3 + ch] = v;
                }
            }
        }
        Ok(Rgb {
            width: w,
            height: h,
            data,
        })
    }

    /// Frame `index` (1-based) of `depths` or `rawDepths` in metres, row-major H x W
    /// (float64 files narrowed to float32, the in-memory depth type).
    pub fn read_depth(&self, index: usize, kind: DepthKind) -> Result<DepthMap> {
        let k = self.check_index(index)?;
        let ds = self.depth_dataset(kind)?;
        let metres = self.read_plane_f64(&ds, kind, k)?;
        DepthMap::new(
            self.width,
            self.height,
            metres.iter().map(|&m| m as f32).collect(),
        )
    }

    /// Frame `index` (1-based) of `depths` or `rawDepths` in whole millimetres,
    /// `round(metres * 1000)` computed in float64 (exact for float32 files);
    /// [`write_depth`](crate::io::write_depth) with scale 1 then clamps to 0..=65535, non-finite -> 0.
    pub fn read_depth_mm(&self, index: usize, kind: DepthKind) -> Result<DepthMap> {
        let k = self.check_index(index)?;
        let ds = self.depth_dataset(kind)?;
        self.read_mm(&ds, kind, k)
    }

    pub(super) fn read_mm(&self, ds: &hdf5::Dataset, kind: DepthKind, k: usize) -> Result<DepthMap> {
        let metres = self.read_plane_f64(ds, kind, k)?;
        let mm = metres
            .iter()
            .map(|&m| (m * f64::from(DEPTH_PNG_SCALE)).round().clamp(-1.0, 65535.0) as f32)
            .collect();
        DepthMap::new(self.width, self.height, mm)
    }

    /// Frame `index` (1-based) of `rawDepths` in millimetres as BTS stores them
    /// ([`bts_depth_mm`]: x 1000 in the file's precision, truncated to uint16).
    pub fn read_bts_depth_mm(&self, index: usize) -> Result<DepthMap> {
        let k = self.check_index(index)?;
        let ds = self.depth_dataset(DepthKind::Raw)?;
        self.read_bts_mm(&ds, k)
    }

    pub(super) fn read_bts_mm(&self, ds: &hdf5::Dataset, k: usize) -> Result<DepthMap> {
        let single = ds.dtype().map(|t| t.size() == 4).unwrap_or(true);
        let metres = self.read_plane_f64(ds, DepthKind::Raw, k)?;
        let mm = metres
            .iter()
            .map(|&m| f32::from(bts_depth_mm(m, single)))
            .collect();
        DepthMap::new(self.width, self.height, mm)
    }

    /// The `sceneTypes` string of every frame, in frame order (entry k-1 for
    /// frame k): BTS's scene folder names. The dataset must exist and hold one
    /// object reference per frame (else an error naming the file); an entry that
    /// does not resolve to a char array, or is no usable folder name, is an `Err`
    /// with the reason, so that only that frame fails.
    pub fn scene_types(&self) -> Result<Vec<std::result::Result<String, String>>> {
        let name = "sceneTypes";
        if !self.file.link_exists(name) {
            return Err(Error::format(
                &self.path,
                "no dataset `sceneTypes` (each frame's scene type, BTS's folder names): \
                 --layout bts needs it; is this nyu_depth_v2_labeled.mat? (--layout flat does without)",
            ));
        }
        let ds = self
            .file
            .dataset(name)
            .map_err(|e| Error::format(&self.path, format!("dataset `{name}`: {e}")))?;
        check_type(&self.path, &ds, name, "object references (a MATLAB cell)", |t| {
            matches!(t, TypeDescriptor::Reference(Reference::Object))
        })?;
        let shape = ds.shape();
        let count: usize = shape.iter().product();
        if count != self.frames || shape.iter().filter(|&&d| d != 1).count() > 1 {
            return Err(Error::format(
                &self.path,
                format!(
                    "dataset `{name}` has HDF5 shape {shape:?}; expected 1 x {} (one entry per frame of `images`)",
                    self.frames
                ),
            ));
        }
        let refs = ds
            .read_raw::<hdf5::ObjectReference1>()
            .map_err(|e| Error::format(&self.path, format!("dataset `{name}`: {e}")))?;
        Ok(refs.iter().map(|r| self.char_array(r)).collect())
    }

    /// A referenced MATLAB char array (uint16 UTF-16 code units) as a folder name.
    fn char_array(&self, r: &hdf5::ObjectReference1) -> std::result::Result<String, String> {
        let ds = match self.file.dereference(r) {
            Ok(hdf5::ReferencedObject::Dataset(ds)) => ds,
            Ok(_) => return Err("`sceneTypes` entry is not a dataset".into()),
            Err(e) => return Err(format!("`sceneTypes` entry does not resolve: {e}")),
        };
        let units = ds
            .read_raw::<u16>()
            .map_err(|e| format!("`sceneTypes` entry is not a uint16 char array: {e}"))?;
        let text =
            String::from_utf16(&units).map_err(|_| "`sceneTypes` entry is not valid UTF-16".to_string())?;
        if text.is_empty()
            || text == "."
            || text == ".."
            || text
                .chars()
                .any(|c| c == '/' || c == '\\' || c.is_whitespace() || c.is_control())
        {
            return Err(format!(
                "scene type {text:?} cannot be a folder name in BTS's lists (empty, `.`/`..`, a slash or whitespace)"
            ));
        }
        Ok(text)
    }

    /// One H x W plane of a depth dataset, row-major, as float64 (a float32 file
    /// converts exactly).
    fn read_plane_f64(&self, ds: &hdf5::Dataset, kind: DepthKind, k: usize) -> Result<Vec<f64>> {
        let (w, h) = (self.width, self.height);
        let plane = ds
            .read_slice_2d::<f64, _>((k, .., ..))
            .map_err(|e| self.read_error(kind.dataset(), k + 1, e))?;
        let plane = plane
            .as_slice()
            .ok_or_else(|| self.layout_error(kind.dataset(), k + 1))?;
        let mut data = vec![0f64; w * h];
        for (col, column) in plane.chunks_exact(h).enumerate() {
            for (row, &v) in column.iter().enumerate() {
                data[row * w + col] = v;
            }
        }
        Ok(data)
    }

    fn read_error(&self, dataset: &str, index: usize, e: hdf5::Error) -> Error {
        Error::format(&self.path, format!("dataset `{dataset}`, frame {index}: {e}"))
    }

    fn layout_error(&self, dataset: &str, index: usize) -> Error {
        Error::format(
            &self.path,
            format!("dataset `{dataset}`, frame {index}: the HDF5 library returned a non-contiguous array"),
        )
    }
}

fn check_type(
    path: &Path,
    ds: &hdf5::Dataset,
    name: &str,
    expected: &str,
    ok: impl Fn(&TypeDescriptor) -> bool,
) -> Result<()> {
    let t = ds
        .dtype()
        .and_then(|d| d.to_descriptor())
        .map_err(|e| Error::format(path, format!("dataset `{name}`: unreadable element type: {e}")))?;
    if ok(&t) {
        Ok(())
    } else {
        Err(Error::format(
            path,
            format!("dataset `{name}` holds {t:?} elements; expected {expected}"),
        ))
    }
}

/// Why HDF5 refused to open the file, in the user's terms.
fn not_hdf5_reason(path: &Path, e: &hdf5::Error) -> String {
    let mut head = [0u8; 128];
    let n = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
        .unwrap_or(0);
    let head = String::from_utf8_lossy(&head[..n]);
    if head.starts_with("MATLAB") && !head.starts_with("MATLAB 7.3") {
        let version: String = head.chars().take_while(|&c| c != ',').collect();
        format!(
            "a {version} (not HDF5): the labeled set is MATLAB v7.3; \
             re-save it with save(..., '-v7.3') or download nyu_depth_v2_labeled.mat again"
        )
    } else if e.to_string().contains("unable to lock file") {
        format!(
            "{e}: another program holds the file's HDF5 lock, or the file system does not \
             support locking (NFS, Lustre): set HDF5_USE_FILE_LOCKING=FALSE to read it anyway"
        )
    } else {
        format!("not a readable HDF5 / MATLAB v7.3 file (truncated download?): {e}")
    }
}
