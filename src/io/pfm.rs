//! Portable Float Map, grayscale (`Pf`). Rows are stored bottom to top; the
//! sign of the scale line gives the byte order (negative = little-endian).
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

pub fn read(path: &Path) -> Result<DepthMap> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |reason: &str| Error::format(path, format!("not a readable PFM: {reason}"));
    // Header: three whitespace-separated tokens, then exactly one whitespace byte.
    let mut pos = 0;
    let mut tokens = Vec::new();
    while tokens.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos || pos >= bytes.len() {
            return Err(bad("truncated header"));
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    pos += 1;
    match tokens[0].as_str() {
        "Pf" => {}
        "PF" => return Err(bad("colour PFM (PF); depth needs grayscale (Pf)")),
        _ => return Err(bad("missing Pf magic")),
    }
    let width: usize = tokens[1].parse().map_err(|_| bad("bad width"))?;
    let height: usize = tokens[2].parse().map_err(|_| bad("bad height"))?;
    let scale: f32 = tokens[3].parse().map_err(|_| bad("bad scale"))?;
    // Checked: a header claiming 2^32 x 2^32 must not wrap to a small size.
    let need = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(4))
        .ok_or_else(|| bad(&format!("{width}x{height} is too large")))?;
    let body = &bytes[pos..];
    if body.len() < need {
        return Err(bad(&format!(
            "truncated data: {width}x{height} needs {need} bytes, found {}",
            body.len()
        )));
    }
    let little = scale < 0.0;
    let mut data = vec![0f32; width * height];
    for (i, chunk) in body[..need].chunks_exact(4).enumerate() {
        let b = [chunk[0], chunk[1], chunk[2], chunk[3]];
        let v = if little {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        };
        let (file_row, col) = (i / width, i % width);
        data[(height - 1 - file_row) * width + col] = v;
    }
    DepthMap::new(width, height, data)
}

pub fn write<W: Write>(mut out: W, map: &DepthMap, scale: f32) -> std::io::Result<()> {
    write!(out, "Pf\n{} {}\n-1.0\n", map.width(), map.height())?;
    for r in (0..map.height()).rev() {
        for &v in map.row(r) {
            out.write_all(&(v * scale).to_le_bytes())?;
        }
    }
    Ok(())
}
