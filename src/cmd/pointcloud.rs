//! `p3d-tools pointcloud`: back-project a depth map with its RGB image to a
//! coloured binary PLY point cloud.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::batch::{self, BatchFlags, Done};
use p3d_tools::depth::resize::Intrinsics;
use p3d_tools::io::{read_depth, read_rgb, DepthScale};
use p3d_tools::prep::adapt::{read_manifest, ManifestRow};
use p3d_tools::viz::pointcloud::{back_project, write_ply_file, Options};
use std::path::{Path, PathBuf};

const AFTER_HELP: &str = "\
Examples:
  # One NYU frame (16-bit PNG in millimetres), the NYU Kinect intrinsics:
  p3d-tools pointcloud --rgb rgb_00000.jpg --depth sync_depth_00000.png \\
      --intrinsics 518.86,519.47,325.58,253.74 --out frame0.ply
  # A prediction in metres (.npy), every 2nd pixel, nothing beyond 10 m:
  p3d-tools pointcloud --rgb rgb.png --depth pred.npy --intrinsics 518.86,519.47,325.58,253.74 \\
      --stride 2 --max-depth 10 --out pred.ply
  # One frame of an adapted test set (intrinsics and scale from the manifest):
  p3d-tools pointcloud --manifest scannet/manifest.csv --id scene0707_00/000000 --out s.ply
  # Every frame of the manifest, one PLY per id under clouds/ (parallel, resumable):
  p3d-tools pointcloud --manifest scannet/manifest.csv --out clouds -j 2

Model: pinhole, u = column, v = row, pixel centres at integer coordinates
(the top-left pixel's centre is (0,0)); X = (u-cx) z/fx, Y = (v-cy) z/fy, Z = z,
metres, camera frame x right, y down, z forward (OpenCV; viewers with y up show
it upside down). A pixel is a point when its depth is finite, > 0 and <= --max-depth.
Points are coloured by the RGB pixel; RGB and depth must have the same size.
Output: binary little-endian PLY, float x y z, uchar red green blue; written
atomically. Manifest mode skips PLYs that exist (--overwrite recomputes),
continues past bad frames and exits 1 if any failed.";

/// Back-project depth with its RGB to a coloured binary PLY point cloud.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct PointcloudArgs {
    /// The RGB image (PNG or JPEG) of the frame, as large as the depth, e.g. --rgb rgb_00000.jpg.
    #[arg(long, value_name = "IMG", requires_all = ["depth", "intrinsics"], conflicts_with = "manifest")]
    rgb: Option<PathBuf>,
    /// The depth map: 16-bit PNG (divided by --depth-scale) or .npy/.exr/.pfm in metres,
    /// e.g. --depth sync_depth_00000.png.
    #[arg(long, value_name = "DEPTH", requires = "rgb")]
    depth: Option<PathBuf>,
    /// Pinhole intrinsics fx,fy,cx,cy in pixels of the depth map,
    /// e.g. --intrinsics 518.86,519.47,325.58,253.74.
    #[arg(long, value_name = "FX,FY,CX,CY", conflicts_with = "manifest")]
    intrinsics: Option<Intrinsics>,
    /// An adapt-layout manifest.csv (id,rgb,depth,fx,fy,cx,cy,depth_scale,max_depth,source;
    /// paths relative to the CSV), e.g. --manifest scannet/manifest.csv.
    #[arg(long, value_name = "CSV")]
    manifest: Option<PathBuf>,
    /// With --manifest: the one row to convert (then --out is a file), e.g. --id scene0707_00/000000.
    /// Without it every row is converted and --out is a directory.
    #[arg(long, value_name = "ID", requires = "manifest")]
    id: Option<String>,
    /// The PLY to write, or with --manifest and no --id the folder for ID.ply files,
    /// e.g. --out frame0.ply.
    #[arg(long, value_name = "OUT")]
    out: PathBuf,
    /// PNG depth values per metre (NYU, ScanNet: 1000; KITTI: 256). Default: the
    /// manifest's depth_scale, else 1000. Float files are in metres. E.g. --depth-scale 256.
    #[arg(long, value_name = "S")]
    depth_scale: Option<f32>,
    /// Leave out depths above M metres. Default: the manifest's max_depth, else no cap.
    /// E.g. --max-depth 10.
    #[arg(long, value_name = "M")]
    max_depth: Option<f32>,
    /// Keep every K-th row and column (rows and columns 0, K, 2K, ...), e.g. --stride 4.
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    stride: u32,
    #[command(flatten)]
    batch: BatchFlags,
}

/// One frame: the files, the camera and the options that apply to it.
struct Frame<'a> {
    rgb: &'a Path,
    depth: &'a Path,
    intrinsics: Intrinsics,
    depth_scale: f32,
    max_depth: Option<f32>,
}

pub fn run(args: PointcloudArgs) -> Result<Outcome> {
    if let Some(m) = args.max_depth {
        if !(m > 0.0) {
            bail!("--max-depth must be > 0; got {m}");
        }
    }
    if let Some(s) = args.depth_scale {
        if !(s.is_finite() && s > 0.0) {
            bail!("--depth-scale must be > 0; got {s}");
        }
    }
    let stride = args.stride as usize;
    if let (Some(rgb), Some(depth), Some(k)) = (&args.rgb, &args.depth, args.intrinsics) {
        let frame = Frame {
            rgb,
            depth,
            intrinsics: k,
            depth_scale: args.depth_scale.unwrap_or(1000.0),
            max_depth: args.max_depth,
        };
        batch::check_outputs([
            (Some(rgb.as_path()), args.out.as_path()),
            (Some(depth.as_path()), args.out.as_path()),
        ])?;
        let n = convert(&frame, stride, &args.out).map_err(anyhow::Error::msg)?;
        println!("{}: {n} points", args.out.display());
        return Ok(Outcome::Success);
    }
    let Some(manifest) = &args.manifest else {
        bail!("give --rgb, --depth and --intrinsics for one frame, or --manifest (with --id for one row)");
    };
    let mut rows = read_manifest(manifest).with_context(|| "reading the manifest")?;
    let (flag_scale, flag_max) = (args.depth_scale, args.max_depth);
    fn frame_of(row: &ManifestRow, scale: Option<f32>, max: Option<f32>) -> Frame<'_> {
        Frame {
            rgb: &row.rgb,
            depth: &row.depth,
            intrinsics: row.intrinsics,
            depth_scale: scale.or(row.depth_scale).unwrap_or(1000.0),
            max_depth: max.or(row.max_depth.filter(|m| *m > 0.0)),
        }
    }
    if let Some(id) = &args.id {
        let Some(row) = rows.iter().find(|r| &r.id == id) else {
            bail!("{}: no row with id {id:?}", manifest.display());
        };
        batch::check_outputs([
            (Some(manifest.as_path()), args.out.as_path()),
            (Some(row.rgb.as_path()), args.out.as_path()),
            (Some(row.depth.as_path()), args.out.as_path()),
        ])?;
        let n =
            convert(&frame_of(row, flag_scale, flag_max), stride, &args.out).map_err(anyhow::Error::msg)?;
        println!("{}: {n} points", args.out.display());
        return Ok(Outcome::Success);
    }
    if args
        .out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("ply"))
    {
        bail!(
            "--out {} looks like a file, but without --id every manifest row is converted \
             and --out is a folder (give --id ID for one frame)",
            args.out.display()
        );
    }
    rows = args.batch.prepare(rows);
    batch::check_output_dir(&args.out)?;
    let report = batch::run(
        &rows,
        |r| r.id.clone(),
        "pointcloud",
        args.batch.quiet,
        |row| {
            let out = args.out.join(format!("{}.ply", row.id));
            if out.exists() && !args.batch.overwrite {
                return Ok(Done::Skipped);
            }
            convert(&frame_of(row, flag_scale, flag_max), stride, &out)?;
            Ok(Done::Written)
        },
    );
    report.print("pointcloud");
    Ok(if report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}

/// Reads one frame, back-projects it and writes the PLY; errors name the file.
fn convert(frame: &Frame, stride: usize, out: &Path) -> Result<usize, String> {
    let depth = read_depth(frame.depth, DepthScale::png(frame.depth_scale)).map_err(|e| e.to_string())?;
    let rgb = read_rgb(frame.rgb).map_err(|e| e.to_string())?;
    let opts = Options {
        max_depth: frame.max_depth,
        stride,
    };
    let points = back_project(&depth, &rgb, &frame.intrinsics, &opts)
        .map_err(|e| format!("{} with {}: {e}", frame.rgb.display(), frame.depth.display()))?;
    write_ply_file(out, &points).map_err(|e| e.to_string())?;
    Ok(points.len())
}
