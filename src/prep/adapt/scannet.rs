//! ScanNet, as the SensReader exports it:
//!
//! ```text
//! ROOT/<scene>/color/<frame>.jpg               1296x968 colour
//! ROOT/<scene>/depth/<frame>.png               640x480 uint16 mm, 0 = invalid
//! ROOT/<scene>/intrinsic/intrinsic_color.txt   4x4 K of the colour camera
//! ROOT/<scene>/intrinsic/intrinsic_depth.txt   4x4 K of the depth camera
//! ```
//!
//! (`ROOT` may also be one scene folder.) Ids are `<scene>/<frame>`.
//!
//! **Rule: the colour is resampled into the depth camera.** Colour and depth
//! have different intrinsics, so for every depth pixel (u, v) the ray
//! `((u - cx_d) / fx_d, (v - cy_d) / fy_d, 1)` is projected with K_color and
//! the colour is sampled there bilinearly (edge pixels repeated outside the
//! image) — the colour warped to the depth camera's frame, ignoring the small
//! colour-depth baseline. Depth and warped colour then share K_depth and are
//! resized together to the output size (depth nearest, colour by area), and
//! the manifest carries K_depth scaled to that size.
use super::{read_k_matrix, read_png_depth, read_rgb, Discovery, Frame, Item, Options};
use crate::depth::resize::Intrinsics;
use crate::error::{Error, Result};
use image::RgbImage;

const EXPECTED: &str =
    "expected ScanNet SensReader exports: <scene>/color/<frame>.jpg, <scene>/depth/<frame>.png, <scene>/intrinsic/intrinsic_{color,depth}.txt";

pub fn discover(opts: &Options) -> Result<Discovery> {
    let root = &opts.root;
    let scenes = super::scenes(root, |dir| dir.join("color").is_dir())?;
    if scenes.is_empty() {
        return Err(Error::format(root, format!("no ScanNet scene found; {EXPECTED}")));
    }
    let mut d = Discovery::default();
    for (name, dir) in scenes {
        let intr = dir.join("intrinsic");
        let ks = read_k_matrix(&intr.join("intrinsic_depth.txt"))
            .and_then(|kd| Ok((kd, read_k_matrix(&intr.join("intrinsic_color.txt"))?)));
        let (k_depth, k_color) = match ks {
            Ok(k) => k,
            Err(e) => {
                d.failed.push((name.clone(), e));
                continue;
            }
        };
        for file in super::files_with(&dir.join("color"), &["jpg", "jpeg", "png"])? {
            let frame = super::stem(&file);
            d.items.push(Item {
                id: format!("{name}/{frame}"),
                rgb: dir.join("color").join(&file),
                depth: dir.join("depth").join(format!("{frame}.png")),
                k: Some(k_depth),
                k_color: Some(k_color),
                ..Item::default()
            });
        }
    }
    if d.items.is_empty() && d.failed.is_empty() {
        return Err(Error::format(
            root,
            format!("no ScanNet colour frames found; {EXPECTED}"),
        ));
    }
    Ok(d)
}

pub fn load(_opts: &Options, item: &Item) -> std::result::Result<Frame, String> {
    let depth = read_png_depth(&item.depth, 1000.0)?;
    let color = read_rgb(&item.rgb)?;
    let (kd, kc) = (
        item.k.expect("discovery sets k"),
        item.k_color.expect("discovery sets k_color"),
    );
    let rgb = warp_to_depth(&color, &kc, &kd, depth.width(), depth.height());
    Ok(Frame {
        rgb,
        depth,
        mask: None,
    })
}

/// Resamples `color` (camera `kc`) into a `width` x `height` image of camera `kd`.
pub fn warp_to_depth(
    color: &RgbImage,
    kc: &Intrinsics,
    kd: &Intrinsics,
    width: usize,
    height: usize,
) -> RgbImage {
    let (sw, sh) = (color.width() as usize, color.height() as usize);
    let src = color.as_raw();
    let axis = |d: usize, c_d: f64, f_d: f64, c_c: f64, f_c: f64, len: usize| {
        let s = (f_c * (d as f64 - c_d) / f_d + c_c).clamp(0.0, (len - 1) as f64);
        let s0 = (s.floor() as usize).min(len - 1);
        (s0, (s0 + 1).min(len - 1), (s - s0 as f64) as f32)
    };
    let xs: Vec<_> = (0..width)
        .map(|u| axis(u, kd.cx, kd.fx, kc.cx, kc.fx, sw))
        .collect();
    let mut out = vec![0u8; width * height * 3];
    for v in 0..height {
        let (y0, y1, fy) = axis(v, kd.cy, kd.fy, kc.cy, kc.fy, sh);
        for (u, &(x0, x1, fx)) in xs.iter().enumerate() {
            for c in 0..3 {
                let p = |yy: usize, xx: usize| src[(yy * sw + xx) * 3 + c] as f32;
                let top = p(y0, x0) * (1.0 - fx) + p(y0, x1) * fx;
                let bot = p(y1, x0) * (1.0 - fx) + p(y1, x1) * fx;
                out[(v * width + u) * 3 + c] = (top * (1.0 - fy) + bot * fy).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    RgbImage::from_raw(width as u32, height as u32, out).expect("sizes agree")
}
