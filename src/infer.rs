//! What `p3d-tools infer` does around the network: the dataset framing of the
//! official test scripts (which part of the image goes in, where the output
//! goes), and the files the extra outputs are saved as. The network itself is
//! `p3d-core`, which knows nothing of datasets.
//!
//! The NYU framing: the Eigen crop goes in, and the network's output (here a
//! stand-in of the model's 428x560 output size for a 426x560 input) comes back
//! on the 480x640 canvas that `eval --dataset nyu` scores:
//!
//! ```
//! use p3d_tools::infer::Framing;
//! use p3d_tools::DepthMap;
//!
//! let placement = Framing::Nyu.placement(480, 640)?;
//! assert_eq!((placement.input.height(), placement.input.width()), (426, 560));
//! let output = DepthMap::new(560, 428, vec![3.0; 560 * 428])?;
//! let canvas = placement.place(&output)?;
//! assert_eq!(canvas.shape(), (480, 640));
//! assert_eq!((canvas.get(0, 0), canvas.get(100, 100)), (0.0, 3.0)); // 0: no prediction
//! # Ok::<(), p3d_tools::Error>(())
//! ```
use crate::depth::crop::{kb_window, Crop};
use crate::depth::{DepthMap, Rect};
use crate::error::{Error, Result};
use crate::io::{write_atomically, write_npy_f32};
use image::RgbImage;
use std::path::Path;

/// How an image is framed for the network, as the official test code does it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Framing {
    /// NYU test: the Eigen crop (41,45)-(601,471) of a 480x640 image goes in;
    /// the output is nearest-resized to 426x560 and pasted into a 480x640
    /// canvas (0 = no prediction outside the crop), ready for `eval --dataset nyu`.
    Nyu,
    /// KITTI test: the KITTI-benchmark crop (352x1216 at top = H-352,
    /// left = (W-1216)/2) goes in and comes out.
    Kitti,
    /// The whole image goes in; the output is nearest-resized to its size.
    None,
}

/// Where the network's output goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Placement {
    /// The window of the input image fed to the network.
    pub input: Rect,
    /// The size (h, w) the output is resized to, then pasted at `input` into a
    /// canvas of `canvas` (h, w).
    pub canvas: (usize, usize),
}

impl Framing {
    pub fn placement(self, height: usize, width: usize) -> Result<Placement> {
        let input = match self {
            Framing::Nyu => {
                if (height, width) != (480, 640) {
                    return Err(Error::Invalid(format!(
                        "--dataset nyu expects 480x640 NYU images, got {height}x{width} \
                         (use --dataset none to feed an image as it is)"
                    )));
                }
                Crop::EigenNyu.rect(height, width)?
            }
            Framing::Kitti => kb_window(height, width)?,
            Framing::None => Rect::full(height, width),
        };
        let canvas = match self {
            Framing::Kitti => (input.height(), input.width()),
            _ => (height, width),
        };
        Ok(Placement { input, canvas })
    }

    /// The PNG scale of the dataset's depth files.
    pub fn png_scale(self) -> f32 {
        match self {
            Framing::Kitti => 256.0,
            _ => 1000.0,
        }
    }

    /// MAX_DEPTH of the released models (NYU 10 m, KITTI 80 m).
    pub fn max_depth(self) -> f64 {
        match self {
            Framing::Kitti => 80.0,
            _ => 10.0,
        }
    }
}

/// PyTorch's legacy `nearest` (`F.interpolate(mode='nearest')`), which the
/// official test code uses to bring the output to the crop size.
pub fn resize_nearest_legacy(map: &DepthMap, height: usize, width: usize) -> DepthMap {
    let cols: Vec<usize> = (0..width)
        .map(|x| p3d_core::ops::nearest_source_index(x, map.width(), width))
        .collect();
    let mut data = Vec::with_capacity(width * height);
    for y in 0..height {
        let row = map.row(p3d_core::ops::nearest_source_index(y, map.height(), height));
        data.extend(cols.iter().map(|&c| row[c]));
    }
    DepthMap::new(width, height, data).expect("sizes agree")
}

impl Placement {
    /// The network output (at its own size) placed as the framing requires.
    pub fn place(&self, output: &DepthMap) -> Result<DepthMap> {
        let fitted = resize_nearest_legacy(output, self.input.height(), self.input.width());
        if self.canvas == (self.input.height(), self.input.width()) {
            return Ok(fitted);
        }
        fitted.paste_into(self.canvas.0, self.canvas.1, self.input.top, self.input.left)
    }

    pub fn cut(&self, rgb: &RgbImage) -> Result<RgbImage> {
        crate::depth::resize::crop_rgb(rgb, self.input)
    }
}

/// Colour-wheel picture of an offset field (x, y in normalised grid units):
/// hue = direction, saturation = length relative to `max_len`.
pub fn offsets_to_rgb(dx: &[f32], dy: &[f32], width: usize, height: usize, max_len: f32) -> RgbImage {
    let mut out = RgbImage::new(width as u32, height as u32);
    for (i, px) in out.pixels_mut().enumerate() {
        let (x, y) = (dx[i], dy[i]);
        let len = ((x * x + y * y).sqrt() / max_len).min(1.0);
        let hue = (y.atan2(x) / std::f32::consts::TAU).rem_euclid(1.0) * 6.0;
        *px = image::Rgb(hsv_to_rgb(hue, len, 1.0));
    }
    out
}

/// HSV with hue in [0, 6) sectors, s and v in [0, 1].
fn hsv_to_rgb(h: f32, s: f32, v: f32) -> [u8; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r, g, b].map(|u| ((u + m) * 255.0).round() as u8)
}

/// A [0, 1] map as an 8-bit gray PNG (written atomically).
pub fn write_unit_png(path: &Path, values: &[f32], width: usize, height: usize) -> Result<()> {
    let bytes: Vec<u8> = values
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    let img = image::GrayImage::from_raw(width as u32, height as u32, bytes)
        .ok_or_else(|| Error::Invalid("map size does not match its values".into()))?;
    write_atomically(path, |f| {
        img.write_to(f, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
}

/// Channels interleaved as an H x W x C float32 `.npy` (written atomically).
pub fn write_channels_npy(path: &Path, channels: &[&[f32]], width: usize, height: usize) -> Result<()> {
    let c = channels.len();
    let values = (0..width * height).flat_map(|i| channels.iter().map(move |ch| ch[i]));
    write_atomically(path, |f| write_npy_f32(f, &[height, width, c], values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nyu_placement_pastes_into_the_eigen_window() {
        let p = Framing::Nyu.placement(480, 640).unwrap();
        assert_eq!(
            p.input,
            Rect {
                top: 45,
                bottom: 471,
                left: 41,
                right: 601
            }
        );
        // The network gives 428x560 for a 426x560 input.
        let out = DepthMap::new(560, 428, (0..560 * 428).map(|i| 1.0 + (i / 560) as f32).collect()).unwrap();
        let placed = p.place(&out).unwrap();
        assert_eq!(placed.shape(), (480, 640));
        assert_eq!(placed.get(44, 100), 0.0);
        assert_eq!(placed.get(45, 41), 1.0);
        assert_eq!(
            placed.get(470, 600),
            out.get(p3d_core::ops::nearest_source_index(425, 428, 426), 559)
        );
        assert_eq!(placed.get(471, 600), 0.0);
        assert!(Framing::Nyu.placement(240, 320).is_err());
    }

    #[test]
    fn kitti_and_none_placements() {
        let p = Framing::Kitti.placement(375, 1242).unwrap();
        assert_eq!((p.input.top, p.input.left, p.canvas), (23, 13, (352, 1216)));
        assert!(Framing::Kitti.placement(300, 1242).is_err());
        let p = Framing::None.placement(106, 140).unwrap();
        let out = DepthMap::new(140, 108, vec![2.0; 140 * 108]).unwrap();
        assert_eq!(p.place(&out).unwrap().shape(), (106, 140));
    }

    #[test]
    fn colour_wheel_directions() {
        let img = offsets_to_rgb(&[0.1, 0.0, 0.0], &[0.0, 0.1, 0.0], 3, 1, 0.1);
        assert_eq!(img.get_pixel(0, 0).0, [255, 0, 0]); // +x: red
        assert_eq!(img.get_pixel(2, 0).0, [255, 255, 255]); // no offset: white
    }
}
