//! Back-projection of a depth map with its RGB image to a coloured point
//! cloud, and the binary PLY it is saved as (the 3-D view of reconstructions
//! in the P3Depth paper).
//!
//! Conventions:
//! - pinhole camera, pixel `(u, v)` = (column, row) with pixel *centres* at
//!   integer coordinates (the top-left pixel's centre is (0, 0); the
//!   convention of OpenCV and of the NYU/ScanNet intrinsics);
//! - `X = (u - cx) z / fx`, `Y = (v - cy) z / fy`, `Z = z`, in metres, in the
//!   camera frame x right, y down, z forward (OpenCV). Computed in f64 and
//!   stored as f32;
//! - a pixel becomes a point when its depth is finite, > 0 and (if a cap is
//!   given) <= the cap; with `stride` K only pixels whose row and column are
//!   multiples of K are considered (rows 0, K, 2K, ..., likewise columns);
//! - points are in row-major pixel order;
//! - RGB and depth must have the same size (an error otherwise, naming both
//!   files: resizing silently would need the intrinsics of the RGB too).
use crate::depth::resize::Intrinsics;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use image::RgbImage;
use std::io::Write;
use std::path::Path;

/// One coloured point, camera frame, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub rgb: [u8; 3],
}

/// Which pixels become points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Depths above this (metres) are left out.
    pub max_depth: Option<f32>,
    /// Every K-th row and column (1 = all pixels).
    pub stride: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            max_depth: None,
            stride: 1,
        }
    }
}

/// Back-projects every valid depth pixel (see the module docs), coloured by
/// the RGB pixel at the same place. `rgb` must have the depth's size.
pub fn back_project(depth: &DepthMap, rgb: &RgbImage, k: &Intrinsics, opts: &Options) -> Result<Vec<Point>> {
    if (rgb.width() as usize, rgb.height() as usize) != (depth.width(), depth.height()) {
        return Err(Error::Invalid(format!(
            "the RGB image is {}x{} (WxH) but the depth map is {}x{}",
            rgb.width(),
            rgb.height(),
            depth.width(),
            depth.height()
        )));
    }
    if !(k.fx.is_finite()
        && k.fy.is_finite()
        && k.fx != 0.0
        && k.fy != 0.0
        && k.cx.is_finite()
        && k.cy.is_finite())
    {
        return Err(Error::Invalid(format!(
            "intrinsics need finite, non-zero fx and fy and finite cx, cy; got {},{},{},{}",
            k.fx, k.fy, k.cx, k.cy
        )));
    }
    let stride = opts.stride.max(1);
    let mut points = Vec::new();
    for v in (0..depth.height()).step_by(stride) {
        let row = depth.row(v);
        for u in (0..depth.width()).step_by(stride) {
            let z = row[u];
            if !(z.is_finite() && z > 0.0) || opts.max_depth.is_some_and(|m| z > m) {
                continue;
            }
            let zf = z as f64;
            points.push(Point {
                x: ((u as f64 - k.cx) * zf / k.fx) as f32,
                y: ((v as f64 - k.cy) * zf / k.fy) as f32,
                z,
                rgb: rgb.get_pixel(u as u32, v as u32).0,
            });
        }
    }
    Ok(points)
}

/// Writes a binary little-endian PLY: `element vertex N` with float x, y, z
/// and uchar red, green, blue (15 bytes per vertex), readable by MeshLab,
/// CloudCompare, Open3D and PCL.
pub fn write_ply(out: &mut impl Write, points: &[Point]) -> std::io::Result<()> {
    write!(
        out,
        "ply\nformat binary_little_endian 1.0\n\
         comment p3d-tools pointcloud: metres, camera frame x right, y down, z forward\n\
         element vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         end_header\n",
        points.len()
    )?;
    let mut buf = Vec::with_capacity(points.len() * 15);
    for p in points {
        buf.extend_from_slice(&p.x.to_le_bytes());
        buf.extend_from_slice(&p.y.to_le_bytes());
        buf.extend_from_slice(&p.z.to_le_bytes());
        buf.extend_from_slice(&p.rgb);
    }
    out.write_all(&buf)
}

/// [`write_ply`] to a file, atomically (the file appears whole or not at all).
pub fn write_ply_file(path: &Path, points: &[Point]) -> Result<()> {
    crate::io::write_atomically(path, |f| write_ply(f, points))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pinhole_with_integer_pixel_centres() {
        let d = DepthMap::new(2, 2, vec![1.0, 0.0, 2.0, 4.0]).unwrap();
        let rgb = RgbImage::from_fn(2, 2, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let k = Intrinsics {
            fx: 2.0,
            fy: 4.0,
            cx: 1.0,
            cy: 0.0,
        };
        let p = back_project(&d, &rgb, &k, &Options::default()).unwrap();
        assert_eq!(p.len(), 3);
        assert_eq!((p[0].x, p[0].y, p[0].z, p[0].rgb), (-0.5, 0.0, 1.0, [0, 0, 7]));
        assert_eq!((p[2].x, p[2].y, p[2].z, p[2].rgb), (0.0, 1.0, 4.0, [1, 1, 7]));
        let capped = back_project(
            &d,
            &rgb,
            &k,
            &Options {
                max_depth: Some(2.0),
                stride: 1,
            },
        )
        .unwrap();
        assert_eq!(capped.len(), 2);
    }

    #[test]
    fn ply_header_and_size() {
        let mut out = Vec::new();
        let p = Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
            rgb: [1, 2, 3],
        };
        write_ply(&mut out, &[p, p]).unwrap();
        let text = String::from_utf8_lossy(&out);
        let end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text.contains("element vertex 2\n"));
        assert_eq!(out.len() - end, 30);
    }
}
