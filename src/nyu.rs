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
//! [`extract`] writes `rgb_%05d.png` (8-bit RGB) and `sync_depth_%05d.png`
//! (16-bit, millimetres, 0 = no measurement) for a list of frames, in parallel,
//! each file atomically, skipping files that already exist.
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::io::{write_atomically, write_depth, DepthScale};
use hdf5::types::{FloatSize, IntSize, TypeDescriptor};
use rayon::iter::{ParallelBridge, ParallelIterator};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Frames in the official labeled set.
pub const OFFICIAL_FRAMES: usize = 1449;
/// The focal length (pixels) that BTS-style split files put in their third column.
pub const FOCAL: &str = "518.8579";
/// Depth PNGs store millimetres.
pub const DEPTH_PNG_SCALE: f32 = 1000.0;

const TEST_1BASED: &str = include_str!("../fixtures/splits/nyu_labeled_test_1based.txt");
const TRAIN_1BASED: &str = include_str!("../fixtures/splits/nyu_labeled_train_1based.txt");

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

    /// The BTS-style list written for this split: `nyu_labeled_test.txt`.
    pub fn list_name(self) -> String {
        format!("nyu_labeled_{}.txt", self.name())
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

impl LabeledSet {
    /// Opens the file and checks `images` (N x 3 x W x H uint8 in HDF5 order).
    /// The depth datasets are checked by [`LabeledSet::check_depth`] and on first use.
    pub fn open(path: &Path) -> Result<Self> {
        let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
        if meta.is_dir() {
            return Err(Error::format(path, "is a directory, not a .mat file"));
        }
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

/// One frame as read, waiting to be encoded: `None` where the file exists already.
struct Job {
    index: usize,
    rgb: Option<Result<Rgb>>,
    depth: Option<Result<DepthMap>>,
}

/// Writes `rgb_*.png` and `sync_depth_*.png` into `out` for each 1-based frame in
/// `frames`. A file that exists already is kept (reruns resume); every file is
/// written atomically, so an interrupted run leaves no partial file.
///
/// One thread reads the frames in order (the HDF5 library serializes its calls)
/// and the rayon pool encodes and writes them. `on_frame` is called once per
/// frame when it is done. Results come back in the order of `frames`.
pub fn extract(
    set: &LabeledSet,
    out: &Path,
    frames: &[usize],
    kind: DepthKind,
    numbering: Numbering,
    on_frame: &(dyn Fn() + Sync),
) -> Result<Vec<FrameResult>> {
    let depth_ds = set.depth_dataset(kind)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let paths = |index: usize| {
        (
            out.join(numbering.rgb_name(index)),
            out.join(numbering.depth_name(index)),
        )
    };
    let in_flight = 2 * rayon::current_num_threads() + 2;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Job>(in_flight);
    let mut results: Vec<FrameResult> = std::thread::scope(|s| {
        let depth_ds = &depth_ds;
        let reader = s.spawn(move || {
            let mut done = Vec::new();
            for &index in frames {
                let k = match set.check_index(index) {
                    Ok(k) => k,
                    Err(e) => {
                        done.push(FrameResult {
                            index,
                            status: FrameStatus::Failed(e.to_string()),
                        });
                        on_frame();
                        continue;
                    }
                };
                let (rgb_path, depth_path) = paths(index);
                let need_rgb = !rgb_path.exists();
                let need_depth = !depth_path.exists();
                if !need_rgb && !need_depth {
                    done.push(FrameResult {
                        index,
                        status: FrameStatus::Skipped,
                    });
                    on_frame();
                    continue;
                }
                let job = Job {
                    index,
                    rgb: need_rgb.then(|| set.read_rgb(index)),
                    depth: need_depth.then(|| set.read_mm(depth_ds, kind, k)),
                };
                if tx.send(job).is_err() {
                    break;
                }
            }
            done
        });
        let mut written: Vec<FrameResult> = rx
            .into_iter()
            .par_bridge()
            .map(|job| {
                let (rgb_path, depth_path) = paths(job.index);
                let mut errors = Vec::new();
                if let Some(rgb) = job.rgb {
                    if let Err(e) = rgb.and_then(|rgb| write_rgb_png(&rgb_path, &rgb)) {
                        errors.push(e.to_string());
                    }
                }
                if let Some(depth) = job.depth {
                    let written = depth.and_then(|mm| write_depth(&depth_path, &mm, DepthScale::png(1.0)));
                    if let Err(e) = written {
                        errors.push(e.to_string());
                    }
                }
                on_frame();
                FrameResult {
                    index: job.index,
                    status: if errors.is_empty() {
                        FrameStatus::Written
                    } else {
                        errors.dedup();
                        FrameStatus::Failed(errors.join("; "))
                    },
                }
            })
            .collect();
        let done = reader.join().expect("the frame reader does not panic");
        written.extend(done);
        written
    });
    let order: std::collections::HashMap<usize, usize> =
        frames.iter().enumerate().map(|(i, &f)| (f, i)).collect();
    results.sort_by_key(|r| order[&r.index]);
    Ok(results)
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

/// Writes a BTS-style split file (`rgb_%05d.png sync_depth_%05d.png 518.8579`
/// per frame) atomically.
pub fn write_list(path: &Path, frames: &[usize], numbering: Numbering) -> Result<()> {
    write_atomically(path, |file| {
        for &index in frames {
            writeln!(file, "{}", numbering.list_line(index))?;
        }
        Ok(())
    })
}

/// What a previous run into the same folder extracted (`nyu_extract.json`), so
/// that a rerun with other options does not silently mix depth kinds or numberings.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ExtractStamp {
    pub frames: usize,
    pub depths: DepthKind,
    pub numbering: Numbering,
}

impl ExtractStamp {
    pub const FILE: &'static str = "nyu_extract.json";

    /// Refuses when `out` holds a stamp that disagrees with `self`; writes it otherwise.
    pub fn check_or_write(&self, out: &Path) -> Result<()> {
        let path = out.join(Self::FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                let old: ExtractStamp = serde_json::from_str(&text)
                    .map_err(|e| Error::format(&path, format!("not an extraction stamp: {e}")))?;
                if old != *self {
                    return Err(Error::Invalid(format!(
                        "{} was extracted with {} frames, --depths {}, --numbering {} and this run asks \
                         for {} frames, --depths {}, --numbering {}: its existing files would be kept and \
                         mixed with new ones; use another --out or delete {}",
                        out.display(),
                        old.frames,
                        old.depths.name(),
                        old.numbering.name(),
                        self.frames,
                        self.depths.name(),
                        self.numbering.name(),
                        out.display()
                    )));
                }
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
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
}
