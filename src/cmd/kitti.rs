//! `p3d-tools kitti`: KITTI raw data, the Velodyne ground truth as monodepth2 makes it.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use p3d_tools::batch::{self, BatchFlags, Done};
use p3d_tools::io::{write_depth, DepthFormat, DepthScale};
use p3d_tools::prep::kitti::export::{write_gt_depths_npz, Camera, RawTree, SparseMap, VelodyneOptions};
use p3d_tools::prep::kitti::{read_split, RawFrame};
use p3d_tools::DepthMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

const VELODYNE_AFTER_HELP: &str = "\
Examples:
  # The eigen test split's ground truth exactly as monodepth2's export_gt_depth.py
  # makes it (camera 2, vel_depth=True), per frame as KITTI PNGs and as its gt_depths.npz:
  p3d-tools kitti velodyne --raw kitti_raw --split splits/eigen/test_files.txt \\
      --out kitti/eigen_gt --cam 2 --vel-depth --npz kitti/gt_depths.npz
  # ...then score as evaluate_depth.py --eval_split eigen --ext_disp_to_eval disps.npy --eval_mono:
  p3d-tools eval --dataset kitti --protocol monodepth2 --gt kitti/gt_depths.npz --pred disps.npy
  # BTS's split file works too; float32 maps, projective depth, the camera of each line's side
  # (what monodepth2's training-time loader uses):
  p3d-tools kitti velodyne --raw kitti_raw --split eigen_test_files_with_gt.txt \\
      --out kitti/velo_npy --format npy --cam side
  # 4 machines (Slurm array task 0..3; --npz needs the whole split in one run):
  p3d-tools kitti velodyne --raw kitti_raw --split test_files.txt --out gt --shard $SLURM_ARRAY_TASK_ID/4

What it computes (monodepth2 kitti_utils.generate_depth_map, quirks kept):
  calibration: <raw>/<date>/calib_cam_to_cam.txt and calib_velo_to_cam.txt, `key: value`
    lines (a line without `:` is an error); M = P_rect_0C . R_rect_00 . [R|T] in float64;
    the image size is always S_rect_02 and the rotation always R_rect_00, for either camera
  scan: <raw>/<date>/<drive>/velodyne_points/data/<frame:010>.bin, float32 x y z r (a
    length that is not a multiple of 16 bytes is an error); points with x >= 0 are kept
  pixel: col = round(u) - 1, row = round(v) - 1 with numpy's round (ties to even), inside
    the image; depth = projective depth, or the Velodyne x with --vel-depth
  several points on a pixel: the last one written, then for each group of points sharing
    monodepth2's linear index row*(W-1)+col-1 (W-1, not W: the end of a row and the start of
    the next share it) the first point's pixel gets the group's minimum; negatives become 0
Outputs: <out>/<date>/<drive>/<frame:010>.<format>: png = uint16 round(depth*256) (ties
to even) from the float64 map, 0 = no point (KITTI's encoding); npy/exr = float32 metres
(the float64 map rounded once). --npz: key `data`, a float32 (N, H, W) array when all
maps have one size, else a 1-D object array of (H, W) float32 maps (numpy's pickle):
np.load(path, allow_pickle=True)['data'] as export_gt_depth.py writes it.

Split files: monodepth2's `<date>/<drive> <frame> l|r` or BTS's `<date>/<drive>/image_02/data/
<frame>.png <depth|None> <focal>` (image_03 = r); lines whose depth is None have a scan too.
Batch: frames in parallel, existing outputs skipped (--overwrite recomputes; with --npz
every frame is computed, files that exist are kept), each file written atomically; a
missing drive, a truncated scan or a malformed calibration fails that frame, naming the
file, and the run goes on (exit 1; the --npz is then not written).";

/// KITTI raw data tools.
#[derive(Args, Debug)]
pub struct KittiArgs {
    #[command(subcommand)]
    command: KittiCommand,
}

#[derive(Subcommand, Debug)]
enum KittiCommand {
    /// Depth maps from the raw Velodyne scans, exactly as monodepth2's generate_depth_map
    /// (and its export_gt_depth.py gt_depths.npz).
    Velodyne(VelodyneArgs),
}

/// Depth maps from the raw Velodyne scans of a split's frames.
#[derive(Args, Debug)]
#[command(after_help = VELODYNE_AFTER_HELP)]
pub struct VelodyneArgs {
    /// The KITTI raw tree: <date>/calib_*.txt and <date>/<drive>/velodyne_points/data/,
    /// e.g. --raw kitti_raw.
    #[arg(long, value_name = "DIR")]
    raw: PathBuf,
    /// The frames: a monodepth2 split (`<date>/<drive> <frame> l|r`) or a BTS split file,
    /// `-` for standard input, e.g. --split splits/eigen/test_files.txt.
    #[arg(long, value_name = "FILE")]
    split: PathBuf,
    /// Output folder: <out>/<date>/<drive>/<frame>.<format>, e.g. --out kitti/eigen_gt.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Per-frame file format: png (uint16, depth x 256), npy or exr (float32 metres), e.g. --format npy.
    #[arg(long, value_enum, default_value = "png", value_parser = parse_format)]
    format: DepthFormat,
    /// Also write every map, in split order, as export_gt_depth.py's gt_depths.npz (needs
    /// the whole split: not with --shard), e.g. --npz kitti/gt_depths.npz.
    #[arg(long, value_name = "FILE")]
    npz: Option<PathBuf>,
    /// The camera: 2 (default, as export_gt_depth.py for every line), 3, or side (each
    /// line's: l -> 2, r -> 3, as monodepth2's training-time loader), e.g. --cam side.
    #[arg(long, value_name = "2|3|side", default_value = "2", value_parser = parse_camera)]
    cam: Camera,
    /// Depth = the point's Velodyne x instead of its depth along the camera axis
    /// (generate_depth_map's vel_depth=True, which export_gt_depth.py passes).
    #[arg(long)]
    vel_depth: bool,
    #[command(flatten)]
    batch: BatchFlags,
}

fn parse_format(s: &str) -> std::result::Result<DepthFormat, String> {
    match s {
        "png" => Ok(DepthFormat::Png),
        "npy" => Ok(DepthFormat::Npy),
        "exr" => Ok(DepthFormat::Exr),
        _ => Err(format!("{s:?}: the format is png, npy or exr")),
    }
}

fn parse_camera(s: &str) -> std::result::Result<Camera, String> {
    match s {
        "2" => Ok(Camera::Fixed(2)),
        "3" => Ok(Camera::Fixed(3)),
        "side" => Ok(Camera::Side),
        _ => Err(format!("{s:?}: the camera is 2, 3 or side")),
    }
}

pub fn run(args: KittiArgs) -> Result<Outcome> {
    match args.command {
        KittiCommand::Velodyne(a) => run_velodyne(a),
    }
}

fn run_velodyne(a: VelodyneArgs) -> Result<Outcome> {
    if !a.raw.is_dir() {
        bail!("--raw {}: not a directory", a.raw.display());
    }
    if a.npz.is_some() && a.batch.shard.is_some() {
        bail!("--npz holds every frame of the split in order: run it without --shard (or merge the shards' maps in a run of its own)");
    }
    let opts = VelodyneOptions {
        camera: a.cam,
        vel_depth: a.vel_depth,
    };
    if a.npz.is_some() && opts != VelodyneOptions::EXPORT_GT_DEPTH {
        eprintln!(
            "note: export_gt_depth.py computes camera 2 with vel_depth=True; this --npz uses {}{} \
             (add --cam 2 --vel-depth for monodepth2's file)",
            match a.cam {
                Camera::Fixed(c) => format!("camera {c}"),
                Camera::Side => "each line's camera".into(),
            },
            if a.vel_depth {
                " with vel_depth"
            } else {
                " without --vel-depth"
            }
        );
    }
    let frames = read_split(&a.split).with_context(|| format!("reading --split {}", a.split.display()))?;
    if frames.is_empty() {
        bail!("--split {}: no frames", a.split.display());
    }
    let items: Vec<(usize, RawFrame)> = a.batch.prepare(frames.into_iter().enumerate().collect());
    batch::check_output_dir(&a.out)?;
    if let Some(npz) = &a.npz {
        batch::check_outputs([(Some(a.split.as_path()), npz.as_path())])?;
    }
    let out_path = |f: &RawFrame| a.out.join(format!("{}.{}", f.id(), a.format.extension()));
    let tree = RawTree::new(&a.raw);
    let n_all = items.iter().map(|(k, _)| k + 1).max().unwrap_or(0);
    let kept: Mutex<Vec<Option<SparseMap>>> = Mutex::new(vec![None; if a.npz.is_some() { n_all } else { 0 }]);
    let report = batch::run(
        &items,
        |(_, f)| f.id(),
        "kitti velodyne",
        a.batch.quiet,
        |(k, frame)| {
            let out = out_path(frame);
            let exists = out.exists() && !a.batch.overwrite;
            if exists && a.npz.is_none() {
                return Ok(Done::Skipped);
            }
            let depth = tree.depth(frame, &opts).map_err(|e| e.to_string())?;
            if a.npz.is_some() {
                kept.lock().unwrap_or_else(|e| e.into_inner())[*k] = Some(SparseMap::from_depth(&depth));
            }
            if exists {
                return Ok(Done::Skipped);
            }
            write_frame(&out, a.format, &depth)?;
            Ok(Done::Written)
        },
    );
    report.print("kitti velodyne");
    let failed = !report.failed.is_empty();
    if let Some(npz) = &a.npz {
        if failed {
            eprintln!(
                "kitti velodyne: --npz {} not written: {} frame(s) failed, and its maps are matched to the \
                 split by position",
                npz.display(),
                report.failed.len()
            );
        } else {
            let maps: Vec<SparseMap> = kept
                .into_inner()
                .unwrap_or_else(|e| e.into_inner())
                .into_iter()
                .map(|m| m.expect("every frame of the split was computed"))
                .collect();
            write_gt_depths_npz(npz, &maps).with_context(|| format!("writing --npz {}", npz.display()))?;
            eprintln!("kitti velodyne: wrote {} ({} maps)", npz.display(), maps.len());
        }
    }
    Ok(if failed {
        Outcome::SomeFailed
    } else {
        Outcome::Success
    })
}

/// One map in the chosen format: PNG from the float64 map (KITTI's x256, ties
/// to even), float formats from the map rounded once to float32.
fn write_frame(
    out: &Path,
    format: DepthFormat,
    depth: &p3d_tools::prep::kitti::VelodyneDepth,
) -> Result<(), String> {
    let (w, h) = (depth.width, depth.height);
    let (map, scale) = match format {
        // The integers are exact in f32 and the PNG writer's rounding keeps them.
        DepthFormat::Png => (
            DepthMap::new(w, h, depth.to_png_u16().into_iter().map(f32::from).collect()),
            DepthScale::png(1.0),
        ),
        _ => (DepthMap::new(w, h, depth.to_f32()), DepthScale::png(256.0)),
    };
    let map = map.map_err(|e| e.to_string())?;
    write_depth(out, &map, scale).map_err(|e| e.to_string())
}
