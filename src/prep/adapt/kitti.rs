//! KITTI, the Eigen split: `--list` is a BTS split file
//! (`eigen_test_files_with_gt.txt`: `rgb_rel depth_rel focal`), rgb paths
//! under `--root` (`2011_09_26/<drive>/image_02/data/<frame>.png`), depth
//! paths (`<drive>/proj_depth/groundtruth/image_02/<frame>.png`, uint16 at
//! 1/256 m, 0 = invalid) under `--depth-root` (default `--root`; its `train/`
//! and `val/` folders are tried too). Lines whose depth is `None` are counted
//! in the summary, not failures. Ids are `<drive>/<image_0X>/<frame>`.
//!
//! Intrinsics: `P_rect_0X` of `<root>/<date>/calib_cam_to_cam.txt` where that
//! file exists (at its `S_rect_0X` size); otherwise fx = fy = the list's
//! focal and cx, cy = W/2, H/2, an approximation (KITTI's principal point is
//! a few pixels off the centre), noted in the summary.
//!
//! The frames keep their own size (KITTI's vary, ~1242x375) unless `--size`
//! is given; depth is written at 1/256 m (`depth_scale` 256), lossless, since
//! LiDAR depth passes 65.535 m, the most a uint16 millimetre PNG holds.
use super::{read_png_depth, read_rgb, Discovery, Frame, Item, Options};
use crate::batch::read_list;
use crate::depth::resize::Intrinsics;
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A drive's rectified intrinsics and the size they belong to, if its calibration was found.
type Calibration = Option<(Intrinsics, Option<(usize, usize)>)>;

pub fn discover(opts: &Options) -> Result<Discovery> {
    let root = &opts.root;
    let Some(list) = &opts.list else {
        return Err(Error::format(
            root,
            "KITTI needs --list with a BTS split file (e.g. eigen_test_files_with_gt.txt: `rgb_rel depth_rel focal`)",
        ));
    };
    let depth_root = opts.depth_root.clone().unwrap_or_else(|| root.clone());
    let mut calibs: HashMap<(String, String), Calibration> = HashMap::new();
    let mut d = Discovery::default();
    let mut approximated = 0usize;
    for li in read_list(list)? {
        let rgb_rel = li.rgb.trim_start_matches('/');
        let Some(depth_rel) = &li.depth else {
            d.no_ground_truth.push(rgb_rel.to_string());
            continue;
        };
        let depth_rel = depth_rel.trim_start_matches('/');
        let parts: Vec<&str> = rgb_rel.split('/').collect();
        let (id, date, cam) = match parts.as_slice() {
            [date, drive, cam, "data", frame] => (
                format!("{drive}/{cam}/{}", super::stem(frame)),
                date.to_string(),
                cam.to_string(),
            ),
            _ => (
                Path::new(rgb_rel)
                    .with_extension("")
                    .to_string_lossy()
                    .replace('\\', "/"),
                parts.first().unwrap_or(&"").to_string(),
                "image_02".to_string(),
            ),
        };
        let calib = *calibs
            .entry((date.clone(), cam.clone()))
            .or_insert_with(|| read_calib(&root.join(&date).join("calib_cam_to_cam.txt"), &cam));
        if calib.is_none() {
            approximated += 1;
        }
        d.items.push(Item {
            id,
            rgb: root.join(rgb_rel),
            depth: resolve_depth(&depth_root, depth_rel),
            k: calib.map(|c| c.0),
            k_size: calib.and_then(|c| c.1),
            focal: li.focal,
            ..Item::default()
        });
    }
    if d.items.is_empty() {
        return Err(Error::format(list, "no frame with ground truth in this list"));
    }
    if approximated > 0 {
        d.notes.push(format!(
            "{approximated} frames without calib_cam_to_cam.txt: fx = fy = the list's focal, cx, cy = W/2, H/2 (approximate)"
        ));
    }
    Ok(d)
}

fn resolve_depth(depth_root: &Path, rel: &str) -> PathBuf {
    for sub in ["", "train", "val"] {
        let p = depth_root.join(sub).join(rel);
        if p.is_file() {
            return p;
        }
    }
    depth_root.join(rel)
}

/// `P_rect_0X` (and `S_rect_0X`) of a calib_cam_to_cam.txt; `None` if absent or unreadable.
fn read_calib(path: &Path, cam: &str) -> Option<(Intrinsics, Option<(usize, usize)>)> {
    let text = std::fs::read_to_string(path).ok()?;
    let n = cam.strip_prefix("image_")?;
    let values = |key: &str| -> Option<Vec<f64>> {
        let line = text.lines().find_map(|l| l.strip_prefix(&format!("{key}:")))?;
        line.split_whitespace().map(|v| v.parse().ok()).collect()
    };
    let p = values(&format!("P_rect_{n}"))?;
    if p.len() != 12 || p[0] <= 0.0 || p[5] <= 0.0 {
        return None;
    }
    let size = values(&format!("S_rect_{n}")).and_then(|s| match s.as_slice() {
        [w, h] => Some((*w as usize, *h as usize)),
        _ => None,
    });
    Some((
        Intrinsics {
            fx: p[0],
            fy: p[5],
            cx: p[2],
            cy: p[6],
        },
        size,
    ))
}

pub fn load(_opts: &Options, item: &Item) -> std::result::Result<Frame, String> {
    let depth = read_png_depth(&item.depth, 256.0)?;
    let rgb = read_rgb(&item.rgb)?;
    Ok(Frame {
        rgb,
        depth,
        mask: None,
    })
}
