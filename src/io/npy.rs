//! NumPy `.npy`: float32 or float64, H x W (or H x W x 1), C or Fortran order.
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use npyz::WriterBuilder;
use std::io::Write;
use std::path::Path;

/// A 2-D float array as f64 (the golden answers are float64), with its shape.
pub fn read_npy_f64(path: &Path) -> Result<(Vec<usize>, Vec<f64>)> {
    read_npy_float(path).map(|(shape, values, _)| (shape, values))
}

/// [`read_npy_f64`], and whether the file stored float64 (true) or float32
/// (the values then widen exactly): for readers whose arithmetic follows the
/// stored dtype (the iBims-1 script's).
pub fn read_npy_float(path: &Path) -> Result<(Vec<usize>, Vec<f64>, bool)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    check_header(&bytes).map_err(|r| Error::format(path, format!("not a readable .npy: {r}")))?;
    let npy = npyz::NpyFile::new(&bytes[..])
        .map_err(|e| Error::format(path, format!("not a readable .npy: {e}")))?;
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    check_shape(&shape, bytes.len()).map_err(|r| Error::format(path, format!("not a readable .npy: {r}")))?;
    let fortran = npy.order() == npyz::Order::Fortran;
    let descr = npy.dtype().descr();
    let is_f64 = matches!(descr.as_str(), "'<f8'" | "'>f8'");
    let values: Vec<f64> = match descr.as_str() {
        "'<f4'" | "'>f4'" => npy
            .into_vec::<f32>()
            .map_err(|e| Error::format(path, format!("bad float32 data: {e}")))?
            .into_iter()
            .map(f64::from)
            .collect(),
        "'<f8'" | "'>f8'" => npy
            .into_vec::<f64>()
            .map_err(|e| Error::format(path, format!("bad float64 data: {e}")))?,
        other => {
            return Err(Error::format(
                path,
                format!("unsupported .npy dtype {other}: depth must be float32 or float64"),
            ))
        }
    };
    let values = if fortran && shape.len() >= 2 {
        // Fortran order: the first axis varies fastest. Transpose to row-major.
        let (h, w) = (shape[0], shape[1..].iter().product::<usize>());
        let mut out = vec![0.0; values.len()];
        for c in 0..w {
            for r in 0..h {
                out[r * w + c] = values[c * h + r];
            }
        }
        out
    } else {
        values
    };
    Ok((shape, values, is_f64))
}

/// What npyz takes on trust, checked first (found by fuzzing): the header
/// length (a v2 header claiming 4 GiB was allocated before it was read).
pub(crate) fn check_header(bytes: &[u8]) -> std::result::Result<(), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("no .npy magic (truncated or not a NumPy file)".into());
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("unsupported .npy version {v} (or truncated header)")),
    };
    if start + len > bytes.len() {
        return Err(format!(
            "the header claims {len} bytes, the file has {} after the preamble (truncated?)",
            bytes.len() - start
        ));
    }
    Ok(())
}

/// The shape's element count, checked: it must not wrap (2^32 x 2^32 = 0) and
/// must fit in the file at one byte an element at least.
pub(crate) fn check_shape(shape: &[usize], file_len: usize) -> std::result::Result<usize, String> {
    match shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)) {
        Some(n) if n <= file_len => Ok(n),
        _ => Err(format!(
            "shape {shape:?} holds more values than the {file_len}-byte file (truncated or damaged?)"
        )),
    }
}

pub fn read_depth(path: &Path) -> Result<DepthMap> {
    let (shape, values) = read_npy_f64(path)?;
    let (height, width) = match shape.as_slice() {
        [h, w] | [h, w, 1] | [1, h, w] => (*h, *w),
        _ => {
            return Err(Error::format(
                path,
                format!("a depth .npy must be H x W or H x W x 1, this one is {shape:?}"),
            ))
        }
    };
    let data = values.into_iter().map(|v| v as f32).collect();
    DepthMap::new(width, height, data).map_err(|e| Error::format(path, e.to_string()))
}

pub fn write_depth<W: Write>(out: W, map: &DepthMap, scale: f32) -> std::io::Result<()> {
    write_npy_f32(
        out,
        &[map.height(), map.width()],
        map.data().iter().map(|v| v * scale),
    )
}

/// Writes float32 values of any shape in C order.
pub fn write_npy_f32<W: Write>(
    out: W,
    shape: &[usize],
    values: impl IntoIterator<Item = f32>,
) -> std::io::Result<()> {
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&shape)
        .writer(out)
        .begin_nd()?;
    writer.extend(values)?;
    writer.finish()
}
