//! Zero-shot dataset adapters: ScanNet, SUN-RGBD, DIODE, ETH3D, iBims-1, NYU
//! (BTS layout) and KITTI (Eigen split) from their native layouts and encodings to
//! one normalized layout that `eval` and `infer` read directly:
//!
//! ```text
//! OUT/rgb/<id>.png        8-bit RGB at the output size
//! OUT/depth/<id>.png      uint16, value = metres * depth_scale, 0 = invalid
//! OUT/manifest.csv        id,rgb,depth,fx,fy,cx,cy,depth_scale,max_depth,source
//! OUT/list.txt            BTS-style `rgb/<id>.png depth/<id>.png <fx>`
//! ```
//!
//! Ids are `scene/frame` (the first path component is the scene, for eval's
//! per-scene summary). Rules shared by every source:
//!
//! - **Resizing.** Depth is resized by nearest neighbour with the centre-aligned
//!   rule of [`crate::depth::resize::resize_depth`], so a valid depth is never blended
//!   with an invalid one (or across an edge); RGB by area averaging
//!   ([`RgbFilter::Area`]); intrinsics by [`Intrinsics::scaled`] with the
//!   per-axis size ratio. Every source goes to `--size` (default 640x480)
//!   except KITTI, which keeps its own size unless `--size` is given.
//! - **Intrinsics.** Principal points are in the 0-based pixel-centre
//!   convention (the centre of the top-left pixel is (0, 0)); a dataset whose
//!   files use another convention is converted (SUN-RGBD, iBims-1: MATLAB
//!   1-based, -1; ETH3D/COLMAP: pixel-corner origin, -0.5). Intrinsics that a dataset
//!   gives for a reference size (DIODE 1024x768, NYU 640x480, an ETH3D camera's
//!   WIDTH x HEIGHT) are first scaled to the image's actual size.
//! - **Depth files.** uint16 millimetres (`depth_scale` 1000) for every
//!   source except KITTI, which is written at its native 1/256 m
//!   (`depth_scale` 256): LiDAR depth reaches past 65.535 m, the largest
//!   millimetre value a uint16 holds, and `eval --dataset kitti` reads PNGs
//!   as 1/256 m. `max_depth` is 10 m indoors, 80 m for KITTI.
//! - **Batches.** Items run in parallel ([`crate::batch::run`]); an item whose
//!   two outputs exist is skipped unless `overwrite`; a bad item is a failure
//!   in the summary, the rest goes on. `manifest.csv` and `list.txt` are then
//!   rewritten atomically from *every* discovered item (all shards) whose
//!   outputs exist, so a rerun after a partial failure, or after the last
//!   shard, completes them.
//! - **Layouts.** A root in which the adapter finds nothing of its layout is a
//!   fatal error naming the root and the layout expected.
pub mod diode;
pub mod eth3d;
pub mod ibims;
pub mod kitti;
pub mod manifest;
pub mod nyu;
pub mod scannet;
pub mod sunrgbd;

pub use manifest::{read_manifest, ManifestRow};

use crate::batch::{self, BatchReport, Done, Shard};
use crate::depth::resize::{resize_depth, resize_rgb, Intrinsics, RgbFilter};
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::io::{write_atomically, write_depth, write_rgb, DepthFormat, DepthScale};
use image::RgbImage;
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The datasets `adapt` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Source {
    Scannet,
    Sunrgbd,
    Diode,
    Eth3d,
    Ibims,
    Nyu,
    Kitti,
}

impl Source {
    pub fn name(self) -> &'static str {
        match self {
            Source::Scannet => "scannet",
            Source::Sunrgbd => "sunrgbd",
            Source::Diode => "diode",
            Source::Eth3d => "eth3d",
            Source::Ibims => "ibims",
            Source::Nyu => "nyu",
            Source::Kitti => "kitti",
        }
    }

    /// The `max_depth` column: the evaluation cap of the dataset.
    pub fn max_depth(self) -> f64 {
        match self {
            Source::Kitti => 80.0,
            _ => 10.0,
        }
    }

    /// PNG values per metre in the written depth files.
    pub fn depth_scale(self) -> f32 {
        match self {
            Source::Kitti => 256.0,
            _ => 1000.0,
        }
    }

    /// The output size when `--size` is not given (`None`: keep the native size).
    pub fn default_size(self) -> Option<(usize, usize)> {
        match self {
            Source::Kitti => None,
            _ => Some((640, 480)),
        }
    }
}

/// Where the data is and the per-source switches.
#[derive(Clone, Debug, Default)]
pub struct Options {
    pub root: PathBuf,
    /// NYU/KITTI: a BTS split file; the others: ids (or scene prefixes) to keep.
    pub list: Option<PathBuf>,
    /// KITTI: where `proj_depth/groundtruth` paths of the list resolve (default: root).
    pub depth_root: Option<PathBuf>,
    /// SUN-RGBD: force the depth PNG encoding instead of detecting it.
    pub sunrgbd_encoding: Option<sunrgbd::Encoding>,
    /// DIODE: which scans: indoor (ZoeDepth's diode_indoor), outdoor, or all
    /// (Marigold's data_diode_all).
    pub diode_scenes: diode::Scenes,
    /// DIODE: apply its validity mask to the depth, or keep the depth as it
    /// is and write the mask beside it.
    pub diode_mask: diode::MaskRule,
    /// iBims-1: write invalid and transparent pixels as 0, or keep their
    /// depth and write the mask beside it.
    pub ibims_mask: ibims::MaskRule,
    /// Native-size intrinsics replacing the dataset's.
    pub intrinsics: Option<Intrinsics>,
}

/// One frame to convert, as discovery found it.
#[derive(Clone, Debug, Default)]
pub struct Item {
    pub id: String,
    pub rgb: PathBuf,
    pub depth: PathBuf,
    /// DIODE: the validity mask.
    pub mask: Option<PathBuf>,
    /// Intrinsics of the aligned frame, given at `k_size` (or at the actual
    /// size when `k_size` is `None`).
    pub k: Option<Intrinsics>,
    pub k_size: Option<(usize, usize)>,
    /// Where `k` is unknown: fx = fy = focal, cx, cy = W/2, H/2.
    pub focal: Option<f64>,
    /// ScanNet: the colour camera (the colour is warped into the depth camera `k`).
    pub k_color: Option<Intrinsics>,
    /// SUN-RGBD: how the depth PNG is encoded.
    pub encoding: Option<sunrgbd::Encoding>,
}

/// What discovery found.
#[derive(Debug, Default)]
pub struct Discovery {
    pub items: Vec<Item>,
    /// Whole scenes that could not be read (bad calibration): reported as failures.
    pub failed: Vec<(String, String)>,
    /// Frames without ground truth (KITTI `None`): reported, not failures.
    pub no_ground_truth: Vec<String>,
    /// Remarks for the summary (approximations, what was left out).
    pub notes: Vec<String>,
}

/// One aligned frame at its native size: RGB and depth (metres, 0 = invalid)
/// of the same camera and size.
pub struct Frame {
    pub rgb: RgbImage,
    pub depth: DepthMap,
    /// A validity mask kept apart from the depth (1 valid, 0 not), written as
    /// `mask/<id>.png`.
    pub mask: Option<DepthMap>,
}

/// Output settings of one run.
#[derive(Clone, Debug)]
pub struct RunConfig {
    pub out: PathBuf,
    /// `None`: the source's default ([`Source::default_size`]).
    pub size: Option<(usize, usize)>,
    /// The depth files' format: 16-bit PNG (`Source::depth_scale` values per
    /// metre) or float32 `.npy` metres.
    pub depth_format: DepthFormat,
    pub shard: Option<Shard>,
    pub overwrite: bool,
    pub quiet: bool,
}

/// The result of a run.
#[derive(Debug, Default)]
pub struct Summary {
    pub report: BatchReport,
    pub no_ground_truth: Vec<String>,
    pub notes: Vec<String>,
    /// Rows in the rewritten manifest.
    pub manifest_rows: usize,
}

/// Finds the items of `source` under `opts.root`; a missing or empty layout is an error.
pub fn discover(source: Source, opts: &Options) -> Result<Discovery> {
    if !opts.root.is_dir() {
        return Err(Error::format(
            &opts.root,
            format!("not a directory (expected the {} root)", source.name()),
        ));
    }
    let mut d = match source {
        Source::Scannet => scannet::discover(opts)?,
        Source::Sunrgbd => sunrgbd::discover(opts)?,
        Source::Diode => diode::discover(opts)?,
        Source::Eth3d => eth3d::discover(opts)?,
        Source::Ibims => ibims::discover(opts)?,
        Source::Nyu => nyu::discover(opts)?,
        Source::Kitti => kitti::discover(opts)?,
    };
    let mut seen = std::collections::HashSet::new();
    for item in &d.items {
        if item.id.chars().any(char::is_whitespace) {
            return Err(Error::format(
                &item.rgb,
                format!(
                    "the id {:?} contains whitespace, which list.txt cannot hold",
                    item.id
                ),
            ));
        }
        if !seen.insert(item.id.as_str()) {
            return Err(Error::format(
                &opts.root,
                format!(
                    "two frames map to the id {:?}; point --root at one split or scene set",
                    item.id
                ),
            ));
        }
    }
    if matches!(
        source,
        Source::Scannet | Source::Sunrgbd | Source::Diode | Source::Eth3d | Source::Ibims
    ) {
        if let Some(list) = &opts.list {
            d.items = filter_by_ids(d.items, list)?;
        }
    }
    if d.items.is_empty() && d.failed.is_empty() {
        return Err(Error::format(
            &opts.root,
            format!("no {} frames selected", source.name()),
        ));
    }
    Ok(d)
}

/// Keeps the items whose id equals a line of `list` or starts with `line/`.
fn filter_by_ids(items: Vec<Item>, list: &Path) -> Result<Vec<Item>> {
    let text = std::fs::read_to_string(list).map_err(|e| Error::io(list, e))?;
    let wanted: Vec<String> = text
        .lines()
        .map(|l| l.trim().trim_matches('/').to_string())
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect();
    if wanted.is_empty() {
        return Err(Error::format(list, "no ids in this list"));
    }
    let keep = |id: &str| {
        wanted
            .iter()
            .any(|w| id == w || (id.starts_with(w.as_str()) && id.as_bytes().get(w.len()) == Some(&b'/')))
    };
    Ok(items.into_iter().filter(|i| keep(&i.id)).collect())
}

fn dims(path: &Path) -> std::result::Result<(usize, usize), String> {
    image::image_dimensions(path)
        .map(|(w, h)| (w as usize, h as usize))
        .map_err(|e| format!("{}: not a readable image: {e}", path.display()))
}

/// Size of the aligned native frame, from file headers only.
fn native_size(source: Source, item: &Item) -> std::result::Result<(usize, usize), String> {
    match source {
        // The colour is warped into the depth camera.
        Source::Scannet => dims(&item.depth),
        // RGB, depth and size are inside the .mat.
        Source::Ibims => ibims::native_size(item),
        _ => dims(&item.rgb),
    }
}

/// Intrinsics of the native frame of size `w` x `h`.
fn native_k(opts: &Options, item: &Item, w: usize, h: usize) -> std::result::Result<Intrinsics, String> {
    if let Some(k) = opts.intrinsics {
        return Ok(k);
    }
    match (item.k, item.focal) {
        (Some(k), _) => Ok(match item.k_size {
            Some((kw, kh)) if (kw, kh) != (w, h) => k.scaled(w as f64 / kw as f64, h as f64 / kh as f64),
            _ => k,
        }),
        (None, Some(f)) => Ok(Intrinsics {
            fx: f,
            fy: f,
            cx: w as f64 / 2.0,
            cy: h as f64 / 2.0,
        }),
        (None, None) => Err(format!("{}: no intrinsics for this frame", item.id)),
    }
}

fn load(source: Source, opts: &Options, item: &Item) -> std::result::Result<Frame, String> {
    let frame = match source {
        Source::Scannet => scannet::load(opts, item)?,
        Source::Sunrgbd => sunrgbd::load(opts, item)?,
        Source::Diode => diode::load(opts, item)?,
        Source::Eth3d => eth3d::load(opts, item)?,
        Source::Ibims => ibims::load(opts, item)?,
        Source::Nyu => nyu::load(opts, item)?,
        Source::Kitti => kitti::load(opts, item)?,
    };
    let (w, h) = (frame.rgb.width() as usize, frame.rgb.height() as usize);
    if (w, h) != (frame.depth.width(), frame.depth.height()) {
        return Err(format!(
            "{} is {w}x{h} but its depth {} is {}x{}",
            item.rgb.display(),
            item.depth.display(),
            frame.depth.width(),
            frame.depth.height()
        ));
    }
    Ok(frame)
}

/// A manifest row: the output intrinsics of one item.
#[derive(Clone, Copy, Debug)]
struct Row {
    k: Intrinsics,
}

pub fn rgb_rel(id: &str) -> String {
    format!("rgb/{id}.png")
}

pub fn depth_rel(id: &str, format: DepthFormat) -> String {
    format!("depth/{id}.{}", format.extension())
}

pub fn mask_rel(id: &str) -> String {
    format!("mask/{id}.png")
}

fn output_k(k: Intrinsics, native: (usize, usize), out: (usize, usize)) -> Intrinsics {
    if native == out {
        k
    } else {
        k.scaled(out.0 as f64 / native.0 as f64, out.1 as f64 / native.1 as f64)
    }
}

/// Converts one item; returns its output intrinsics.
fn convert(source: Source, opts: &Options, cfg: &RunConfig, item: &Item) -> std::result::Result<Row, String> {
    let frame = load(source, opts, item)?;
    let native = (frame.depth.width(), frame.depth.height());
    let k = native_k(opts, item, native.0, native.1)?;
    let size = cfg.size.or(source.default_size()).unwrap_or(native);
    let (rgb, depth, mask) = if size == native {
        (frame.rgb, frame.depth, frame.mask)
    } else {
        (
            resize_rgb(&frame.rgb, size.0, size.1, RgbFilter::Area),
            resize_depth(&frame.depth, size.0, size.1),
            frame.mask.map(|m| resize_depth(&m, size.0, size.1)),
        )
    };
    if let Some(mask) = &mask {
        write_mask(&cfg.out.join(mask_rel(&item.id)), mask).map_err(|e| e.to_string())?;
    }
    write_rgb(&cfg.out.join(rgb_rel(&item.id)), &rgb).map_err(|e| e.to_string())?;
    write_depth(
        &cfg.out.join(depth_rel(&item.id, cfg.depth_format)),
        &depth,
        DepthScale::png(source.depth_scale()),
    )
    .map_err(|e| e.to_string())?;
    Ok(Row {
        k: output_k(k, native, size),
    })
}

/// The output intrinsics of an item converted earlier, from file headers.
fn describe(
    source: Source,
    opts: &Options,
    cfg: &RunConfig,
    item: &Item,
) -> std::result::Result<Row, String> {
    let native = native_size(source, item)?;
    let k = native_k(opts, item, native.0, native.1)?;
    let size = cfg.size.or(source.default_size()).unwrap_or(native);
    Ok(Row {
        k: output_k(k, native, size),
    })
}

/// A mask as an 8-bit PNG: 255 where valid, 0 elsewhere.
fn write_mask(path: &Path, mask: &DepthMap) -> Result<()> {
    let bytes: Vec<u8> = mask
        .data()
        .iter()
        .map(|&v| if v > 0.0 { 255 } else { 0 })
        .collect();
    let img = image::GrayImage::from_raw(mask.width() as u32, mask.height() as u32, bytes)
        .expect("one byte per pixel");
    write_atomically(path, |f| {
        img.write_to(f, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
}

fn outputs_exist(opts: &Options, cfg: &RunConfig, id: &str) -> bool {
    let out = &cfg.out;
    let mask_kept = opts.diode_mask == diode::MaskRule::Ignore || opts.ibims_mask == ibims::MaskRule::Ignore;
    let mask_ok = !mask_kept || out.join(mask_rel(id)).is_file();
    out.join(rgb_rel(id)).is_file() && out.join(depth_rel(id, cfg.depth_format)).is_file() && mask_ok
}

/// Discovers, converts and writes the manifest and list.
pub fn run(source: Source, opts: &Options, cfg: &RunConfig) -> Result<Summary> {
    let discovery = discover(source, opts)?;
    let mut items: Vec<&Item> = discovery.items.iter().collect();
    if let Some(shard) = cfg.shard {
        items = shard.select(items);
    }
    let rows: Mutex<HashMap<String, Row>> = Mutex::default();
    let mut report = batch::run(
        &items,
        |i| i.id.clone(),
        &format!("adapt {}", source.name()),
        cfg.quiet,
        |item| {
            if !cfg.overwrite && outputs_exist(opts, cfg, &item.id) {
                return Ok(Done::Skipped);
            }
            let row = convert(source, opts, cfg, item)?;
            rows.lock()
                .unwrap_or_else(|e| e.into_inner())
                .insert(item.id.clone(), row);
            Ok(Done::Written)
        },
    );
    let mut failed = discovery.failed;
    failed.append(&mut report.failed);
    report.failed = failed;
    let rows = rows.into_inner().unwrap_or_else(|e| e.into_inner());
    let manifest_rows = write_manifest(source, opts, cfg, &discovery.items, &rows, &mut report)?;
    Ok(Summary {
        report,
        no_ground_truth: discovery.no_ground_truth,
        notes: discovery.notes,
        manifest_rows,
    })
}

fn write_manifest(
    source: Source,
    opts: &Options,
    cfg: &RunConfig,
    items: &[Item],
    written: &HashMap<String, Row>,
    report: &mut BatchReport,
) -> Result<usize> {
    let mut rows = Vec::new();
    for item in items {
        if !outputs_exist(opts, cfg, &item.id) {
            continue;
        }
        let row = match written.get(&item.id) {
            Some(r) => *r,
            None => match describe(source, opts, cfg, item) {
                Ok(r) => r,
                Err(e) => {
                    report
                        .failed
                        .push((item.id.clone(), format!("manifest row: {e}")));
                    continue;
                }
            },
        };
        rows.push((item.id.as_str(), row));
    }
    let scale = match cfg.depth_format {
        DepthFormat::Png => source.depth_scale(),
        _ => 1.0,
    };
    let csv_err = |e: csv::Error| std::io::Error::other(e.to_string());
    write_atomically(&cfg.out.join("manifest.csv"), |f| {
        let mut w = csv::Writer::from_writer(&mut *f);
        w.write_record([
            "id",
            "rgb",
            "depth",
            "fx",
            "fy",
            "cx",
            "cy",
            "depth_scale",
            "max_depth",
            "source",
        ])
        .map_err(csv_err)?;
        for (id, r) in &rows {
            w.write_record([
                id.to_string(),
                rgb_rel(id),
                depth_rel(id, cfg.depth_format),
                r.k.fx.to_string(),
                r.k.fy.to_string(),
                r.k.cx.to_string(),
                r.k.cy.to_string(),
                scale.to_string(),
                source.max_depth().to_string(),
                source.name().to_string(),
            ])
            .map_err(csv_err)?;
        }
        w.flush()
    })?;
    write_atomically(&cfg.out.join("list.txt"), |f| {
        for (id, r) in &rows {
            writeln!(
                f,
                "{} {} {}",
                rgb_rel(id),
                depth_rel(id, cfg.depth_format),
                r.k.fx
            )?;
        }
        Ok(())
    })?;
    Ok(rows.len())
}

/// Reads a K matrix from a whitespace-separated 3x3, 3x4 or 4x4 text file.
pub fn read_k_matrix(path: &Path) -> std::result::Result<Intrinsics, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split_whitespace()
                .map(str::parse::<f64>)
                .collect::<std::result::Result<Vec<_>, _>>()
        })
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| format!("{}: not a matrix of numbers: {e}", path.display()))?;
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    let n = match (rows.len(), flat.len()) {
        (r, _) if r >= 3 && rows.iter().all(|x| x.len() == rows[0].len()) && rows[0].len() >= 3 => {
            rows[0].len()
        }
        (1, 9) => 3,
        (1, 16) | (1, 12) => 4,
        _ => 0,
    };
    if n == 0 || flat.len() < 2 * n + 3 {
        return Err(format!(
            "{}: expected a 3x3 or 4x4 intrinsic matrix, got {} numbers in {} rows",
            path.display(),
            flat.len(),
            rows.len()
        ));
    }
    let k = Intrinsics {
        fx: flat[0],
        fy: flat[n + 1],
        cx: flat[2],
        cy: flat[n + 2],
    };
    if !(k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite()) {
        return Err(format!("{}: the focal lengths are not positive", path.display()));
    }
    Ok(k)
}

/// Sorted names of the entries of `dir` that are directories.
/// The scenes under `root`: `root` itself when `is_scene(root)` (named after its
/// folder), else every sub-folder for which `is_scene` holds, as (name, path).
pub(crate) fn scenes(root: &Path, is_scene: impl Fn(&Path) -> bool) -> Result<Vec<(String, PathBuf)>> {
    if is_scene(root) {
        return Ok(vec![(
            folder_name(root).unwrap_or_else(|| "scene".into()),
            root.to_path_buf(),
        )]);
    }
    Ok(subdirs(root)?
        .into_iter()
        .map(|s| (s.clone(), root.join(s)))
        .filter(|(_, p)| is_scene(p))
        .collect())
}

/// The name of the folder `path` denotes (resolving `.` and `..`).
pub(crate) fn folder_name(path: &Path) -> Option<String> {
    path.canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
}

pub(crate) fn subdirs(dir: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let e = e.map_err(|e| Error::io(dir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if e.path().is_dir() && !name.starts_with('.') {
            out.push(name);
        }
    }
    out.sort();
    Ok(out)
}

/// Sorted names of the files of `dir` whose extension is one of `exts` (any case).
pub(crate) fn files_with(dir: &Path, exts: &[&str]) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let e = e.map_err(|e| Error::io(dir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let ext = Path::new(&name)
            .extension()
            .and_then(|x| x.to_str())
            .map(|x| x.to_ascii_lowercase());
        if e.path().is_file() && !name.starts_with('.') && ext.is_some_and(|x| exts.contains(&x.as_str())) {
            out.push(name);
        }
    }
    out.sort_by_key(|a| natural_key(a));
    Ok(out)
}

/// Orders `2.jpg` before `10.jpg`: (non-digit prefix, number, rest).
fn natural_key(s: &str) -> (String, u64, String) {
    let start = s.find(|c: char| c.is_ascii_digit()).unwrap_or(s.len());
    let end = s[start..]
        .find(|c: char| !c.is_ascii_digit())
        .map_or(s.len(), |e| start + e);
    (
        s[..start].to_string(),
        s[start..end].parse().unwrap_or(0),
        s[end..].to_string(),
    )
}

pub(crate) fn stem(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Reads a 16-bit PNG's raw values (no scale).
pub(crate) fn read_u16_png(path: &Path) -> std::result::Result<DepthMap, String> {
    crate::io::read_depth(path, DepthScale::png(1.0)).map_err(|e| e.to_string())
}

pub(crate) fn read_rgb(path: &Path) -> std::result::Result<RgbImage, String> {
    crate::io::read_rgb(path).map_err(|e| e.to_string())
}

/// Metres from a PNG at `scale` values per metre.
pub(crate) fn read_png_depth(path: &Path, scale: f32) -> std::result::Result<DepthMap, String> {
    crate::io::read_depth(path, DepthScale::png(scale)).map_err(|e| e.to_string())
}
