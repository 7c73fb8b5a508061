//! Depth map files: decoders and encoders chosen by extension.
//!
//! | extension | content | value in memory |
//! |---|---|---|
//! | `.png` | 16-bit grayscale, 0 = no measurement | value / scale (NYU 1000, KITTI 256) |
//! | `.exr` | float32 (or f16/u32) single channel | value / scale (scale 1 by default) |
//! | `.npy` | float32/float64, H x W or H x W x 1, C or Fortran order | value / scale |
//! | `.pfm` | `Pf` grayscale float32 | value / scale |
//!
//! Every reader names the file and the reason when it refuses one; none panics.
mod atomic;
mod exr;
mod npy;
mod pfm;
mod png;

pub use atomic::{write_atomically, AtomicFile};
pub use npy::{read_npy_f64, write_npy_f32};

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
        DepthFormat::Png => png::read_u16(path)?,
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
