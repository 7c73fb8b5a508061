//! ETH3D high-resolution multi-view (DSLR), the archives extracted into one root:
//!
//! ```text
//! ROOT/<scene>/images/dslr_images_undistorted/<name>.JPG
//! ROOT/<scene>/dslr_calibration_undistorted/cameras.txt   COLMAP text: CAMERA_ID MODEL W H PARAMS
//! ROOT/<scene>/dslr_calibration_undistorted/images.txt    COLMAP text: two lines per image
//! ROOT/<scene>/ground_truth_depth/dslr_images/<name>.JPG  raw little-endian float32, H x W, no header
//! ```
//!
//! (`ROOT` may also be one scene.) The depth file's size is that of the
//! matching image, read from the image header; a file of another byte length
//! is a failure of that frame. `inf`, NaN and values <= 0 are invalid.
//! Cameras must be PINHOLE (fx fy cx cy) or SIMPLE_PINHOLE (f cx cy); their
//! intrinsics are given at the camera's WIDTH x HEIGHT and scaled to the
//! image's actual size; COLMAP's pixel-corner origin is converted to the
//! pixel-centre convention (cx, cy - 0.5). Ids are `<scene>/<name stem>`.
use super::{read_rgb, Discovery, Frame, Item, Options};
use crate::depth::resize::Intrinsics;
use crate::error::{Error, Result};
use crate::DepthMap;
use std::collections::HashMap;
use std::path::Path;

const EXPECTED: &str = "expected ETH3D scenes <scene>/dslr_calibration_undistorted/{cameras,images}.txt with <scene>/images/dslr_images_undistorted/*.JPG and <scene>/ground_truth_depth/dslr_images/*.JPG";

pub fn discover(opts: &Options) -> Result<Discovery> {
    let root = &opts.root;
    let scenes = super::scenes(root, |dir| dir.join("dslr_calibration_undistorted").is_dir())?;
    if scenes.is_empty() {
        return Err(Error::format(root, format!("no ETH3D scene found; {EXPECTED}")));
    }
    let mut d = Discovery::default();
    for (scene, dir) in scenes {
        match scene_items(&scene, &dir) {
            Ok(mut items) => d.items.append(&mut items),
            Err(e) => d.failed.push((scene, e)),
        }
    }
    Ok(d)
}

fn scene_items(scene: &str, dir: &Path) -> std::result::Result<Vec<Item>, String> {
    let calib = dir.join("dslr_calibration_undistorted");
    let cameras = read_cameras(&calib.join("cameras.txt"))?;
    let images_txt = calib.join("images.txt");
    let text = std::fs::read_to_string(&images_txt).map_err(|e| format!("{}: {e}", images_txt.display()))?;
    // Two lines per image (the second, the 2-D points, may be empty); comments
    // start with '#'.
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .collect();
    let mut items = Vec::new();
    let mut n = 0;
    while n < lines.len() {
        let line = lines[n].trim();
        if line.is_empty() {
            n += 1;
            continue;
        }
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.len() < 10 {
            return Err(format!(
                "{}: expected `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`, got {line:?}",
                images_txt.display()
            ));
        }
        let cam: u64 = cols[8]
            .parse()
            .map_err(|_| format!("{}: bad CAMERA_ID in {line:?}", images_txt.display()))?;
        let name = cols[9..].join(" ");
        let (k, size) = *cameras.get(&cam).ok_or_else(|| {
            format!(
                "{}: image {name} uses camera {cam}, which cameras.txt lacks",
                images_txt.display()
            )
        })?;
        let base = Path::new(&name)
            .file_name()
            .map(|b| b.to_string_lossy().into_owned())
            .unwrap_or_default();
        let gt = dir.join("ground_truth_depth");
        let depth = if gt.join(&name).is_file() {
            gt.join(&name)
        } else {
            gt.join("dslr_images").join(&base)
        };
        items.push(Item {
            id: format!("{scene}/{}", super::stem(&base)),
            rgb: dir.join("images").join(&name),
            depth,
            k: Some(k),
            k_size: Some(size),
            ..Item::default()
        });
        // Skip the 2-D points line, unless it was left out (the next line is an image).
        n += if lines.get(n + 1).is_some_and(|l| is_image_line(l)) {
            1
        } else {
            2
        };
    }
    items.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(items)
}

/// An images.txt image line (ends with the image NAME), not a 2-D points line.
fn is_image_line(line: &str) -> bool {
    let cols: Vec<&str> = line.split_whitespace().collect();
    cols.len() >= 10 && cols[9].parse::<f64>().is_err()
}

/// cameras.txt: camera id -> (pixel-centre intrinsics, WIDTH x HEIGHT).
/// COLMAP camera id -> (intrinsics, the camera's (width, height)).
type Cameras = HashMap<u64, (Intrinsics, (usize, usize))>;

fn read_cameras(path: &Path) -> std::result::Result<Cameras, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = HashMap::new();
    for line in text.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line.split_whitespace().collect();
        let bad = || {
            format!(
                "{}: expected `CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`, got {line:?}",
                path.display()
            )
        };
        if cols.len() < 4 {
            return Err(bad());
        }
        let id: u64 = cols[0].parse().map_err(|_| bad())?;
        let (w, h): (usize, usize) = (
            cols[2].parse().map_err(|_| bad())?,
            cols[3].parse().map_err(|_| bad())?,
        );
        let p: Vec<f64> = cols[4..]
            .iter()
            .map(|v| v.parse())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad())?;
        let (fx, fy, cx, cy) = match (cols[1], p.as_slice()) {
            ("PINHOLE", [fx, fy, cx, cy]) => (*fx, *fy, *cx, *cy),
            ("SIMPLE_PINHOLE", [f, cx, cy]) => (*f, *f, *cx, *cy),
            (model, _) => {
                return Err(format!(
                    "{}: camera {id} is {model} with {} parameters; expected an undistorted PINHOLE (fx fy cx cy) or SIMPLE_PINHOLE camera",
                    path.display(),
                    p.len()
                ))
            }
        };
        out.insert(
            id,
            (
                Intrinsics {
                    fx,
                    fy,
                    cx: cx - 0.5,
                    cy: cy - 0.5,
                },
                (w, h),
            ),
        );
    }
    Ok(out)
}

pub fn load(_opts: &Options, item: &Item) -> std::result::Result<Frame, String> {
    let (w, h) = image::image_dimensions(&item.rgb)
        .map(|(w, h)| (w as usize, h as usize))
        .map_err(|e| format!("{}: not a readable image: {e}", item.rgb.display()))?;
    let depth = read_raw_f32(&item.depth, w, h)?;
    let rgb = read_rgb(&item.rgb)?;
    Ok(Frame {
        rgb,
        depth,
        mask: None,
    })
}

/// ETH3D's raw depth: `w * h` little-endian float32, row-major; non-finite
/// and non-positive values become 0 (invalid).
pub fn read_raw_f32(path: &Path, w: usize, h: usize) -> std::result::Result<DepthMap, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    // Checked: an image header claiming 2^31 x 2^31 must not wrap to a small size.
    let need = w
        .checked_mul(h)
        .and_then(|n| n.checked_mul(4))
        .unwrap_or(usize::MAX);
    if bytes.len() != need {
        return Err(format!(
            "{}: {} bytes, but a raw float32 depth map of the {w}x{h} image has {}",
            path.display(),
            bytes.len(),
            need
        ));
    }
    let data = bytes
        .chunks_exact(4)
        .map(|b| {
            let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            if v.is_finite() && v > 0.0 {
                v
            } else {
                0.0
            }
        })
        .collect();
    DepthMap::new(w, h, data).map_err(|e| e.to_string())
}
