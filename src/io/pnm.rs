//! Binary PGM (`P5`) and PPM (`P6`) images, as the Kinect dumps of NYU Depth v2's
//! raw set store them: `d-*.pgm` (16-bit disparities) and `r-*.ppm` (8-bit RGB).
//!
//! The header is the Netpbm one (magic, width, height, maxval, each separated by
//! whitespace, `#` comments allowed, then exactly one whitespace byte before the
//! samples). The NYU dumps write it on one line, `P5 640 480 65535\n`.
//!
//! Byte order is the caller's choice, because the dumps break the standard:
//! Netpbm says 16-bit samples are big-endian, and libfreenect's recorder wrote
//! them little-endian. MATLAB's `imread` follows the standard and BTS's script
//! undoes it with `swapbytes`, so the values the toolbox works on are the
//! little-endian reading ([`ByteOrder::Little`]).
//!
//! Sizes are checked before anything is allocated: the header's width x height x
//! channels x bytes must fit in the bytes that follow it, and under a ceiling.

/// How 16-bit samples are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ByteOrder {
    /// The Netpbm standard.
    Big,
    /// The NYU Kinect dumps (see the module comment).
    Little,
}

/// A decoded image: row-major samples, `channels` interleaved.
#[derive(Clone, Debug, PartialEq)]
pub struct Pnm<T> {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub maxval: u32,
    pub samples: Vec<T>,
}

/// The largest image the readers accept (a 640x480 dump is 0.3 Mpx).
pub const MAX_PIXELS: usize = 1 << 26;

/// A parsed header and where its samples start.
struct Header {
    channels: usize,
    width: usize,
    height: usize,
    maxval: u32,
    data_start: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header, String> {
    let channels = match bytes.get(..2) {
        Some(b"P5") => 1,
        Some(b"P6") => 3,
        _ => return Err("not a binary PGM/PPM file (it does not start with P5 or P6)".into()),
    };
    let mut pos = 2;
    let mut fields = [0u64; 3];
    for (k, field) in fields.iter_mut().enumerate() {
        // Whitespace and comments before each field; at least one separator.
        let start = pos;
        loop {
            match bytes.get(pos) {
                Some(b) if b.is_ascii_whitespace() => pos += 1,
                Some(b'#') => {
                    while bytes.get(pos).is_some_and(|&b| b != b'\n' && b != b'\r') {
                        pos += 1;
                    }
                }
                _ => break,
            }
        }
        let name = ["width", "height", "maxval"][k];
        if pos == start {
            return Err(format!("malformed header: no separator before the {name}"));
        }
        let digits = bytes[pos..].iter().take_while(|b| b.is_ascii_digit()).count();
        if digits == 0 {
            return Err(format!("malformed header: the {name} is not a number"));
        }
        if digits > 9 {
            return Err(format!("malformed header: the {name} is too large"));
        }
        *field = std::str::from_utf8(&bytes[pos..pos + digits])
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| format!("malformed header: the {name} is not a number"))?;
        pos += digits;
    }
    // Exactly one whitespace byte ends the header.
    if !bytes.get(pos).is_some_and(|b| b.is_ascii_whitespace()) {
        return Err("malformed header: no whitespace after the maxval".into());
    }
    let [width, height, maxval] = fields;
    if width == 0 || height == 0 {
        return Err(format!("the header gives an empty image ({width}x{height})"));
    }
    if maxval == 0 || maxval > 65535 {
        return Err(format!("the header's maxval {maxval} is outside 1..65535"));
    }
    if width.saturating_mul(height) > MAX_PIXELS as u64 {
        return Err(format!(
            "the header gives {width}x{height} pixels, more than this reader takes"
        ));
    }
    Ok(Header {
        channels,
        width: width as usize,
        height: height as usize,
        maxval: maxval as u32,
        data_start: pos + 1,
    })
}

/// The samples' bytes, checked against the header (a shorter file is truncated;
/// bytes after the image are allowed, as Netpbm allows several images a file).
fn sample_bytes<'a>(bytes: &'a [u8], h: &Header, per_sample: usize) -> Result<&'a [u8], String> {
    let need = h.width * h.height * h.channels * per_sample;
    let have = bytes.len() - h.data_start.min(bytes.len());
    if have < need {
        return Err(format!(
            "truncated: the header says {}x{} x {} channel(s) x {per_sample} byte(s) = {need} bytes of samples, \
             the file has {have}",
            h.width, h.height, h.channels
        ));
    }
    Ok(&bytes[h.data_start..h.data_start + need])
}

/// A 16-bit PGM (maxval > 255) in the given byte order.
pub fn decode_pgm16(bytes: &[u8], order: ByteOrder) -> Result<Pnm<u16>, String> {
    let h = parse_header(bytes)?;
    if h.channels != 1 {
        return Err("expected a grayscale PGM (P5), found a PPM (P6)".into());
    }
    if h.maxval < 256 {
        return Err(format!(
            "expected 16-bit samples (maxval > 255), the header's maxval is {}",
            h.maxval
        ));
    }
    let data = sample_bytes(bytes, &h, 2)?;
    let samples = data
        .chunks_exact(2)
        .map(|b| match order {
            ByteOrder::Big => u16::from_be_bytes([b[0], b[1]]),
            ByteOrder::Little => u16::from_le_bytes([b[0], b[1]]),
        })
        .collect();
    Ok(Pnm {
        width: h.width,
        height: h.height,
        channels: 1,
        maxval: h.maxval,
        samples,
    })
}

/// An 8-bit PPM (maxval <= 255), RGB interleaved.
pub fn decode_ppm8(bytes: &[u8]) -> Result<Pnm<u8>, String> {
    let h = parse_header(bytes)?;
    if h.channels != 3 {
        return Err("expected a colour PPM (P6), found a PGM (P5)".into());
    }
    if h.maxval > 255 {
        return Err(format!(
            "expected 8-bit samples (maxval <= 255), the header's maxval is {}",
            h.maxval
        ));
    }
    let data = sample_bytes(bytes, &h, 1)?;
    Ok(Pnm {
        width: h.width,
        height: h.height,
        channels: 3,
        maxval: h.maxval,
        samples: data.to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_nyu_dump_headers_in_either_byte_order() {
        let mut pgm = b"P5 2 1 65535\n".to_vec();
        pgm.extend_from_slice(&[0xff, 0x07, 0x01, 0x02]);
        let le = decode_pgm16(&pgm, ByteOrder::Little).unwrap();
        assert_eq!(
            (le.width, le.height, le.samples.clone()),
            (2, 1, vec![2047, 0x0201])
        );
        let be = decode_pgm16(&pgm, ByteOrder::Big).unwrap();
        assert_eq!(be.samples, vec![0xff07, 0x0102]);
        let ppm = b"P6\n# a comment\n1 1\n255\n\x01\x02\x03";
        assert_eq!(decode_ppm8(ppm).unwrap().samples, vec![1, 2, 3]);
    }

    #[test]
    fn refuses_what_it_cannot_read() {
        let err = |b: &[u8]| decode_pgm16(b, ByteOrder::Little).unwrap_err();
        assert!(err(b"P5 640 480 65535\n\x00\x00").contains("truncated"));
        assert!(err(b"P6 1 1 255\n\x00\x00\x00").contains("PPM"));
        assert!(err(b"P5 1 1 255\n\x00").contains("16-bit"));
        assert!(err(b"P5 99999999 99999999 65535\n").contains("more than"));
        assert!(err(b"P5 1 1 70000\n\x00\x00").contains("maxval"));
        assert!(err(b"GIF89a").contains("P5"));
        assert!(err(b"P5 1 1 65535").contains("whitespace"));
        assert!(decode_ppm8(b"P6 1 1 65535\n\x00\x00\x00\x00\x00\x00")
            .unwrap_err()
            .contains("8-bit"));
    }
}
