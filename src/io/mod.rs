//! Depth map files: decoders and encoders chosen by extension.
//!
//! | extension | content | value in memory |
//! |---|---|---|
//! | `.png` | 16-bit grayscale, 0 = no measurement | value / scale (NYU 1000, KITTI 256) |
//! | `.exr` | float32 (or f16/u32) single channel | value / scale (scale 1 by default) |
//! | `.npy` | float32/float64, H x W or H x W x 1, C or Fortran order | value / scale |
//! | `.pfm` | `Pf` grayscale float32 | value / scale |
//!
//! Every reader names the file and the reason when it refuses one; none panics,
//! and none allocates for a size it has not checked against the file. Every
//! writer goes through [`write_atomically`] (a temporary file, then a rename).
//!
//! ```
//! use p3d_tools::io::{read_depth, write_depth, DepthScale};
//! use p3d_tools::DepthMap;
//!
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("depth.png");
//! let map = DepthMap::new(2, 1, vec![1.234, 0.0])?;
//! write_depth(&path, &map, DepthScale::png(1000.0))?; // uint16 millimetres, as NYU's files
//! let back = read_depth(&path, DepthScale::png(1000.0))?;
//! assert_eq!(back.data(), &[1.234, 0.0]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
mod atomic;
mod exr;
pub mod jpeg;
pub mod mat;
mod npy;
mod pfm;
mod png;
pub mod pnm;

pub use atomic::{remove_in_flight, write_atomically, AtomicFile};
pub(crate) use npy::{check_header as npy_check_header, check_shape as npy_check_shape};
pub use npy::{read_npy_f64, read_npy_float, write_npy_f32};
// NumPy archives (.npz, monodepth2's gt_depths.npz) and the restricted pickle
// reader for the object arrays inside them.
mod npz;
pub mod pickle;
pub use npz::{read_npz_array, read_npz_maps, write_npz_maps};
#[doc(hidden)]
pub use png::check_fast_path as check_png16_fast_path;
#[doc(hidden)]
pub use png::{decode_u16 as decode_png16, decode_with_png_crate as decode_png16_with_png_crate};

use crate::depth::DepthMap;
use crate::error::{Error, Result};
use std::path::Path;

/// The file formats depth maps come in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthFormat {
    Png,
    Exr,
    Npy,
    Pfm,
}

impl DepthFormat {
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        match ext.as_deref() {
            Some("png") => Ok(DepthFormat::Png),
            Some("exr") => Ok(DepthFormat::Exr),
            Some("npy") => Ok(DepthFormat::Npy),
            Some("pfm") => Ok(DepthFormat::Pfm),
            Some(other) => Err(Error::format(
                path,
                format!("unsupported depth file extension .{other} (expected .png, .exr, .npy or .pfm)"),
            )),
            None => Err(Error::format(
                path,
                "no file extension: cannot tell the depth format (.png, .exr, .npy or .pfm)",
            )),
        }
    }

    pub fn extension(self) -> &'static str {
        match self {
            DepthFormat::Png => "png",
            DepthFormat::Exr => "exr",
            DepthFormat::Npy => "npy",
            DepthFormat::Pfm => "pfm",
        }
    }

    /// Integer formats need a scale to mean metres; float formats hold metres.
    pub fn is_float(self) -> bool {
        self != DepthFormat::Png
    }
}

/// How stored values become metres: `metres = stored / scale`.
/// `png` applies to 16-bit PNGs, `float` to EXR/NPY/PFM files.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthScale {
    pub png: f32,
    pub float: f32,
}

impl DepthScale {
    pub fn png(png: f32) -> Self {
        DepthScale { png, float: 1.0 }
    }
    pub fn for_format(&self, format: DepthFormat) -> f32 {
        if format.is_float() {
            self.float
        } else {
            self.png
        }
    }
}

/// Reads one depth map in metres. The whole file is decoded once.
pub fn read_depth(path: &Path, scale: DepthScale) -> Result<DepthMap> {
    let format = DepthFormat::from_path(path)?;
    let scale = scale.for_format(format);
    let mut map = match format {
        // The PNG reader divides as it converts.
        DepthFormat::Png => return png::read_u16(path, scale),
        DepthFormat::Exr => exr::read(path)?,
        DepthFormat::Npy => npy::read_depth(path)?,
        DepthFormat::Pfm => pfm::read(path)?,
    };
    if scale != 1.0 {
        // Division (not multiplication by 1/scale) so values are bit-identical
        // to numpy's `png.astype(np.float32) / 1000.0` in the reference scripts.
        map.data_mut().iter_mut().for_each(|v| *v /= scale);
    }
    Ok(map)
}

/// Writes a depth map in metres atomically (temporary file + rename).
/// PNG stores `round(metres * scale)` clamped to 0..=65535, with non-finite
/// and negative values stored as 0 (= no measurement).
pub fn write_depth(path: &Path, map: &DepthMap, scale: DepthScale) -> Result<()> {
    let format = DepthFormat::from_path(path)?;
    let scale = scale.for_format(format);
    write_atomically(path, |file| match format {
        DepthFormat::Png => png::write_u16(file, map, scale),
        DepthFormat::Exr => exr::write(file, map, scale),
        DepthFormat::Npy => npy::write_depth(file, map, scale),
        DepthFormat::Pfm => pfm::write(file, map, scale),
    })
}

/// Writes stored 16-bit integers (`values`, row-major, `width * height` of them)
/// as a grayscale PNG, atomically: for outputs whose integers a reference script
/// computes itself (BTS's `uint16(depth * 1000)`), with no trip through metres.
pub fn write_png16(path: &Path, width: usize, height: usize, values: &[u16]) -> Result<()> {
    if values.len() != width * height {
        return Err(Error::format(
            path,
            format!("{} values for a {width}x{height} image", values.len()),
        ));
    }
    write_atomically(path, |file| png::write_u16_values(file, width, height, values))
}

/// Reads an 8-bit RGB image (PNG, JPEG; gray and RGBA are converted).
pub fn read_rgb(path: &Path) -> Result<image::RgbImage> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    jpeg::check_size(&bytes).map_err(|r| Error::format(path, format!("not a readable image: {r}")))?;
    let img = image::load_from_memory(&bytes)
        .map_err(|e| Error::format(path, format!("not a readable image: {e}")))?;
    Ok(img.into_rgb8())
}

/// Writes an RGB image atomically; the format follows the extension.
pub fn write_rgb(path: &Path, img: &image::RgbImage) -> Result<()> {
    let format = image::ImageFormat::from_path(path)
        .map_err(|_| Error::format(path, "unsupported image extension (use .png or .jpg)"))?;
    write_atomically(path, |f| img.write_to(f, format).map_err(std::io::Error::other))
}

/// An image file of either kind, as the resize and crop commands see it.
#[derive(Clone, Debug, PartialEq)]
pub enum Picture {
    Rgb(image::RgbImage),
    Depth(crate::depth::DepthMap),
}

/// Reads an RGB image or a depth map, deciding by content: 16-bit single-channel
/// PNGs and float files are depth, 8-bit images are RGB. One decode per file.
pub fn read_picture(path: &Path, scale: DepthScale) -> Result<Picture> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("npy" | "exr" | "pfm") => Ok(Picture::Depth(read_depth(path, scale)?)),
        Some("png") => {
            let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
            let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
                .map_err(|e| Error::format(path, format!("not a readable PNG: {e}")))?;
            match img {
                image::DynamicImage::ImageLuma16(buf) => {
                    let (w, h) = (buf.width() as usize, buf.height() as usize);
                    let data = buf.into_raw().into_iter().map(|v| v as f32 / scale.png).collect();
                    Ok(Picture::Depth(crate::depth::DepthMap::new(w, h, data)?))
                }
                other => Ok(Picture::Rgb(other.into_rgb8())),
            }
        }
        _ => Ok(Picture::Rgb(read_rgb(path)?)),
    }
}

pub fn write_picture(path: &Path, picture: &Picture, scale: DepthScale) -> Result<()> {
    match picture {
        Picture::Rgb(img) => write_rgb(path, img),
        Picture::Depth(map) => write_depth(path, map, scale),
    }
}

/// Files under `root` with one of `extensions` (lower case), relative and sorted.
/// `-` as a path: standard input or output, where a single stream makes sense.
pub fn is_stdio(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// The text of a list file, or of standard input for `-`.
pub fn read_text(path: &Path) -> Result<String> {
    if is_stdio(path) {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut std::io::stdin().lock(), &mut text)
            .map_err(|e| Error::io("<stdin>", e))?;
        Ok(text)
    } else {
        std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
    }
}

pub fn list_files(root: &Path, extensions: &[&str]) -> Result<Vec<std::path::PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![std::path::PathBuf::new()];
    while let Some(rel) = stack.pop() {
        let dir = root.join(&rel);
        for entry in std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))? {
            let entry = entry.map_err(|e| Error::io(&dir, e))?;
            let child = rel.join(entry.file_name());
            let name = entry.file_name().to_string_lossy().into_owned();
            if entry.path().is_dir() {
                stack.push(child);
            } else if !name.starts_with('.') {
                let ext = child
                    .extension()
                    .and_then(|e| e.to_str())
                    .map(|e| e.to_ascii_lowercase());
                if ext.is_some_and(|e| extensions.contains(&e.as_str())) {
                    out.push(child);
                }
            }
        }
    }
    out.sort();
    Ok(out)
}
