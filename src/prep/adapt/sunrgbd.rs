//! SUN RGB-D, in either of two layouts:
//!
//! - **The toolbox release** (`SUNRGBD/<sensor>/<source>/<scene>/`): every
//!   scene folder holds `image/<name>.jpg`, `depth/<name>.png` (the raw
//!   depth; `depth_bfx/` is used only where `depth/` is missing) and
//!   `intrinsics.txt` (3x3 K). Its PNGs are **bit-rotated**: the SUN RGB-D
//!   toolbox's `read3dPoints` computes `d = bitor(bitshift(raw, -3),
//!   bitshift(raw, 16 - 3))` (u16, the high bits wrapping away), metres =
//!   d / 1000, and then sets depth > 8 m to 8 m. This adapter does exactly
//!   that (so 0 stays 0 = invalid, and far readings become 8 m, as the toolbox
//!   has them). Ids are the scene folder relative to the root
//!   (`kv1/NYUdata/NYU0001`), with `/<name>` added where a folder holds
//!   several images. The toolbox back-projects with 1-based pixel
//!   coordinates (`meshgrid(1:W)`), so cx, cy are converted to 0-based (-1).
//! - **The flat 5050-image test set**, in the two layouts its users keep it in,
//!   each read as the code base that evaluates on it reads it:
//!   - ZoeDepth's `ROOT/rgb/rgb/<n>.jpg` with `ROOT/gt/gt/<n>.png` (also
//!     `rgb/` + `gt/`), paired by name: metres = raw / 1000, > 8 m invalid
//!     (`zoedepth/data/sun_rgbd_loader.py`: `uint16 / 1000.0`,
//!     `depth[depth > 8] = -1`);
//!   - the release of `ankurhanda/sunrgbd-meta-data`, `ROOT/rgb/img-<N>.jpg`
//!     with `ROOT/depth/<N>.png` (`img-000001.jpg` <-> `1.png`; files of the
//!     same name also pair): metres = raw / 10000, no cap (its README: "divide
//!     the png values by 10,000"; Depth-Anything's `metric_depth` loader reads
//!     it so, and sets > 8 m invalid, as the 0..8 m evaluation caps do anyway).
//!
//!   It carries no intrinsics: give
//!   `--intrinsics`, else fx = fy = 518.8579 (Kinect v1) and cx, cy = W/2, H/2
//!   are written as an approximation (noted in the summary). Ids are the names.
//!
//! The encoding follows the layout (scene folders: rotated; `gt/`: plain1k;
//! `depth/`: plain10k); `--sunrgbd-encoding` overrides it.
use super::{read_k_matrix, read_rgb, read_u16_png, Discovery, Frame, Item, Options};
use crate::error::{Error, Result};
use crate::DepthMap;
use std::path::PathBuf;

/// How a SUN RGB-D depth PNG encodes metres.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Encoding {
    /// The toolbox release: `((raw >> 3) | (raw << 13)) / 1000`, > 8 m set to 8 m.
    Rotated,
    /// The flat test set as ZoeDepth's `rgb/rgb` + `gt/gt` layout holds it:
    /// `raw / 1000`, > 8 m invalid.
    Plain1k,
    /// The flat test set as `ankurhanda/sunrgbd-meta-data` ships it (`rgb/` +
    /// `depth/`): `raw / 10000`.
    Plain10k,
}

/// The toolbox's far cap: depth beyond it is set to it.
pub const TOOLBOX_CAP_M: f32 = 8.0;

/// Metres from one stored value.
pub fn decode(raw: u16, encoding: Encoding) -> f32 {
    match encoding {
        Encoding::Rotated => {
            let d = (raw >> 3) | raw.wrapping_shl(13);
            (d as f32 / 1000.0).min(TOOLBOX_CAP_M)
        }
        Encoding::Plain1k => {
            let m = raw as f32 / 1000.0;
            if m > TOOLBOX_CAP_M {
                0.0
            } else {
                m
            }
        }
        Encoding::Plain10k => raw as f32 / 10000.0,
    }
}

const EXPECTED: &str = "expected SUN RGB-D scene folders <sensor>/<source>/<scene>/{image/<name>.jpg, depth/<name>.png, intrinsics.txt}, or the flat test layout rgb/rgb/<n>.jpg + gt/gt/<n>.png (ZoeDepth) or rgb/img-<N>.jpg + depth/<N>.png";

const KINECT_V1_FOCAL: f64 = 518.8579;

pub fn discover(opts: &Options) -> Result<Discovery> {
    let root = &opts.root;
    if let Some(d) = discover_flat(opts)? {
        return Ok(d);
    }
    let mut d = Discovery::default();
    let mut stack = vec![PathBuf::new()];
    let mut scenes = Vec::new();
    while let Some(rel) = stack.pop() {
        let dir = root.join(&rel);
        if dir.join("intrinsics.txt").is_file() && dir.join("image").is_dir() {
            scenes.push(rel);
            continue;
        }
        for sub in super::subdirs(&dir)? {
            stack.push(rel.join(sub));
        }
    }
    scenes.sort();
    if scenes.is_empty() {
        return Err(Error::format(
            root,
            format!("no SUN RGB-D scene found; {EXPECTED}"),
        ));
    }
    let encoding = opts.sunrgbd_encoding.unwrap_or(Encoding::Rotated);
    for rel in scenes {
        let dir = root.join(&rel);
        let scene = rel.to_string_lossy().replace('\\', "/");
        let k = match read_k_matrix(&dir.join("intrinsics.txt")) {
            Ok(k) => crate::depth::resize::Intrinsics {
                cx: k.cx - 1.0,
                cy: k.cy - 1.0,
                ..k
            },
            Err(e) => {
                d.failed.push((scene, e));
                continue;
            }
        };
        let depth_dir = if dir.join("depth").is_dir() {
            dir.join("depth")
        } else {
            dir.join("depth_bfx")
        };
        let images = super::files_with(&dir.join("image"), &["jpg", "jpeg", "png"])?;
        let depths = if depth_dir.is_dir() {
            super::files_with(&depth_dir, &["png"])?
        } else {
            Vec::new()
        };
        for img in &images {
            // One image and one depth per folder, as the toolbox reads them
            // (their names may differ); otherwise paired by name.
            let depth = if images.len() == 1 && depths.len() == 1 {
                depths[0].clone()
            } else {
                format!("{}.png", super::stem(img))
            };
            d.items.push(Item {
                id: if images.len() == 1 {
                    scene.clone()
                } else {
                    format!("{scene}/{}", super::stem(img))
                },
                rgb: dir.join("image").join(img),
                depth: depth_dir.join(depth),
                k: Some(k),
                encoding: Some(encoding),
                ..Item::default()
            });
        }
    }
    Ok(d)
}

/// The depth file of flat image `name`: `<name>.png`, or for ankurhanda's
/// `img-000001` the `1.png` of its release.
fn flat_depth(depth_dir: &std::path::Path, name: &str) -> PathBuf {
    let same = depth_dir.join(format!("{name}.png"));
    match name.strip_prefix("img-").and_then(|n| n.parse::<u64>().ok()) {
        Some(n) if !same.is_file() => depth_dir.join(format!("{n}.png")),
        _ => same,
    }
}

/// The flat test layout, if the root has it.
fn discover_flat(opts: &Options) -> Result<Option<Discovery>> {
    let root = &opts.root;
    let pick =
        |names: &[&str]| -> Option<PathBuf> { names.iter().map(|n| root.join(n)).find(|p| p.is_dir()) };
    let (Some(rgb_dir), Some(depth_dir)) = (pick(&["rgb/rgb", "rgb"]), pick(&["gt/gt", "gt", "depth"]))
    else {
        return Ok(None);
    };
    // The folder says whose release it is: ZoeDepth's gt/ holds millimetres,
    // ankurhanda's depth/ tenths of a millimetre.
    let layout_encoding = if depth_dir.ends_with("depth") {
        Encoding::Plain10k
    } else {
        Encoding::Plain1k
    };
    let encoding = opts.sunrgbd_encoding.unwrap_or(layout_encoding);
    let mut d = Discovery::default();
    for img in super::files_with(&rgb_dir, &["jpg", "jpeg", "png"])? {
        let name = super::stem(&img);
        d.items.push(Item {
            id: name.clone(),
            rgb: rgb_dir.join(&img),
            depth: flat_depth(&depth_dir, &name),
            focal: Some(KINECT_V1_FOCAL),
            encoding: Some(encoding),
            ..Item::default()
        });
    }
    if d.items.is_empty() {
        return Err(Error::format(
            &rgb_dir,
            format!("no images in the flat SUN RGB-D layout; {EXPECTED}"),
        ));
    }
    if opts.intrinsics.is_none() {
        d.notes.push(format!(
            "the flat SUN RGB-D layout has no intrinsics: fx = fy = {KINECT_V1_FOCAL}, cx, cy = W/2, H/2 written as an approximation (give --intrinsics to set them)"
        ));
    }
    Ok(Some(d))
}

pub fn load(_opts: &Options, item: &Item) -> std::result::Result<Frame, String> {
    let encoding = item.encoding.unwrap_or(Encoding::Rotated);
    let raw = read_u16_png(&item.depth)?;
    let depth = decode_map(&raw, encoding);
    let rgb = read_rgb(&item.rgb)?;
    Ok(Frame {
        rgb,
        depth,
        mask: None,
    })
}

fn decode_map(raw: &DepthMap, encoding: Encoding) -> DepthMap {
    let data = raw.data().iter().map(|&v| decode(v as u16, encoding)).collect();
    DepthMap::new(raw.width(), raw.height(), data).expect("same size")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_matches_the_toolbox() {
        // 1234 mm stored rotated: raw = (d << 3) | (d >> 13).
        let d: u16 = 1234;
        let raw = d.rotate_left(3);
        assert_eq!(decode(raw, Encoding::Rotated), 1.234);
        assert_eq!(decode(0, Encoding::Rotated), 0.0);
        let far: u16 = 9000;
        assert_eq!(decode(far.rotate_left(3), Encoding::Rotated), 8.0);
        assert_eq!(decode(12345, Encoding::Plain10k), 1.2345);
        assert_eq!(decode(1234, Encoding::Plain1k), 1.234);
        assert_eq!(decode(8000, Encoding::Plain1k), 8.0);
        assert_eq!(decode(8001, Encoding::Plain1k), 0.0, "ZoeDepth: > 8 m invalid");
    }
}
