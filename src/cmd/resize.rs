//! `p3d-tools resize`: RGB and depth to a common size (e.g. 640x480).
use crate::cmd::Outcome;
use anyhow::Result;
use clap::Args;
use p3d_tools::batch::{map_tree, BatchFlags, PICTURE_EXTENSIONS};
use p3d_tools::depth::resize::{parse_size, resize_depth, resize_rgb, Intrinsics, RgbFilter};
use p3d_tools::io::{read_picture, write_picture, DepthScale, Picture};
use std::path::PathBuf;

const AFTER_HELP: &str = "\
Examples:
  p3d-tools resize --to 640x480 color/000100.jpg rgb/000100.png
  p3d-tools resize --to 640x480 depth/ depth640/            # a whole tree, mirrored
  p3d-tools resize --to 640x480 --intrinsics 1170.19,1170.19,647.75,483.75 --src-size 1296x968 a.jpg b.png

Depth (16-bit PNG, .npy, .exr, .pfm) is resized by nearest neighbour with the
centre-aligned rule src = floor((dst + 0.5) * in / out): values are never averaged,
so holes (0) stay holes and edges stay sharp. RGB uses --rgb-filter. PNG depth is
read and written at --depth-scale. With --intrinsics, the scaled fx,fy,cx,cy of the
output size are printed (all four scale with the image).";

/// Resize RGB images and depth maps.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct ResizeArgs {
    /// Input file or directory.
    input: PathBuf,
    /// Output file or directory (created; the extension picks the format).
    output: PathBuf,
    /// Output size WIDTHxHEIGHT, e.g. --to 640x480.
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    to: (usize, usize),
    /// RGB filter: area (downscaling) or bilinear.
    #[arg(long, value_enum, default_value = "area")]
    rgb_filter: RgbFilter,
    /// PNG depth values per metre (NYU/ScanNet 1000, KITTI 256).
    #[arg(long, default_value_t = 1000.0, value_name = "S")]
    depth_scale: f32,
    /// Camera intrinsics fx,fy,cx,cy of the input size, to print them rescaled,
    /// e.g. --intrinsics 518.86,519.47,325.58,253.74.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    intrinsics: Option<Intrinsics>,
    /// The input size the intrinsics belong to (default: the first input's size).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    src_size: Option<(usize, usize)>,
    #[command(flatten)]
    batch: BatchFlags,
}

pub fn run(args: ResizeArgs) -> Result<Outcome> {
    let scale = DepthScale {
        png: args.depth_scale,
        float: 1.0,
    };
    let (w, h) = args.to;
    let first_size = std::sync::OnceLock::new();
    let report = map_tree(
        &args.input,
        &args.output,
        &PICTURE_EXTENSIONS,
        None,
        &args.batch,
        "resize",
        |i, o| {
            let pic = read_picture(i, scale).map_err(|e| e.to_string())?;
            let out = match &pic {
                Picture::Rgb(img) => {
                    first_size.get_or_init(|| (img.width() as usize, img.height() as usize));
                    Picture::Rgb(resize_rgb(img, w, h, args.rgb_filter))
                }
                Picture::Depth(map) => {
                    first_size.get_or_init(|| (map.width(), map.height()));
                    Picture::Depth(resize_depth(map, w, h))
                }
            };
            write_picture(o, &out, scale).map_err(|e| e.to_string())
        },
    )?;
    if let Some(k) = args.intrinsics {
        if let Some(&(sw, sh)) = args.src_size.as_ref().or(first_size.get()) {
            let s = k.scaled(w as f64 / sw as f64, h as f64 / sh as f64);
            println!("{},{},{},{}", s.fx, s.fy, s.cx, s.cy);
        }
    }
    report.print("resize");
    Ok(if report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}
