//! Writing the labeled set's frames to disk: where each frame's two files go
//! (both layouts), the parallel extraction, the split lists, and the stamp that
//! keeps a rerun from mixing layouts.
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::io::jpeg::{encode_rgb_like_opencv, OPENCV_QUALITY};
use crate::io::{write_atomically, write_depth, DepthScale};
use crate::prep::nyu::bts::black_boundary;
use crate::prep::nyu::labeled::LabeledSet;
use crate::prep::nyu::split::{DepthKind, Layout, Numbering, Rgb, RgbFormat, Split};
use rayon::iter::{ParallelBridge, ParallelIterator};
use std::io::Write;
use std::path::{Path, PathBuf};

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
    /// by [`bts_depth_mm`](crate::prep::nyu::bts::bts_depth_mm).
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
    fn stamps_from_before_layouts_read_as_flat() {
        let old: ExtractStamp =
            serde_json::from_str(r#"{"frames": 3, "depths": "filled", "numbering": "bts"}"#).unwrap();
        assert_eq!((old.layout, old.rgb), (Layout::Flat, RgbFormat::Png));
        assert_eq!(old.flags(), "--layout flat --depths filled --numbering bts");
    }
}
