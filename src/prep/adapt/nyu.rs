//! NYU Depth v2 in the BTS layout: `<scene>/rgb_%05d.jpg` with
//! `<scene>/sync_depth_%05d.png` (uint16 mm, 0 = invalid). With `--list`, a
//! BTS split file (`rgb depth focal`, paths relative to `--root`, a leading
//! `/` ignored); without, every `rgb_*.jpg` under the root that has its
//! `sync_depth_*.png` beside it. Ids are the rgb path without extension
//! (`bathroom/rgb_00045`). Intrinsics are the NYU toolbox's fx = 518.8579,
//! fy = 519.4696, cx = 325.5824, cy = 253.7362 at 640x480, scaled to the
//! image's actual size.
use super::{read_png_depth, read_rgb, Discovery, Frame, Item, Options};
use crate::batch::read_list;
use crate::depth::resize::Intrinsics;
use crate::error::{Error, Result};
use std::path::Path;

pub const INTRINSICS: Intrinsics = Intrinsics {
    fx: 518.8579,
    fy: 519.4696,
    cx: 325.5824,
    cy: 253.7362,
};

const EXPECTED: &str = "expected the BTS NYU layout <scene>/rgb_NNNNN.jpg with <scene>/sync_depth_NNNNN.png (or give --list with a BTS split file)";

fn item(root: &Path, rgb: &str, depth: &str) -> Item {
    let (rgb, depth) = (rgb.trim_start_matches('/'), depth.trim_start_matches('/'));
    Item {
        id: Path::new(rgb)
            .with_extension("")
            .to_string_lossy()
            .replace('\\', "/"),
        rgb: root.join(rgb),
        depth: root.join(depth),
        k: Some(INTRINSICS),
        k_size: Some((640, 480)),
        ..Item::default()
    }
}

pub fn discover(opts: &Options) -> Result<Discovery> {
    let root = &opts.root;
    let mut d = Discovery::default();
    if let Some(list) = &opts.list {
        for li in read_list(list)? {
            match &li.depth {
                Some(depth) => d.items.push(item(root, &li.rgb, depth)),
                None => d.no_ground_truth.push(li.rgb.clone()),
            }
        }
        if d.items.is_empty() {
            return Err(Error::format(list, "no frame with ground truth in this list"));
        }
        return Ok(d);
    }
    for rel in crate::io::list_files(root, &["jpg", "jpeg", "png"])? {
        let rel = rel.to_string_lossy().replace('\\', "/");
        let (dir, name) = rel.rsplit_once('/').unwrap_or(("", rel.as_str()));
        let Some(num) = name.strip_prefix("rgb_") else {
            continue;
        };
        let depth_name = format!("sync_depth_{}.png", super::stem(num));
        let depth = if dir.is_empty() {
            depth_name
        } else {
            format!("{dir}/{depth_name}")
        };
        if root.join(&depth).is_file() {
            d.items.push(item(root, &rel, &depth));
        }
    }
    if d.items.is_empty() {
        return Err(Error::format(root, format!("no NYU frame found; {EXPECTED}")));
    }
    Ok(d)
}

pub fn load(_opts: &Options, item: &Item) -> std::result::Result<Frame, String> {
    let depth = read_png_depth(&item.depth, 1000.0)?;
    let rgb = read_rgb(&item.rgb)?;
    Ok(Frame {
        rgb,
        depth,
        mask: None,
    })
}
