//! `p3d-tools crop`: cut RGB images and depth maps to an evaluation crop.
use crate::cmd::Outcome;
use anyhow::Result;
use clap::Args;
use p3d_tools::batch::{map_tree, BatchFlags, PICTURE_EXTENSIONS};
use p3d_tools::depth::crop::Crop;
use p3d_tools::depth::resize::{crop_rgb, Intrinsics};
use p3d_tools::io::{read_picture, write_picture, DepthScale, Picture};
use std::path::PathBuf;

const AFTER_HELP: &str = "\
Examples:
  p3d-tools crop --crop eigen-nyu rgb_00000.jpg rgb_00000_crop.png     # 480x640 -> 426x560
  p3d-tools crop --crop kb --depth-scale 256 kitti/gt/ kitti/gt_kb/     # -> 352x1216, a tree
  p3d-tools crop --crop eigen-nyu --intrinsics 518.86,519.47,325.58,253.74 a.png b.png

Crops (rows, cols): eigen-nyu 45:471, 41:601; eigen-nyu-toolbox 44:471, 40:601;
garg and eigen-kitti as fractions of the size; kb 352x1216 at top = H-352,
left = (W-1216)/2. 16-bit PNG depth is copied value for value.";

/// Cut images and depth maps to a named crop.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct CropArgs {
    /// Input file or directory.
    input: PathBuf,
    /// Output file or directory.
    output: PathBuf,
    /// The crop, e.g. --crop kb.
    #[arg(long, value_enum)]
    crop: Crop,
    /// PNG depth values per metre (NYU 1000, KITTI 256).
    #[arg(long, default_value_t = 1000.0, value_name = "S")]
    depth_scale: f32,
    /// Intrinsics fx,fy,cx,cy of the input, to print them for the crop.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    intrinsics: Option<Intrinsics>,
    #[command(flatten)]
    batch: BatchFlags,
}

pub fn run(args: CropArgs) -> Result<Outcome> {
    let scale = DepthScale {
        png: args.depth_scale,
        float: 1.0,
    };
    let first_rect = std::sync::OnceLock::new();
    let report = map_tree(
        &args.input,
        &args.output,
        &PICTURE_EXTENSIONS,
        None,
        &args.batch,
        "crop",
        |i, o| {
            let pic = read_picture(i, scale).map_err(|e| e.to_string())?;
            let (h, w) = match &pic {
                Picture::Rgb(img) => (img.height() as usize, img.width() as usize),
                Picture::Depth(m) => m.shape(),
            };
            let rect = args
                .crop
                .rect(h, w)
                .map_err(|e| format!("{}: {e}", i.display()))?;
            first_rect.get_or_init(|| rect);
            let out = match &pic {
                Picture::Rgb(img) => Picture::Rgb(crop_rgb(img, rect).map_err(|e| e.to_string())?),
                Picture::Depth(m) => Picture::Depth(m.crop(rect).map_err(|e| e.to_string())?),
            };
            write_picture(o, &out, scale).map_err(|e| e.to_string())
        },
    )?;
    if let (Some(k), Some(rect)) = (args.intrinsics, first_rect.get()) {
        let c = k.cropped(*rect);
        println!("{},{},{},{}", c.fx, c.fy, c.cx, c.cy);
    }
    report.print("crop");
    Ok(if report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}
