//! 16-bit grayscale PNG depth (NYU, KITTI, ScanNet, ...): stored integers.
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

mod fast;
mod filter;
mod wavefront;

/// The stored integers, each divided by `scale` (1 keeps them as they are):
/// one pass from the decoded bytes to metres.
pub fn read_u16(path: &Path, scale: f32) -> Result<DepthMap> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let (width, height, data) = decode_u16(&bytes, scale).map_err(|why| Error::format(path, why))?;
    DepthMap::new(width, height, data)
}

/// A 16-bit PNG in memory to `(width, height, value / scale)`: the fast path where it
/// applies, else the png crate (which names the error).
#[doc(hidden)]
pub fn decode_u16(bytes: &[u8], scale: f32) -> std::result::Result<(usize, usize, Vec<f32>), String> {
    match fast::decode(bytes, scale) {
        Some(decoded) => Ok(decoded),
        None => decode_with_png_crate(bytes, scale),
    }
}

/// Every PNG the fast path leaves: other formats get their error here. (Public,
/// hidden, for `examples/png_decode`, which times it against the fast path.)
#[doc(hidden)]
pub fn decode_with_png_crate(
    bytes: &[u8],
    scale: f32,
) -> std::result::Result<(usize, usize, Vec<f32>), String> {
    let bad = |e: png::DecodingError| format!("not a readable PNG: {e}");
    // The png crate directly, without conversions: the image crate's generic
    // path copies twice.
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder.read_info().map_err(bad)?;
    let info = reader.info();
    let (width, height) = (info.width as usize, info.height as usize);
    if (info.color_type, info.bit_depth) != (png::ColorType::Grayscale, png::BitDepth::Sixteen) {
        return Err(format!(
            "expected a 16-bit single-channel depth PNG, found {}-bit {:?}; 8-bit or colour PNGs are not depth maps",
            info.bit_depth as u8, info.color_type
        ));
    }
    // Row by row, each converted while it is in cache (an interlaced file
    // needs the whole frame). Division, as in the fast path.
    let convert = |bytes: &[u8], out: &mut Vec<f32>| {
        out.extend(
            bytes
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]) as f32 / scale),
        );
    };
    let mut data = Vec::with_capacity(width * height);
    if reader.info().interlaced {
        let mut buf = vec![0u8; width * height * 2];
        reader.next_frame(&mut buf).map_err(bad)?;
        convert(&buf, &mut data);
    } else {
        let mut row = vec![0u8; width * 2];
        while reader.read_row(&mut row).map_err(bad)?.is_some() {
            convert(&row, &mut data);
        }
        if data.len() != width * height {
            return Err("not a readable PNG: the image data ends early".into());
        }
    }
    Ok((width, height, data))
}

/// For the `png16` fuzz target: where the fast path decodes a file, the `png`
/// crate must decode it to the same bits. `Ok(true)`: the fast path decoded
/// it and agrees; `Ok(false)`: it left the file to the png crate.
#[doc(hidden)]
pub fn check_fast_path(bytes: &[u8]) -> std::result::Result<bool, String> {
    let Some((w, h, fast)) = fast::decode(bytes, 1.0) else {
        return Ok(false);
    };
    let (pw, ph, reference) = decode_with_png_crate(bytes, 1.0)
        .map_err(|why| format!("the fast path decoded a {w}x{h} file the png crate refuses: {why}"))?;
    if (pw, ph) != (w, h) {
        return Err(format!("size {w}x{h}, the png crate {pw}x{ph}"));
    }
    match fast
        .iter()
        .zip(&reference)
        .position(|(a, b)| a.to_bits() != b.to_bits())
    {
        Some(i) => Err(format!(
            "value {i} differs: {} vs the png crate's {}",
            fast[i], reference[i]
        )),
        None => Ok(true),
    }
}

pub fn write_u16<W: Write>(out: W, map: &DepthMap, scale: f32) -> std::io::Result<()> {
    let raw: Vec<u16> = map.data().iter().map(|&m| to_u16(m, scale)).collect();
    write_u16_values(out, map.width(), map.height(), &raw)
}

/// Stored integers as a 16-bit grayscale PNG.
pub fn write_u16_values<W: Write>(
    out: W,
    width: usize,
    height: usize,
    values: &[u16],
) -> std::io::Result<()> {
    let mut bytes = Vec::with_capacity(values.len() * 2);
    for v in values {
        bytes.extend_from_slice(&v.to_be_bytes());
    }
    let mut enc = png::Encoder::new(out, width as u32, height as u32);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    // fdeflate: a 640x480 NYU depth map in 1.3 ms instead of zlib level 6's
    // 10.7 ms, for 3.5% more bytes (150 173 against 145 094).
    enc.set_deflate_compression(png::DeflateCompression::FdeflateUltraFast);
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
