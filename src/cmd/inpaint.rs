//! `p3d-tools inpaint`: dense depth from raw Kinect depth, exactly as the NYU
//! toolbox's `fill_depth_colorization.m` computes it.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::batch::{self, BatchFlags, Done, ListItem};
use p3d_tools::io::{read_depth, read_rgb, write_depth, DepthFormat, DepthScale};
use p3d_tools::prep::inpaint::{ten_metre_pixels, FillOptions, FillSolver};
use p3d_tools::prep::kitti::completed_path;
use p3d_tools::DepthMap;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

const AFTER_HELP: &str = "\
Examples:
  # One frame: 16-bit PNG in millimetres in, filled PNG (or .exr/.npy in metres) out:
  p3d-tools inpaint --rgb rgb_00000.jpg --depth raw_00000.png --out filled_00000.png
  # A BTS split file, paths relative to --root, outputs mirrored under --out-dir:
  p3d-tools inpaint --list nyudepthv2_train_files_with_gt.txt --root sync --out-dir filled --format png
  # Split the same list over 4 machines (Slurm array task 0..3):
  p3d-tools inpaint --list train.txt --root sync --out-dir filled --shard $SLURM_ARRAY_TASK_ID/4
  # KITTI annotated depth (1/256 m) -> P3Depth's completed maps, with BTS's Eigen train list:
  # RGB under the raw tree, depth under data_depth_annotated, each map written beside its
  # groundtruth folder as .../proj_depth/completed/image_02/<frame>.png:
  p3d-tools inpaint --list eigen_train_files_with_gt.txt --root kitti_raw \
      --depth-root data_depth_annotated --out-dir data_depth_annotated --out-layout completed \
      --depth-scale 256

Algorithm: the toolbox's (MATLAB rgb2gray weights; missing = 0 or exactly 10 m, and NaN;
normalised by the max known depth; 3x3 variance-adaptive affinities; known pixels
softly constrained with weight --alpha; solved exactly). Known pixels keep the
solver's value, as the toolbox does, unless --paste-known. The toolbox's 10 m rule was
made for NYU (its clamp value); on KITTI 2560/256 = 10 m is a real measurement: the
count of such pixels it dropped is said on stderr, and --keep-10m keeps them.
Batch mode skips outputs that exist (rerun to resume), writes every file
atomically, continues past bad frames and exits 1 if any failed.";

/// Fill holes in raw depth maps (NYU toolbox colorization, exact and fast).
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct InpaintArgs {
    /// The RGB image of one frame (PNG or JPEG), e.g. --rgb rgb_00000.jpg.
    #[arg(long, value_name = "IMG", requires_all = ["depth", "out"], conflicts_with = "list")]
    rgb: Option<PathBuf>,
    /// The raw depth of one frame (16-bit PNG, or .npy/.exr/.pfm in metres), e.g. --depth raw.png.
    #[arg(long, value_name = "RAW")]
    depth: Option<PathBuf>,
    /// Output file for one frame; the extension picks the format (.png uint16 at
    /// --depth-scale, .exr/.npy float32 metres), e.g. --out filled.png.
    #[arg(long, value_name = "OUT")]
    out: Option<PathBuf>,
    /// Batch: a BTS split file (`rgb depth focal`) or a manifest CSV with rgb,depth columns.
    #[arg(long, value_name = "FILE", requires_all = ["root", "out_dir"])]
    list: Option<PathBuf>,
    /// Batch: the folder the list's paths are relative to, e.g. --root nyu/sync.
    #[arg(long, value_name = "DIR")]
    root: Option<PathBuf>,
    /// Batch: the folder the list's depth paths are relative to, when not --root (KITTI:
    /// RGB under the raw tree, depth under data_depth_annotated), e.g. --depth-root
    /// data_depth_annotated.
    #[arg(long, value_name = "DIR", requires = "list")]
    depth_root: Option<PathBuf>,
    /// Batch: where the filled maps go, mirroring the depth paths, e.g. --out-dir filled.
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// Batch: mirror (each depth path under --out-dir, extension from --format) or completed
    /// (the same path with its `groundtruth` folder replaced by `completed`, where P3Depth's
    /// KITTI loader reads the dense maps), e.g. --out-layout completed.
    #[arg(long, value_enum, default_value = "mirror", requires = "list")]
    out_layout: OutLayout,
    /// Batch output format.
    #[arg(long, value_enum, default_value = "png")]
    format: DepthFormat,
    /// PNG values per metre, for raw input and PNG output (NYU: 1000).
    #[arg(long, default_value_t = 1000.0, value_name = "S")]
    depth_scale: f32,
    /// Weight of the measured depth at known pixels (the toolbox's alpha).
    #[arg(long, default_value_t = 1.0, value_name = "A")]
    alpha: f64,
    /// Copy measured depths back into known pixels (a deviation from the toolbox).
    #[arg(long)]
    paste_known: bool,
    /// Keep depths of exactly 10 m as measurements (a deviation from the toolbox, which
    /// treats them as missing; they are real on KITTI).
    #[arg(long = "keep-10m")]
    keep_ten_metres: bool,
    #[command(flatten)]
    batch: BatchFlags,
}

/// Where a batch writes each filled map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum OutLayout {
    /// The depth path under --out-dir, with --format's extension.
    Mirror,
    /// The depth path with `groundtruth` replaced by `completed` (P3Depth's KITTI layout).
    Completed,
}

/// One solver (ordering and symbolic analysis) per image size, shared by all
/// workers: the sparsity pattern depends only on the size.
#[derive(Default)]
struct Solvers(Mutex<HashMap<(usize, usize), Arc<FillSolver>>>);

impl Solvers {
    fn get(&self, width: usize, height: usize) -> Result<Arc<FillSolver>, String> {
        let mut map = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = map.get(&(width, height)) {
            return Ok(s.clone());
        }
        let s = Arc::new(FillSolver::new(width, height).map_err(|e| e.to_string())?);
        map.insert((width, height), s.clone());
        Ok(s)
    }
}

pub fn run(args: InpaintArgs) -> Result<Outcome> {
    let opts = FillOptions {
        alpha: args.alpha,
        paste_known: args.paste_known,
        keep_ten_metres: args.keep_ten_metres,
    };
    // Pixels at exactly 10 m that the toolbox's rule dropped, and the frames they were in.
    let dropped = (AtomicUsize::new(0), AtomicUsize::new(0));
    let scale = DepthScale::png(args.depth_scale);
    let solvers = Solvers::default();
    if let (Some(rgb), Some(depth), Some(out)) = (&args.rgb, &args.depth, &args.out) {
        DepthFormat::from_path(out)?;
        batch::check_outputs([
            (Some(rgb.as_path()), out.as_path()),
            (Some(depth.as_path()), out.as_path()),
        ])?;
        fill_one(&solvers, rgb, depth, out, scale, &opts, true, &dropped).map_err(anyhow::Error::msg)?;
        report_dropped(&dropped, &opts);
        return Ok(Outcome::Success);
    }
    let (Some(list), Some(root), Some(out_dir)) = (&args.list, &args.root, &args.out_dir) else {
        bail!("give --rgb, --depth and --out for one frame, or --list, --root and --out-dir for a batch");
    };
    let mut items = batch::read_list(list).with_context(|| format!("reading {}", list.display()))?;
    items = args.batch.prepare(items);
    // Frames in parallel, each fill on one thread: no synchronisation inside a
    // fill, and one set of work buffers per worker.
    let parallel_fill = items.len() == 1;
    let depth_root = args.depth_root.as_ref().unwrap_or(root);
    let out_path = |item: &ListItem| {
        let d = item.depth.as_ref()?;
        let rel = match args.out_layout {
            OutLayout::Mirror => d.clone(),
            OutLayout::Completed => completed_path(d)?,
        };
        Some(out_dir.join(rel).with_extension(args.format.extension()))
    };
    let outs: Vec<_> = items
        .iter()
        .filter_map(|i| Some((depth_root.join(i.depth.as_ref()?), out_path(i)?)))
        .collect();
    batch::check_outputs(outs.iter().map(|(i, o)| (Some(i.as_path()), o.as_path())))?;
    let report = batch::run(
        &items,
        |i| i.id.clone(),
        "inpaint",
        args.batch.quiet,
        |item| {
            let Some(depth) = &item.depth else {
                return Err("the list gives no depth for this frame".into());
            };
            let Some(out) = out_path(item) else {
                return Err(format!(
                    "--out-layout completed: the depth path {depth} has no `groundtruth` folder to replace"
                ));
            };
            if out.exists() && !args.batch.overwrite {
                return Ok(Done::Skipped);
            }
            fill_one(
                &solvers,
                &root.join(&item.rgb),
                &depth_root.join(depth),
                &out,
                scale,
                &opts,
                parallel_fill,
                &dropped,
            )?;
            Ok(Done::Written)
        },
    );
    report.print("inpaint");
    report_dropped(&dropped, &opts);
    Ok(if report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}

/// The toolbox's 10 m rule on stderr: how many measurements it dropped.
fn report_dropped(dropped: &(AtomicUsize, AtomicUsize), opts: &FillOptions) {
    let (pixels, frames) = (
        dropped.0.load(Ordering::Relaxed),
        dropped.1.load(Ordering::Relaxed),
    );
    if pixels == 0 {
        return;
    }
    if opts.keep_ten_metres {
        eprintln!("inpaint: kept {pixels} pixel(s) at exactly 10 m in {frames} frame(s) as measurements (--keep-10m)");
    } else {
        eprintln!(
            "inpaint: the toolbox's rule treated {pixels} pixel(s) at exactly 10 m in {frames} frame(s) as \
             missing (NYU's clamp value; a real depth on KITTI, 2560/256); --keep-10m keeps them"
        );
    }
}

/// Decode both inputs once, fill, write atomically. Errors name the file.
#[allow(clippy::too_many_arguments)]
fn fill_one(
    solvers: &Solvers,
    rgb_path: &Path,
    depth_path: &Path,
    out: &Path,
    scale: DepthScale,
    opts: &FillOptions,
    parallel: bool,
    dropped: &(AtomicUsize, AtomicUsize),
) -> Result<(), String> {
    let rgb = read_rgb(rgb_path).map_err(|e| e.to_string())?;
    let raw = read_depth(depth_path, scale).map_err(|e| e.to_string())?;
    let tens = ten_metre_pixels(raw.data());
    if tens > 0 {
        dropped.0.fetch_add(tens, Ordering::Relaxed);
        dropped.1.fetch_add(1, Ordering::Relaxed);
    }
    let (w, h) = (raw.width(), raw.height());
    if (rgb.width() as usize, rgb.height() as usize) != (w, h) {
        return Err(format!(
            "{}: RGB is {}x{} but the depth {} is {h}x{w}",
            rgb_path.display(),
            rgb.height(),
            rgb.width(),
            depth_path.display()
        ));
    }
    let solver = solvers.get(w, h)?;
    let filled = if parallel {
        solver.fill(rgb.as_raw(), raw.data(), opts)
    } else {
        solver.fill_sequential(rgb.as_raw(), raw.data(), opts)
    };
    let filled = filled.map_err(|e| format!("{}: {e}", depth_path.display()))?;
    let map =
        DepthMap::new(w, h, filled.into_iter().map(|v| v as f32).collect()).map_err(|e| e.to_string())?;
    write_depth(out, &map, scale).map_err(|e| e.to_string())
}
