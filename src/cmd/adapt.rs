//! `p3d-tools adapt`: zero-shot test sets (ScanNet, SUN RGB-D, DIODE, ETH3D,
//! iBims-1) and NYU/KITTI from their native layouts to one normalized layout
//! that `eval` and `infer` take directly. The rules live in [`p3d_tools::prep::adapt`].
use crate::cmd::Outcome;
use anyhow::{Context, Result};
use clap::Args;
use p3d_tools::batch::BatchFlags;
use p3d_tools::depth::resize::{parse_size, Intrinsics};
use p3d_tools::io::DepthFormat;
use p3d_tools::prep::adapt::diode::{MaskRule, Scenes};
use p3d_tools::prep::adapt::ibims::MaskRule as IbimsMask;
use p3d_tools::prep::adapt::{self, sunrgbd::Encoding, Options, RunConfig, Source};
use std::path::PathBuf;

const AFTER_HELP: &str = "\
Examples:
  # ScanNet SensReader exports (<scene>/color, depth, intrinsic) at 640x480:
  p3d-tools adapt scannet --root scannet/scans_test --out zs/scannet
  # SUN RGB-D toolbox release; the flat 5050-image test set is detected too
  # (ZoeDepth's rgb/rgb + gt/gt in mm; ankurhanda's rgb/ + depth/ in 1/10 mm):
  p3d-tools adapt sunrgbd --root SUNRGBD --out zs/sunrgbd
  p3d-tools adapt sunrgbd --root sunrgbd_test --out zs/sunrgbd --sunrgbd-encoding plain10k
  # DIODE validation split, indoor scans (--diode-scenes outdoor or all for the others):
  p3d-tools adapt diode --root diode/val --out zs/diode
  # DIODE as each code base scores it: Marigold (indoor + outdoor, native size, mask
  # applied, exact far depth) and ZoeDepth (indoor, native size, mask ignored):
  p3d-tools adapt diode --root diode/val --out zs/diode-marigold --size 1024x768 --diode-scenes all --depth-format npy
  p3d-tools adapt diode --root diode/val --out zs/diode-zoedepth --size 1024x768 --diode-mask ignore
  # ETH3D high-res DSLR scenes with ground-truth depth, 4 jobs, split over 2 machines:
  p3d-tools adapt eth3d --root eth3d --out zs/eth3d -j 4 --shard 0/2
  # iBims-1 (NAME.mat files, imagelist.txt beside them or in the parent folder):
  p3d-tools adapt ibims --root ibims1_core_mat --out zs/ibims
  # NYU (BTS layout) with the BTS test split; KITTI Eigen test split at its own size:
  p3d-tools adapt nyu --root nyu/official_splits/test --list nyudepthv2_test_files_with_gt.txt --out zs/nyu
  p3d-tools adapt kitti --root kitti_raw --depth-root kitti_gt --list eigen_test_files_with_gt.txt --out zs/kitti
  # Then, e.g.:
  p3d-tools infer --checkpoint p3depth_nyu.ckpt --input zs/scannet/list.txt --out pred/scannet
  p3d-tools eval --dataset scannet --gt zs/scannet/depth --pred pred/scannet

Output (OUT):
  rgb/<id>.png, depth/<id>.png (uint16, metres x depth_scale, 0 = invalid),
  manifest.csv (id,rgb,depth,fx,fy,cx,cy,depth_scale,max_depth,source; paths
  relative to OUT; intrinsics at the output size, principal point 0-based at
  pixel centres) and list.txt (`rgb/<id>.png depth/<id>.png <fx>`). Ids are
  scene/frame. depth_scale is 1000 (mm), except KITTI: 256, its native 1/256 m
  (LiDAR depth passes 65.535 m, the most a uint16 mm PNG holds; eval --dataset
  kitti reads 1/256 m). max_depth: 10 indoors, 80 for KITTI.

Rules:
  Resizing: depth by nearest neighbour, centre-aligned (src = floor((dst+0.5)*in/out)),
  so valid depth never blends with invalid pixels; RGB by area averaging;
  fx,cx scale with the width ratio, fy,cy with the height ratio.
  ScanNet: the 1296x968 colour is resampled into the depth camera (each depth
  pixel's ray projected with K_color, colour sampled bilinearly; the small
  baseline ignored); depth and warped colour then resize together; the
  manifest has K_depth.
  SUN RGB-D: scene folders (image/, depth/, intrinsics.txt) are bit-rotated,
  decoded as the toolbox's read3dPoints: d = (raw >> 3) | (raw << 13),
  metres = d/1000, depth > 8 m set to 8 m; cx,cy - 1 (MATLAB 1-based). The
  flat rgb/ + gt/ test layout is plain metres = raw/10000; it has no
  intrinsics: --intrinsics, else fx = fy = 518.8579, cx,cy = W/2,H/2.
  DIODE: invalid where _depth_mask.npy is 0; K = 886.81, 927.06, 512, 384 at 1024x768.
  iBims-1: RGB, depth (metres) and calib from each NAME.mat's struct `data`,
  in imagelist.txt order (else every NAME.mat), ids = NAME; --root may also be
  the folder above gt/. fx = calib(1,1), fy = calib(2,2), cx,cy = calib(3,1),
  calib(3,2) - 1 (MATLAB 1-based). Pixels with mask_invalid or mask_transp = 0
  are written as 0 unless --ibims-mask ignore.
  ETH3D: raw float32 depth of the image's size (from its header); inf, NaN,
  <= 0 invalid; COLMAP PINHOLE intrinsics, cx,cy - 0.5 (pixel-corner origin).
  NYU: K = 518.8579, 519.4696, 325.5824, 253.7362 at 640x480.
  KITTI: P_rect_0X from <root>/<date>/calib_cam_to_cam.txt where present,
  else fx = fy = the list's focal, cx,cy = W/2,H/2 (approximate); `None`
  depth lines are counted, not failures.

Existing outputs are skipped (rerun to resume) unless --overwrite; every file
is written atomically; manifest.csv and list.txt are rewritten at the end from
every item whose outputs exist (all shards: rerun without --shard after the
shards finish to be sure it is complete). A bad frame is reported at the end
and makes the exit status 1; a root without the expected layout exits 2.";

/// Convert a depth dataset to the normalized layout (rgb/, depth/, manifest.csv, list.txt).
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct AdaptArgs {
    /// The dataset whose native layout --root holds.
    #[arg(value_enum)]
    dataset: Source,
    /// The dataset's root folder, e.g. --root scannet/scans_test.
    #[arg(long, value_name = "DIR")]
    root: PathBuf,
    /// Where the normalized layout goes, e.g. --out zs/scannet.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Output size WxH (default 640x480; KITTI keeps its own size unless given), e.g. --size 320x240.
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// NYU, KITTI: a BTS split file (`rgb depth focal`, paths under --root).
    /// Others: ids or scene prefixes to keep, one a line (e.g. scene0707_00).
    #[arg(long, value_name = "FILE")]
    list: Option<PathBuf>,
    /// KITTI: the folder the list's depth paths are under (default --root; its
    /// train/ and val/ are tried too), e.g. --depth-root data_depth_annotated.
    #[arg(long, value_name = "DIR")]
    depth_root: Option<PathBuf>,
    /// SUN RGB-D depth PNG encoding. Default: rotated for the toolbox's scene
    /// folders; plain1k (mm, > 8 m invalid, as ZoeDepth's sun_rgbd_loader.py
    /// reads it) for the flat rgb/rgb + gt/gt test layout; plain10k (1/10 mm,
    /// as its release ankurhanda/sunrgbd-meta-data says) for rgb/ + depth/,
    /// e.g. --sunrgbd-encoding plain10k.
    #[arg(long, value_enum, value_name = "ENC")]
    sunrgbd_encoding: Option<Encoding>,
    /// DIODE: which scans, indoors (default; ZoeDepth's diode_indoor), outdoor, or
    /// all (Marigold's data_diode_all, indoor and outdoor), e.g. --diode-scenes all.
    #[arg(long, value_enum, value_name = "SCENES")]
    diode_scenes: Option<Scenes>,
    /// DIODE: the same as --diode-scenes all (kept for existing scripts).
    #[arg(long, conflicts_with = "diode_scenes")]
    diode_outdoor: bool,
    /// DIODE: apply its depth mask (masked pixels written as 0: Marigold's
    /// valid set), or ignore it (the depth as DIODE stores it, the mask in
    /// mask/<id>.png: ZoeDepth reads the mask and never uses it), e.g.
    /// --diode-mask ignore.
    #[arg(long, value_enum, value_name = "RULE", default_value = "apply")]
    diode_mask: MaskRule,
    /// iBims-1: apply mask_invalid and mask_transp (their 0 pixels written as
    /// 0, the official script's valid set), or ignore them (the depth as
    /// stored, the usable mask in mask/<id>.png), e.g. --ibims-mask ignore.
    #[arg(long, value_enum, value_name = "RULE", default_value = "apply")]
    ibims_mask: IbimsMask,
    /// Depth file format: png (16-bit: mm, KITTI 1/256 m) or a float32 format in
    /// metres, exact (npy, exr, pfm; DIODE outdoor depth reaches 350 m, past the
    /// 65.535 m a uint16 mm PNG holds), e.g. --depth-format npy.
    #[arg(long, value_enum, value_name = "FMT", default_value = "png")]
    depth_format: DepthFormat,
    /// Intrinsics fx,fy,cx,cy at the native size, replacing the dataset's
    /// (for the flat SUN RGB-D layout, which has none), e.g. --intrinsics 529.5,529.5,365,265.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    intrinsics: Option<Intrinsics>,
    #[command(flatten)]
    batch: BatchFlags,
}

pub fn run(args: AdaptArgs) -> Result<Outcome> {
    if args.sunrgbd_encoding.is_some() && args.dataset != Source::Sunrgbd {
        anyhow::bail!("--sunrgbd-encoding applies to sunrgbd only");
    }
    if (args.diode_outdoor || args.diode_scenes.is_some()) && args.dataset != Source::Diode {
        anyhow::bail!("--diode-scenes and --diode-outdoor apply to diode only");
    }
    let diode_scenes = match (args.diode_scenes, args.diode_outdoor) {
        (Some(s), _) => s,
        (None, true) => Scenes::All,
        (None, false) => Scenes::Indoors,
    };
    if args.diode_mask != MaskRule::Apply && args.dataset != Source::Diode {
        anyhow::bail!("--diode-mask applies to diode only");
    }
    if args.ibims_mask != IbimsMask::Apply && args.dataset != Source::Ibims {
        anyhow::bail!("--ibims-mask applies to ibims only");
    }
    if args.depth_root.is_some() && args.dataset != Source::Kitti {
        anyhow::bail!("--depth-root applies to kitti only");
    }
    p3d_tools::batch::set_threads(args.batch.jobs);
    let opts = Options {
        root: args.root.clone(),
        list: args.list,
        depth_root: args.depth_root,
        sunrgbd_encoding: args.sunrgbd_encoding,
        diode_scenes,
        diode_mask: args.diode_mask,
        ibims_mask: args.ibims_mask,
        intrinsics: args.intrinsics,
    };
    let depth_format = args.depth_format;
    if diode_scenes != Scenes::Indoors && depth_format == DepthFormat::Png && !args.batch.quiet {
        eprintln!(
            "note: DIODE outdoor depth beyond 65.535 m is stored as 65.535 m in uint16 mm PNGs \
             (Marigold scores up to 350 m): --depth-format npy keeps it exact"
        );
    }
    p3d_tools::batch::check_output_dir(&args.out)?;
    let cfg = RunConfig {
        out: args.out.clone(),
        size: args.size,
        depth_format,
        shard: args.batch.shard,
        overwrite: args.batch.overwrite,
        quiet: args.batch.quiet,
    };
    let name = args.dataset.name();
    let summary = adapt::run(args.dataset, &opts, &cfg)
        .with_context(|| format!("adapt {name}: {}", args.root.display()))?;
    for note in &summary.notes {
        eprintln!("note: {note}");
    }
    if !summary.no_ground_truth.is_empty() {
        eprintln!(
            "adapt {name}: {} list lines have no ground truth (None) and were left out, e.g. {}",
            summary.no_ground_truth.len(),
            summary.no_ground_truth[0]
        );
    }
    summary.report.print(&format!("adapt {name}"));
    eprintln!(
        "adapt {name}: {} frames in {}",
        summary.manifest_rows,
        args.out.join("manifest.csv").display()
    );
    Ok(if summary.report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}
