//! `p3d-tools inpaint`: dense depth from raw Kinect depth, exactly as the NYU
//! toolbox's `fill_depth_colorization.m` computes it.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::batch::{self, BatchFlags, Done, ListItem};
use p3d_tools::io::{DepthFormat, DepthScale};
use p3d_tools::prep::inpaint::{FileFiller, FillOptions};
use p3d_tools::prep::kitti::completed_path;
use std::path::PathBuf;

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

pub fn run(args: InpaintArgs) -> Result<Outcome> {
    let filler = FileFiller::new(FillOptions {
        alpha: args.alpha,
        paste_known: args.paste_known,
        keep_ten_metres: args.keep_ten_metres,
    });
    let scale = DepthScale::png(args.depth_scale);
    if let (Some(rgb), Some(depth), Some(out)) = (&args.rgb, &args.depth, &args.out) {
        DepthFormat::from_path(out)?;
        batch::check_outputs([
            (Some(rgb.as_path()), out.as_path()),
            (Some(depth.as_path()), out.as_path()),
        ])?;
        filler
            .fill(rgb, depth, out, scale, true)
            .map_err(anyhow::Error::msg)?;
        note_ten_metres(&filler);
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
            filler.fill(
                &root.join(&item.rgb),
                &depth_root.join(depth),
                &out,
                scale,
                parallel_fill,
            )?;
            Ok(Done::Written)
        },
    );
    report.print("inpaint");
    note_ten_metres(&filler);
    Ok(if report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}

/// The toolbox's 10 m rule on stderr: how many measurements it dropped.
fn note_ten_metres(filler: &FileFiller) {
    if let Some(note) = filler.ten_metre_note("inpaint") {
        eprintln!("{note}");
    }
}
