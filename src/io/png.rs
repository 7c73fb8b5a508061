//! 16-bit grayscale PNG depth (NYU, KITTI, ScanNet, ...): stored integers.
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

pub fn read_u16(path: &Path) -> Result<DepthMap> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .map_err(|e| Error::format(path, format!("not a readable PNG: {e}")))?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    match img {
        image::DynamicImage::ImageLuma16(buf) => {
            let data = buf.into_raw().into_iter().map(f32::from).collect();
            DepthMap::new(width, height, data)
        }
        other => Err(Error::format(
            path,
            format!(
                "expected a 16-bit single-channel depth PNG, found {:?}; 8-bit or colour PNGs are not depth maps",
                other.color()
            ),
        )),
    }
}

pub fn write_u16<W: Write>(out: W, map: &DepthMap, scale: f32) -> std::io::Result<()> {
    let raw: Vec<u16> = map.data().iter().map(|&m| to_u16(m, scale)).collect();
    let mut bytes = Vec::with_capacity(raw.len() * 2);
    for v in raw {
        bytes.extend_from_slice(&v.to_be_bytes());
    }
    let mut enc = png::Encoder::new(out, map.width() as u32, map.height() as u32);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let mut writer = enc.write_header().map_err(std::io::Error::other)?;
    writer.write_image_data(&bytes).map_err(std::io::Error::other)?;
    writer.finish().map_err(std::io::Error::other)
}

/// Metres to the stored integer: rounded, clamped, invalid -> 0.
pub fn to_u16(metres: f32, scale: f32) -> u16 {
    let v = (metres as f64 * scale as f64).round();
    if !v.is_finite() || v <= 0.0 {
        0
    } else if v >= 65535.0 {
        65535
    } else {
        v as u16
    }
}
