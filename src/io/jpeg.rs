//! Baseline JPEG the way OpenCV's `cv2.imwrite(path, img)` writes it, so that
//! files meant to replace a reference script's output decode to its pixels.
//!
//! OpenCV (4.x, the pip wheels included) encodes with libjpeg-turbo through the
//! libjpeg API: `jpeg_set_defaults`, `jpeg_set_quality(95)`, 4:2:0 chroma
//! subsampling, standard Huffman tables (no optimisation), baseline, a JFIF
//! header, and libjpeg's default DCT, the accurate integer one (`JDCT_ISLOW`).
//! The same library's TurboJPEG API gives that through `tjCompress2` with
//! `TJSAMP_420` and `TJFLAG_ACCURATEDCT`. The flag matters: without it
//! TurboJPEG 2.x switches to the fast, less accurate DCT below quality 96, and
//! the `turbojpeg` crate's `Compressor` passes no flags, hence the raw call here.
//!
//! TurboJPEG also reads `TJ_OPTIMIZE`, `TJ_ARITHMETIC` and `TJ_RESTART` from the
//! environment; set, they change the file (not what OpenCV would write).
use std::ffi::{c_int, c_uchar, c_ulong, CStr};
use turbojpeg::raw;

/// OpenCV's default `IMWRITE_JPEG_QUALITY`.
pub const OPENCV_QUALITY: i32 = 95;

/// MATLAB's `imwrite` default `Quality` for `.jpg` (libjpeg, baseline, 4:2:0),
/// which BTS's `sync` JPEGs were written at; Octave's GraphicsMagick writer uses
/// the same quality and subsampling. The encoders' bytes differ (Huffman tables,
/// JFIF density), the quantisation tables are libjpeg's at 75 in all three.
pub const MATLAB_QUALITY: i32 = 75;

/// A TurboJPEG compressor handle, destroyed on drop.
struct Handle(raw::tjhandle);

impl Drop for Handle {
    fn drop(&mut self) {
        // SAFETY: the handle came from tjInitCompress and is destroyed once.
        unsafe {
            raw::tjDestroy(self.0);
        }
    }
}

fn last_error(handle: raw::tjhandle) -> String {
    // SAFETY: tjGetErrorStr2 accepts a null handle (then the global error) and
    // returns a NUL-terminated string owned by the library.
    unsafe {
        let msg = raw::tjGetErrorStr2(handle);
        if msg.is_null() {
            "libturbojpeg reported an error without a message".to_string()
        } else {
            CStr::from_ptr(msg).to_string_lossy().into_owned()
        }
    }
}

/// Encodes an 8-bit RGB image (`width * height * 3` bytes, row-major) as
/// OpenCV's `cv2.imwrite` encodes the same pixels at `quality` (95 by default there).
pub fn encode_rgb_like_opencv(
    width: usize,
    height: usize,
    rgb: &[u8],
    quality: i32,
) -> std::io::Result<Vec<u8>> {
    let bad = |what: String| std::io::Error::other(format!("JPEG encoding: {what}"));
    if rgb.len() != width * height * 3 {
        return Err(bad(format!(
            "{} bytes for a {width}x{height} RGB image",
            rgb.len()
        )));
    }
    let (w, h) = match (c_int::try_from(width), c_int::try_from(height)) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => (w, h),
        _ => return Err(bad(format!("unsupported size {width}x{height}"))),
    };
    // SAFETY: no arguments; a null result is an error.
    let handle = unsafe { raw::tjInitCompress() };
    if handle.is_null() {
        return Err(bad(last_error(handle)));
    }
    let handle = Handle(handle);
    let mut buf: *mut c_uchar = std::ptr::null_mut();
    let mut len: c_ulong = 0;
    // SAFETY: `rgb` holds h rows of w RGB pixels (checked above), pitch 0 means
    // tightly packed; with a null `buf` the library allocates the output, which
    // is copied out and freed with tjFree below.
    let rc = unsafe {
        raw::tjCompress2(
            handle.0,
            rgb.as_ptr(),
            w,
            0,
            h,
            raw::TJPF_TJPF_RGB as c_int,
            &mut buf,
            &mut len,
            raw::TJSAMP_TJSAMP_420 as c_int,
            quality,
            raw::TJFLAG_ACCURATEDCT as c_int,
        )
    };
    let result = if rc != 0 || buf.is_null() {
        Err(bad(last_error(handle.0)))
    } else {
        // SAFETY: on success `buf` points to `len` bytes of JPEG.
        Ok(unsafe { std::slice::from_raw_parts(buf, len as usize) }.to_vec())
    };
    if !buf.is_null() {
        // SAFETY: allocated by tjCompress2, freed once.
        unsafe { raw::tjFree(buf) };
    }
    result
}

/// Pixels a JPEG may claim per byte it holds: a Huffman-coded 8 x 8 block
/// takes 2 bits at the very least (DC 0, EOB), so 256 pixels a byte is already
/// a blank grayscale image; with a floor so that small files always decode.
const PIXELS_PER_BYTE: u64 = 256;
const PIXELS_FLOOR: u64 = 1 << 22;

/// A JPEG whose frame header claims far more pixels than its bytes can code
/// is refused before decoding (found by fuzzing: a 676-byte file claiming
/// 24061 x 2051 pixels took the decoder seconds to fill with grey). Other
/// bytes (not a JPEG, no frame header) pass: the decoder judges them.
pub fn check_size(bytes: &[u8]) -> std::result::Result<(), String> {
    let Some((w, h)) = frame_size(bytes) else {
        return Ok(());
    };
    let pixels = u64::from(w) * u64::from(h);
    if pixels > (bytes.len() as u64 * PIXELS_PER_BYTE).max(PIXELS_FLOOR) {
        return Err(format!(
            "the JPEG header claims {w} x {h} pixels, more than a {}-byte file can code (truncated or damaged?)",
            bytes.len()
        ));
    }
    Ok(())
}

/// (width, height) from a JPEG's SOFn segment, if it has one before the scan.
fn frame_size(b: &[u8]) -> Option<(u16, u16)> {
    if !b.starts_with(&[0xFF, 0xD8]) {
        return None;
    }
    let mut p = 2;
    while p + 4 <= b.len() {
        if b[p] != 0xFF {
            return None;
        }
        let m = b[p + 1];
        if m == 0xFF {
            p += 1;
            continue;
        }
        if m == 0x01 || (0xD0..=0xD8).contains(&m) {
            p += 2;
            continue;
        }
        let len = u16::from_be_bytes([b[p + 2], b[p + 3]]) as usize;
        let is_sof = (0xC0..=0xCF).contains(&m) && !matches!(m, 0xC4 | 0xC8 | 0xCC);
        if is_sof && p + 9 <= b.len() {
            let h = u16::from_be_bytes([b[p + 5], b[p + 6]]);
            let w = u16::from_be_bytes([b[p + 7], b[p + 8]]);
            return Some((w, h));
        }
        if m == 0xDA {
            return None;
        }
        p += 2 + len;
    }
    None
}

/// Decodes a JPEG to 8-bit RGB with libjpeg-turbo (as `cv2.imread` does):
/// `(width, height, pixels)`.
pub fn decode_rgb(jpeg: &[u8]) -> std::io::Result<(usize, usize, Vec<u8>)> {
    check_size(jpeg).map_err(std::io::Error::other)?;
    let img = turbojpeg::decompress(jpeg, turbojpeg::PixelFormat::RGB)
        .map_err(|e| std::io::Error::other(format!("not a readable JPEG: {e}")))?;
    let (w, h, pitch) = (img.width, img.height, img.pitch);
    let mut data = Vec::with_capacity(w * h * 3);
    for row in img.pixels.chunks(pitch).take(h) {
        data.extend_from_slice(&row[..w * 3]);
    }
    Ok((w, h, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_close_and_sizes_are_checked() {
        let (w, h) = (37, 21);
        // A smooth image: JPEG keeps it within a few levels.
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let (x, y) = (i % w, i / w);
                [(40 + x * 3) as u8, (60 + y * 4) as u8, (100 + x + y) as u8]
            })
            .collect();
        let jpeg = encode_rgb_like_opencv(w, h, &rgb, OPENCV_QUALITY).unwrap();
        assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
        assert_eq!(&jpeg[6..11], b"JFIF\0");
        let (dw, dh, back) = decode_rgb(&jpeg).unwrap();
        assert_eq!((dw, dh), (w, h));
        let max = rgb.iter().zip(&back).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
        assert!(max <= 8, "{max}");
        assert!(encode_rgb_like_opencv(w, h, &rgb[1..], 95).is_err());
        assert!(decode_rgb(b"not a jpeg").is_err());
    }
}
