//! The official NYU Depth v2 labeled set, `nyu_depth_v2_labeled.mat`, and its
//! official train/test split.
//!
//! The file is MATLAB v7.3, i.e. HDF5 behind a 512-byte user block. MATLAB
//! stores arrays column-major and HDF5 row-major, so HDF5 sees every MATLAB
//! dimension reversed:
//!
//! | dataset | MATLAB | HDF5 shape | HDF5 element | content |
//! |---|---|---|---|---|
//! | `images` | 480 x 640 x 3 x N uint8 | N x 3 x 640 x 480 | `[k][ch][col][row]` | RGB |
//! | `depths` | 480 x 640 x N single | N x 640 x 480 | `[k][col][row]` | metres, holes filled by the toolbox |
//! | `rawDepths` | 480 x 640 x N single | N x 640 x 480 | `[k][col][row]` | metres, 0 = no measurement |
//!
//! [`LabeledSet`] reads one frame at a time (the file is 2.8 GB) and returns it
//! row-major, 480 rows x 640 columns: MATLAB's `images(r, c, :, k)` is pixel
//! (row r, col c) of frame k. Frame indices in this module are MATLAB's, 1-based,
//! as in `splits.mat`; [`Numbering`] decides the number in the file names.
//!
//! `sceneTypes` (and `scenes`) are MATLAB cells, 1 x N in HDF5: object
//! references to `uint16` char columns (`kitchen`, `living_room`, ...).
//!
//! [`extract`] writes one frame's two files for a list of frames, in parallel,
//! each file atomically, skipping files that already exist, in one of two layouts:
//!
//! - [`Layout::Bts`], BTS's `utils/extract_official_train_test_set_from_mat.py`,
//!   the `official_splits/` tree that BTS, AdaBins, ZoeDepth and P3Depth evaluate
//!   on: `{test,train}/{sceneType}/rgb_%05d.jpg` (the frame with a black boundary,
//!   JPEG as OpenCV writes it) and `sync_depth_%05d.png` (`rawDepths` x 1000
//!   truncated to uint16), 0-based numbers, and the lists
//!   `nyudepthv2_{test,train}_files_with_gt.txt` ([`write_bts_list`]);
//! - [`Layout::Flat`]: `rgb_%05d.png` (the whole frame) and `sync_depth_%05d.png`
//!   (`round(metres * 1000)` of `depths` or `rawDepths`) in one folder, and
//!   `nyu_labeled_{test,train}.txt` ([`write_list`]).
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::io::jpeg::{encode_rgb_like_opencv, OPENCV_QUALITY};
use crate::io::{write_atomically, write_depth, DepthScale};
use hdf5::types::{FloatSize, IntSize, Reference, TypeDescriptor};
use rayon::iter::{ParallelBridge, ParallelIterator};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Frames in the official labeled set.
pub const OFFICIAL_FRAMES: usize = 1449;
/// The focal length (pixels) that BTS-style split files put in their third column.
pub const FOCAL: &str = "518.8579";
/// Depth PNGs store millimetres.
pub const DEPTH_PNG_SCALE: f32 = 1000.0;

const TEST_1BASED: &str = include_str!("../../../fixtures/splits/nyu_labeled_test_1based.txt");
const TRAIN_1BASED: &str = include_str!("../../../fixtures/splits/nyu_labeled_train_1based.txt");

/// One half of the official split (`testNdxs` / `trainNdxs` of the toolbox's `splits.mat`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Split {
    Test,
    Train,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Test => "test",
            Split::Train => "train",
        }
    }

    /// The list that `--layout flat` writes for this split: `nyu_labeled_test.txt`.
    pub fn list_name(self) -> String {
        format!("nyu_labeled_{}.txt", self.name())
    }

    /// BTS's name for this split's list: `nyudepthv2_test_files_with_gt.txt`.
    pub fn bts_list_name(self) -> String {
        format!("nyudepthv2_{}_files_with_gt.txt", self.name())
    }
}

/// The official split as sorted 1-based frame indices: 654 test, 795 train frames,
/// together exactly `1..=1449`.
pub fn official_split(split: Split) -> Vec<usize> {
    let text = match split {
        Split::Test => TEST_1BASED,
        Split::Train => TRAIN_1BASED,
    };
    text.split_whitespace()
        .map(|t| {
            t.parse()
                .expect("the embedded split files hold one integer per line")
        })
        .collect()
}

/// The official split that 1-based frame `index` belongs to (`None` beyond 1449).
pub fn split_of(index: usize) -> Option<Split> {
    use std::sync::OnceLock;
    static TEST: OnceLock<std::collections::HashSet<usize>> = OnceLock::new();
    let test = TEST.get_or_init(|| official_split(Split::Test).into_iter().collect());
    match index {
        0 => None,
        i if i > OFFICIAL_FRAMES => None,
        i if test.contains(&i) => Some(Split::Test),
        _ => Some(Split::Train),
    }
}

/// The folder layout and conventions of [`extract`]'s output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// BTS's official_splits tree: {test,train}/SCENE_TYPE/rgb_NNNNN.jpg and
    /// sync_depth_NNNNN.png, raw depth truncated to mm, black boundary, BTS's lists
    Bts,
    /// One folder: rgb_NNNNN.png (whole frame), sync_depth_NNNNN.png (filled or raw,
    /// rounded to mm), nyu_labeled_{test,train}.txt
    Flat,
}

impl Layout {
    pub fn name(self) -> &'static str {
        match self {
            Layout::Bts => "bts",
            Layout::Flat => "flat",
        }
    }
}

/// The RGB file format of [`Layout::Bts`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RgbFormat {
    /// JPEG as OpenCV's cv2.imwrite writes it (quality 95, 4:2:0, libjpeg-turbo): BTS's files
    Jpg,
    /// The same pixels (black boundary included) losslessly, as 8-bit RGB PNG
    Png,
}

impl RgbFormat {
    /// The flag value and file extension: `jpg` or `png`.
    pub fn name(self) -> &'static str {
        match self {
            RgbFormat::Jpg => "jpg",
            RgbFormat::Png => "png",
        }
    }
}

/// The pixels BTS keeps of each frame, rows 7..474 and columns 7..632 (its
/// `image_black_boundary[7:474, 7:632, :] = image[7:474, 7:632, :]`); the rest
/// is set to 0. On frames smaller than 480 x 640 the ranges are clipped.
pub const BTS_KEPT_ROWS: std::ops::Range<usize> = 7..474;
pub const BTS_KEPT_COLS: std::ops::Range<usize> = 7..632;

/// Sets every pixel outside [`BTS_KEPT_ROWS`] x [`BTS_KEPT_COLS`] to black.
pub fn black_boundary(rgb: &mut Rgb) {
    let (w, h) = (rgb.width, rgb.height);
    let cols = BTS_KEPT_COLS.start.min(w)..BTS_KEPT_COLS.end.min(w);
    for (row, line) in rgb.data.chunks_exact_mut(w * 3).enumerate().take(h) {
        if BTS_KEPT_ROWS.contains(&row) {
            line[..cols.start * 3].fill(0);
            line[cols.end * 3..].fill(0);
        } else {
            line.fill(0);
        }
    }
}

/// One depth value as BTS stores it: `(depth_raw * 1000.0).astype(np.uint16)`.
/// The product is taken in the dataset's precision (`single`: float32 for the
/// real file, since numpy keeps float32 when a float32 array meets a Python
/// float; 30 pixels of the golden file differ from a float64 product), then
/// cast by [`numpy_astype_u16`].
pub fn bts_depth_mm(metres: f64, single: bool) -> u16 {
    let mm = if single {
        f64::from(metres as f32 * 1000.0f32)
    } else {
        metres * 1000.0
    };
    numpy_astype_u16(mm)
}

/// numpy's `astype(np.uint16)` of a float on x86-64 (numpy 1.26 and 2.x alike,
/// checked): in range it truncates toward zero (1234.99 -> 1234, -0.7 -> 0).
/// Out of range C leaves the cast undefined and numpy inherits what the compiler
/// emits, a truncating conversion to int32 of which the low 16 bits are kept: so
/// 70000.0 -> 4464 (wraps mod 65536), -1.5 -> 65535, and NaN, +-inf and
/// |v| >= 2^31 (int32's "indefinite" 0x80000000) -> 0. The faithful mode copies
/// that quirk here, in one place; the real `rawDepths` (0 to ~10 m) never reach it.
pub fn numpy_astype_u16(v: f64) -> u16 {
    if v.is_nan() || v.abs() >= 2_147_483_648.0 {
        0
    } else {
        (v as i32) as u16
    }
}

/// Which depth dataset to extract.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthKind {
    /// `depths`: the toolbox's colorization fill, no holes.
    Filled,
    /// `rawDepths`: the projected Kinect depth, 0 where there was no measurement.
    Raw,
}

impl DepthKind {
    /// The flag value: `filled` or `raw`.
    pub fn name(self) -> &'static str {
        match self {
            DepthKind::Filled => "filled",
            DepthKind::Raw => "raw",
        }
    }

    /// The dataset's name in the .mat file.
    pub fn dataset(self) -> &'static str {
        match self {
            DepthKind::Filled => "depths",
            DepthKind::Raw => "rawDepths",
        }
    }
}

/// How a 1-based frame index becomes the number in `rgb_%05d.png`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Numbering {
    /// 0-based: frame k is `rgb_{k-1}`, as BTS names its files and lists them
    /// in nyudepthv2_test_files_with_gt.txt
    // (BTS's utils/extract_official_train_test_set_from_mat.py writes frame
    // `i + 1` of splits.mat as `rgb_%05d % i`; every code base that reuses its
    // split files, P3Depth's included, expects these names.)
    Bts,
    /// 1-based: frame k is `rgb_{k}`, MATLAB's index and the number in splits.mat
    Matlab,
}

impl Numbering {
    /// The flag value: `bts` or `matlab`.
    pub fn name(self) -> &'static str {
        match self {
            Numbering::Bts => "bts",
            Numbering::Matlab => "matlab",
        }
    }

    /// The number in the file names of 1-based frame `index`.
    pub fn file_number(self, index: usize) -> usize {
        match self {
            Numbering::Bts => index - 1,
            Numbering::Matlab => index,
        }
    }

    pub fn rgb_name(self, index: usize) -> String {
        format!("rgb_{:05}.png", self.file_number(index))
    }

    pub fn depth_name(self, index: usize) -> String {
        format!("sync_depth_{:05}.png", self.file_number(index))
    }

    /// One line of a BTS-style split file: `rgb_00000.png sync_depth_00000.png 518.8579`.
    pub fn list_line(self, index: usize) -> String {
        format!("{} {} {FOCAL}", self.rgb_name(index), self.depth_name(index))
    }
}

/// An 8-bit RGB frame, row-major, `width * height * 3` bytes (R, G, B per pixel).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb {
    pub fn pixel(&self, row: usize, col: usize) -> [u8; 3] {
        let i = (row * self.width + col) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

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

    fn depth_dataset(&self, kind: DepthKind) -> Result<hdf5::Dataset> {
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

    fn check_index(&self, index: usize) -> Result<usize> {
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
    /// [`write_depth`] with scale 1 then clamps to 0..=65535, non-finite -> 0.
    pub fn read_depth_mm(&self, index: usize, kind: DepthKind) -> Result<DepthMap> {
        let k = self.check_index(index)?;
        let ds = self.depth_dataset(kind)?;
        self.read_mm(&ds, kind, k)
    }

    fn read_mm(&self, ds: &hdf5::Dataset, kind: DepthKind, k: usize) -> Result<DepthMap> {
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

    fn read_bts_mm(&self, ds: &hdf5::Dataset, k: usize) -> Result<DepthMap> {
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

/// What happened to one frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FrameStatus {
    /// At least one of its two files was written.
    Written,
    /// Both files already existed.
    Skipped,
    /// Reading or writing failed; files that were complete are kept.
    Failed(String),
}

/// The outcome of one frame of [`extract`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameResult {
    pub index: usize,
    pub status: FrameStatus,
}

/// Where one frame's two files go.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Target {
    /// The 1-based frame.
    pub index: usize,
    pub rgb: PathBuf,
    pub depth: PathBuf,
}

/// [`Layout::Flat`]'s files: `out/rgb_NNNNN.png`, `out/sync_depth_NNNNN.png`.
pub fn flat_targets(out: &Path, frames: &[usize], numbering: Numbering) -> Vec<Target> {
    frames
        .iter()
        .map(|&index| Target {
            index,
            rgb: out.join(numbering.rgb_name(index)),
            depth: out.join(numbering.depth_name(index)),
        })
        .collect()
}

/// [`Layout::Bts`]'s files of 1-based frame `index` (named with the 0-based
/// number, BTS's `%05d % i`): `out/{split}/{scene}/rgb_NNNNN.{jpg,png}` and
/// `.../sync_depth_NNNNN.png`.
pub fn bts_target(out: &Path, index: usize, split: Split, scene: &str, rgb: RgbFormat) -> Target {
    let dir = out.join(split.name()).join(scene);
    let n = index - 1;
    Target {
        index,
        rgb: dir.join(format!("rgb_{n:05}.{}", rgb.name())),
        depth: dir.join(format!("sync_depth_{n:05}.png")),
    }
}

/// How [`extract`] turns a frame into its two files.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// [`Layout::Flat`]: the whole frame as PNG; `round(metres * 1000)` of the chosen depths.
    Flat(DepthKind),
    /// [`Layout::Bts`]: the black boundary, JPEG (as OpenCV) or PNG; `rawDepths`
    /// by [`bts_depth_mm`].
    Bts(RgbFormat),
}

impl Encoding {
    fn depth_kind(self) -> DepthKind {
        match self {
            Encoding::Flat(kind) => kind,
            Encoding::Bts(_) => DepthKind::Raw,
        }
    }
}

/// One frame as read, waiting to be encoded: `None` where the file exists already.
struct Job<'a> {
    pos: usize,
    target: &'a Target,
    rgb: Option<Result<Rgb>>,
    depth: Option<Result<DepthMap>>,
}

/// Writes each target's RGB and depth file. A file that exists already is kept
/// (reruns resume); every file is written atomically, so an interrupted run
/// leaves no partial file; missing folders are created.
///
/// One thread reads the frames in the order of `targets` (give them in file
/// order: the file is then read in one pass; the HDF5 library serializes its
/// calls anyway) and the rayon pool encodes and writes them. `on_frame` is
/// called once per frame when it is done. Results come back in the order of
/// `targets`; a frame that fails does not stop the others.
pub fn extract(
    set: &LabeledSet,
    targets: &[Target],
    encoding: Encoding,
    on_frame: &(dyn Fn() + Sync),
) -> Result<Vec<FrameResult>> {
    let depth_ds = set.depth_dataset(encoding.depth_kind())?;
    let in_flight = 2 * rayon::current_num_threads() + 2;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Job>(in_flight);
    let mut results: Vec<(usize, FrameResult)> = std::thread::scope(|s| {
        let depth_ds = &depth_ds;
        let reader = s.spawn(move || {
            let mut done = Vec::new();
            for (pos, target) in targets.iter().enumerate() {
                let index = target.index;
                let k = match set.check_index(index) {
                    Ok(k) => k,
                    Err(e) => {
                        let status = FrameStatus::Failed(e.to_string());
                        done.push((pos, FrameResult { index, status }));
                        on_frame();
                        continue;
                    }
                };
                let need_rgb = !target.rgb.exists();
                let need_depth = !target.depth.exists();
                if !need_rgb && !need_depth {
                    let status = FrameStatus::Skipped;
                    done.push((pos, FrameResult { index, status }));
                    on_frame();
                    continue;
                }
                let depth = need_depth.then(|| match encoding {
                    Encoding::Flat(kind) => set.read_mm(depth_ds, kind, k),
                    Encoding::Bts(_) => set.read_bts_mm(depth_ds, k),
                });
                let job = Job {
                    pos,
                    target,
                    rgb: need_rgb.then(|| set.read_rgb(index)),
                    depth,
                };
                if tx.send(job).is_err() {
                    break;
                }
            }
            done
        });
        let mut written: Vec<(usize, FrameResult)> = rx
            .into_iter()
            .par_bridge()
            .map(|job| {
                let target = job.target;
                let mut errors = Vec::new();
                if let Some(rgb) = job.rgb {
                    if let Err(e) = rgb.and_then(|rgb| write_frame_rgb(&target.rgb, rgb, encoding)) {
                        errors.push(e.to_string());
                    }
                }
                if let Some(depth) = job.depth {
                    let written = depth.and_then(|mm| write_depth(&target.depth, &mm, DepthScale::png(1.0)));
                    if let Err(e) = written {
                        errors.push(e.to_string());
                    }
                }
                on_frame();
                let status = if errors.is_empty() {
                    FrameStatus::Written
                } else {
                    errors.dedup();
                    FrameStatus::Failed(errors.join("; "))
                };
                (
                    job.pos,
                    FrameResult {
                        index: target.index,
                        status,
                    },
                )
            })
            .collect();
        let done = reader.join().expect("the frame reader does not panic");
        written.extend(done);
        written
    });
    results.sort_by_key(|(pos, _)| *pos);
    Ok(results.into_iter().map(|(_, r)| r).collect())
}

fn write_frame_rgb(path: &Path, mut rgb: Rgb, encoding: Encoding) -> Result<()> {
    match encoding {
        Encoding::Flat(_) => write_rgb_png(path, &rgb),
        Encoding::Bts(format) => {
            black_boundary(&mut rgb);
            match format {
                RgbFormat::Png => write_rgb_png(path, &rgb),
                RgbFormat::Jpg => {
                    let jpeg = encode_rgb_like_opencv(rgb.width, rgb.height, &rgb.data, OPENCV_QUALITY)
                        .map_err(|e| Error::io(path, e))?;
                    write_atomically(path, |f| f.write_all(&jpeg))
                }
            }
        }
    }
}

/// Writes an 8-bit RGB PNG atomically.
pub fn write_rgb_png(path: &Path, rgb: &Rgb) -> Result<()> {
    write_atomically(path, |file| {
        let mut enc = png::Encoder::new(file, rgb.width as u32, rgb.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(std::io::Error::other)?;
        writer
            .write_image_data(&rgb.data)
            .map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)
    })
}

/// Writes a flat split file (`rgb_%05d.png sync_depth_%05d.png 518.8579` per
/// frame, in the order given) atomically.
pub fn write_list(path: &Path, frames: &[usize], numbering: Numbering) -> Result<()> {
    write_atomically(path, |file| {
        for &index in frames {
            writeln!(file, "{}", numbering.list_line(index))?;
        }
        Ok(())
    })
}

/// One frame of a BTS list: the 1-based frame and its scene folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BtsEntry {
    pub index: usize,
    pub scene: String,
}

/// Lines of BTS's shipped `nyudepthv2_test_files_with_gt.txt` that are out of
/// path order, as (scene folder, 0-based frame, the frame it directly follows): the file is sorted by path except these 19 lines (e.g.
/// `bathroom/rgb_00669.jpg` comes after `bathroom/rgb_00696.jpg`), for no rule
/// we know of. The faithful order copies them; applied in this order, they turn
/// the sorted list of the complete file into BTS's, line for line.
const BTS_TEST_LIST_DISORDER: [(&str, usize, usize); 19] = [
    ("bathroom", 669, 696),
    ("bedroom", 179, 279),
    ("bedroom", 536, 280),
    ("bedroom", 960, 536),
    ("bedroom", 1000, 960),
    ("bedroom", 1052, 1000),
    ("bedroom", 1092, 1052),
    ("bedroom", 1122, 1092),
    ("bedroom", 1150, 1122),
    ("dining_room", 1386, 1410),
    ("kitchen", 198, 570),
    ("kitchen", 776, 758),
    ("kitchen", 811, 776),
    ("kitchen", 844, 811),
    ("living_room", 582, 1207),
    ("living_room", 1247, 1208),
    ("living_room", 1277, 1247),
    ("living_room", 1302, 1277),
    ("office", 37, 637),
];

/// The lines of a BTS list in BTS's order: `scene/rgb_%05d.jpg
/// scene/sync_depth_%05d.png 518.8579` (0-based numbers; `.png` RGB names with
/// [`RgbFormat::Png`]), sorted by path as BTS's lists are, with the shipped test
/// list's out-of-order lines ([`BTS_TEST_LIST_DISORDER`]) moved where BTS has
/// them when both frames of a pair are listed in BTS's scene for them.
pub fn bts_list_lines(entries: &[BtsEntry], rgb: RgbFormat) -> Vec<String> {
    let mut rows: Vec<(String, usize, String)> = entries
        .iter()
        .map(|e| {
            let n = e.index - 1;
            let line = format!(
                "{s}/rgb_{n:05}.{ext} {s}/sync_depth_{n:05}.png {FOCAL}",
                s = e.scene,
                ext = rgb.name()
            );
            (line, n, e.scene.clone())
        })
        .collect();
    rows.sort();
    rows.dedup();
    // Only where both frames carry the scene they have in BTS's list (the
    // real file's sceneTypes): other files are plainly sorted.
    for (scene, moved, after) in BTS_TEST_LIST_DISORDER {
        let Some(from) = rows.iter().position(|r| r.1 == moved && r.2 == scene) else {
            continue;
        };
        let Some(anchor) = rows.iter().position(|r| r.1 == after && r.2 == scene) else {
            continue;
        };
        let row = rows.remove(from);
        let anchor = if anchor > from { anchor - 1 } else { anchor };
        rows.insert(anchor + 1, row);
    }
    rows.into_iter().map(|r| r.0).collect()
}

/// Writes a BTS list ([`bts_list_lines`]) atomically, every line ending in a
/// newline as in the golden lists (BTS's shipped test list lacks the final one).
pub fn write_bts_list(path: &Path, entries: &[BtsEntry], rgb: RgbFormat) -> Result<()> {
    let lines = bts_list_lines(entries, rgb);
    write_atomically(path, |file| {
        for line in &lines {
            writeln!(file, "{line}")?;
        }
        Ok(())
    })
}

/// What a previous run into the same folder extracted (`nyu_extract.json`), so
/// that a rerun with other options does not silently mix layouts, depth kinds,
/// RGB formats or numberings. (Stamps written before `--layout` existed are
/// flat extractions with PNG RGB.)
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ExtractStamp {
    pub frames: usize,
    #[serde(default = "flat")]
    pub layout: Layout,
    pub depths: DepthKind,
    #[serde(default = "png")]
    pub rgb: RgbFormat,
    pub numbering: Numbering,
}

fn flat() -> Layout {
    Layout::Flat
}

fn png() -> RgbFormat {
    RgbFormat::Png
}

impl ExtractStamp {
    pub const FILE: &'static str = "nyu_extract.json";

    /// The options as flags: `--layout bts --rgb jpg` or `--layout flat --depths raw --numbering bts`.
    pub fn flags(&self) -> String {
        match self.layout {
            Layout::Bts => format!("--layout bts --rgb {}", self.rgb.name()),
            Layout::Flat => format!(
                "--layout flat --depths {} --numbering {}",
                self.depths.name(),
                self.numbering.name()
            ),
        }
    }

    /// Refuses when `out` holds a stamp that disagrees with `self`; writes it otherwise.
    pub fn check_or_write(&self, out: &Path) -> Result<()> {
        let path = out.join(Self::FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                let old: ExtractStamp = serde_json::from_str(&text)
                    .map_err(|e| Error::format(&path, format!("not an extraction stamp: {e}")))?;
                if old != *self {
                    return Err(Error::Invalid(format!(
                        "{} was extracted from a {}-frame file with {} and this run asks for a {}-frame \
                         file with {}: its existing files would be kept and mixed with new ones; use \
                         another --out or delete {}",
                        out.display(),
                        old.frames,
                        old.flags(),
                        self.frames,
                        self.flags(),
                        out.display()
                    )));
                }
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
                let json = serde_json::to_string_pretty(self).expect("the stamp serializes");
                write_atomically(&path, |f| writeln!(f, "{json}"))
            }
            Err(e) => Err(Error::io(&path, e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_split_is_the_toolbox_split() {
        let test = official_split(Split::Test);
        let train = official_split(Split::Train);
        assert_eq!((test.len(), train.len()), (654, 795));
        assert!(test.windows(2).all(|w| w[0] < w[1]));
        assert!(train.windows(2).all(|w| w[0] < w[1]));
        let mut all: Vec<usize> = test.iter().chain(&train).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (1..=OFFICIAL_FRAMES).collect::<Vec<_>>());
        assert_eq!(&test[..5], &[1, 2, 9, 14, 15]);
    }

    #[test]
    fn numbering() {
        assert_eq!(Numbering::Bts.rgb_name(1), "rgb_00000.png");
        assert_eq!(Numbering::Matlab.depth_name(1449), "sync_depth_01449.png");
        assert_eq!(
            Numbering::Bts.list_line(46),
            "rgb_00045.png sync_depth_00045.png 518.8579"
        );
    }

    #[test]
    fn astype_u16_truncates_and_wraps_like_numpy() {
        // Values from numpy 1.26.4 / 2.4 on x86-64: np.array([...]).astype(np.uint16).
        let cases = [
            (1234.99, 1234),
            (0.999, 0),
            (-0.7, 0),
            (65535.9, 65535),
            (65536.0, 0),
            (70000.0, 4464),
            (-1.5, 65535),
            (3e9, 0),
            (f64::NAN, 0),
            (f64::INFINITY, 0),
            (f64::NEG_INFINITY, 0),
        ];
        for (v, want) in cases {
            assert_eq!(numpy_astype_u16(v), want, "{v}");
        }
    }

    #[test]
    fn bts_depth_multiplies_in_the_file_precision() {
        // 0.7f32 * 1000 rounds to 700 in float32 but is 699.99998... in float64
        // (numpy: 700 for the float32 array, 699 after .astype(np.float64)).
        let m = f64::from(0.7f32);
        assert_eq!(bts_depth_mm(m, true), 700);
        assert_eq!(bts_depth_mm(m, false), 699);
        assert_eq!(bts_depth_mm(0.0, true), 0);
        assert_eq!(bts_depth_mm(2.5, true), 2500);
    }

    #[test]
    fn black_boundary_keeps_rows_7_to_473_and_cols_7_to_631() {
        let (w, h) = (640, 480);
        let mut rgb = Rgb {
            width: w,
            height: h,
            data: vec![200; w * h * 3],
        };
        black_boundary(&mut rgb);
        for (row, col, kept) in [
            (6, 100, false),
            (7, 7, true),
            (473, 631, true),
            (474, 100, false),
            (100, 6, false),
            (100, 632, false),
            (0, 0, false),
            (479, 639, false),
        ] {
            let want = if kept { [200; 3] } else { [0; 3] };
            assert_eq!(rgb.pixel(row, col), want, "row {row} col {col}");
        }
        let kept = rgb.data.iter().filter(|&&v| v == 200).count();
        assert_eq!(kept, (474 - 7) * (632 - 7) * 3);
        // A frame smaller than the boundary is all black, not a panic.
        let mut tiny = Rgb {
            width: 4,
            height: 3,
            data: vec![9; 36],
        };
        black_boundary(&mut tiny);
        assert!(tiny.data.iter().all(|&v| v == 0));
    }

    #[test]
    fn split_of_follows_the_official_split() {
        assert_eq!(split_of(1), Some(Split::Test));
        assert_eq!(split_of(3), Some(Split::Train));
        let test = official_split(Split::Test);
        let counted = (1..=OFFICIAL_FRAMES)
            .filter(|&i| split_of(i) == Some(Split::Test))
            .collect::<Vec<_>>();
        assert_eq!(counted, test);
        assert_eq!(split_of(0), None);
        assert_eq!(split_of(1450), None);
    }

    #[test]
    fn bts_list_is_sorted_by_path_with_the_shipped_disorder() {
        let e = |index, scene: &str| BtsEntry {
            index,
            scene: scene.into(),
        };
        let entries = [
            e(6, "living_room"),
            e(4, "kitchen"),
            e(1, "office_kitchen"),
            e(2, "office"),
        ];
        assert_eq!(
            bts_list_lines(&entries, RgbFormat::Jpg),
            [
                "kitchen/rgb_00003.jpg kitchen/sync_depth_00003.png 518.8579",
                "living_room/rgb_00005.jpg living_room/sync_depth_00005.png 518.8579",
                "office/rgb_00001.jpg office/sync_depth_00001.png 518.8579",
                "office_kitchen/rgb_00000.jpg office_kitchen/sync_depth_00000.png 518.8579",
            ]
        );
        // bathroom 669 follows 696 as in BTS's file, when both are there and in one scene.
        let names = |entries: &[BtsEntry]| -> Vec<String> {
            bts_list_lines(entries, RgbFormat::Png)
                .iter()
                .map(|l| l.split(' ').next().unwrap().to_string())
                .collect()
        };
        let three = [e(670, "bathroom"), e(697, "bathroom"), e(698, "bathroom")];
        assert_eq!(
            names(&three),
            [
                "bathroom/rgb_00696.png",
                "bathroom/rgb_00669.png",
                "bathroom/rgb_00697.png"
            ]
        );
        let other_scene = [e(670, "bathroom"), e(697, "kitchen")];
        assert_eq!(
            names(&other_scene),
            ["bathroom/rgb_00669.png", "kitchen/rgb_00696.png"]
        );
    }

    #[test]
    fn stamps_from_before_layouts_read_as_flat() {
        let old: ExtractStamp =
            serde_json::from_str(r#"{"frames": 3, "depths": "filled", "numbering": "bts"}"#).unwrap();
        assert_eq!((old.layout, old.rgb), (Layout::Flat, RgbFormat::Png));
        assert_eq!(old.flags(), "--layout flat --depths filled --numbering bts");
    }
}
