//! The fast path for the files an evaluation reads by the thousand: plain
//! (non-interlaced) 16-bit grayscale PNGs. The whole zlib stream is inflated
//! at once by libdeflate, and the rows are unfiltered by a wavefront that works
//! on up to fifteen rows at a time (`wavefront.rs`), since PNG's Paeth and Average
//! filters chain every byte to the one before it and a row-by-row decoder
//! waits on that chain. Together they decode an NYU ground-truth frame in
//! half the `png` crate's time (BENCHMARKS.md; a prediction, which is
//! inflate-bound, in 85-95% of it).
//!
//! The fast path is strict: anything it does not handle in exactly the way
//! the `png` crate does (interlacing, other pixel formats, an APNG or text
//! chunk, a checksum or length the crate would refuse, a size over the
//! crate's memory limit) makes it return `None`, and the caller decodes the
//! file with the `png` crate, which then gives the result or names the error.
use super::filter::unfilter_in_place;
use super::wavefront;
use std::borrow::Cow;

/// The `png` crate's default memory limit: above it the crate refuses the
/// file, so the fast path leaves such files to it to keep the same answer.
const PNG_CRATE_LIMIT: usize = 64 * 1024 * 1024;
/// Deflate cannot expand data more than 1032 times: an image larger than
/// that for its compressed size is truncated, and is not allocated for.
const MAX_DEFLATE_RATIO: usize = 1032;

/// The image data of a plain 16-bit grayscale PNG, before inflating.
struct Gray16<'a> {
    width: usize,
    height: usize,
    zlib: Cow<'a, [u8]>,
}

/// Decodes a plain 16-bit grayscale PNG into `(width, height, value / scale)`,
/// or `None` when the file is one to leave to the `png` crate.
pub(super) fn decode(bytes: &[u8], scale: f32) -> Option<(usize, usize, Vec<f32>)> {
    decode_with(bytes, scale, Unfilter::Wavefront)
}

/// Which unfiltering `decode_with` uses (the tests take both).
#[derive(Clone, Copy, PartialEq)]
enum Unfilter {
    /// The wavefront where the CPU has AVX2, else row by row.
    Wavefront,
    RowByRow,
}

fn decode_with(bytes: &[u8], scale: f32, unfilter: Unfilter) -> Option<(usize, usize, Vec<f32>)> {
    let png = walk_chunks(bytes)?;
    let (width, height) = (png.width, png.height);
    let line = width.checked_mul(2)?.checked_add(1)?;
    let len = line.checked_mul(height)?;
    if len > PNG_CRATE_LIMIT || len > png.zlib.len().saturating_mul(MAX_DEFLATE_RATIO) {
        return None;
    }
    let mut raw = vec![0u8; len];
    let inflated = libdeflater::Decompressor::new()
        .zlib_decompress(&png.zlib, &mut raw)
        .ok()?;
    if inflated != len || (0..height).any(|r| raw[r * line] > 4) {
        return None;
    }
    let mut data = Vec::with_capacity(width * height);
    // Division (not multiplication by 1/scale) so values are bit-identical
    // to numpy's `png.astype(np.float32) / 1000.0` in the reference scripts.
    let mut emit = |row: &[u8]| {
        data.extend(
            row.chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]) as f32 / scale),
        )
    };
    if unfilter == Unfilter::RowByRow || !wavefront::unfilter(&raw, width, height, &mut emit) {
        unfilter_in_place(&mut raw, width, height);
        raw.chunks_exact(line).for_each(|row| emit(&row[1..]));
    }
    Some((width, height, data))
}

/// Checks the chunk sequence as the `png` crate does and gathers the IDAT
/// data; `None` for anything else.
fn walk_chunks(bytes: &[u8]) -> Option<Gray16<'_>> {
    const SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
    let rest = bytes.strip_prefix(SIGNATURE)?;
    let mut pos = 0;
    let mut size = None;
    let mut parts: Vec<&[u8]> = Vec::new();
    let mut idat_ended = false;
    loop {
        let header = rest.get(pos..pos + 8)?;
        let len = u32::from_be_bytes(header[..4].try_into().unwrap()) as usize;
        let kind: [u8; 4] = header[4..].try_into().unwrap();
        if len > i32::MAX as usize || !kind.iter().all(u8::is_ascii_alphabetic) {
            return None;
        }
        let body = rest.get(pos + 8..pos + 8 + len)?;
        let stored_crc = u32::from_be_bytes(rest.get(pos + 8 + len..pos + 12 + len)?.try_into().unwrap());
        let critical = kind[0].is_ascii_uppercase();
        // The crate skips an ancillary chunk whose checksum fails, and refuses
        // a critical one.
        let crc_ok = critical.then(|| libdeflater::crc32(&rest[pos + 4..pos + 8 + len]) == stored_crc);
        match &kind {
            b"IHDR" if pos == 0 && len == 13 && crc_ok == Some(true) => size = Some(parse_ihdr(body)?),
            b"IDAT" if size.is_some() && !idat_ended && crc_ok == Some(true) => parts.push(body),
            b"IEND" if !parts.is_empty() => break,
            // Chunks the crate interprets in ways that can fail (APNG, text
            // and profile limits) or that change the meaning of the data.
            b"acTL" | b"fcTL" | b"fdAT" | b"iCCP" | b"zTXt" | b"iTXt" | b"tEXt" | b"eXIf" => return None,
            _ if !critical && size.is_some() => idat_ended |= !parts.is_empty(),
            _ => return None,
        }
        pos += 12 + len;
    }
    let (width, height) = size?;
    let zlib = match parts.as_slice() {
        [one] => Cow::Borrowed(*one),
        many => Cow::Owned(many.concat()),
    };
    Some(Gray16 { width, height, zlib })
}

/// `(width, height)` of a non-interlaced 16-bit grayscale IHDR.
fn parse_ihdr(body: &[u8]) -> Option<(usize, usize)> {
    let width = u32::from_be_bytes(body[0..4].try_into().unwrap());
    let height = u32::from_be_bytes(body[4..8].try_into().unwrap());
    let valid = |n: u32| n > 0 && n <= i32::MAX as u32;
    // bit depth 16, colour type 0 (gray), compression 0, filter 0, no interlace.
    (valid(width) && valid(height) && body[8..13] == [16, 0, 0, 0, 0])
        .then_some((width as usize, height as usize))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic byte stream (xorshift), so failures reproduce.
    fn bytes(seed: u64, n: usize) -> Vec<u8> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 24) as u8
            })
            .collect()
    }

    /// Inflated data with every row's filter type drawn from 0..=4.
    fn random_raw(seed: u64, width: usize, height: usize) -> Vec<u8> {
        let line = 2 * width + 1;
        let mut raw = bytes(seed, line * height);
        for r in 0..height {
            raw[r * line] %= 5;
        }
        raw
    }

    fn wavefront_rows(raw: &[u8], width: usize, height: usize) -> Option<Vec<u8>> {
        let mut out = Vec::new();
        wavefront::unfilter(raw, width, height, &mut |row: &[u8]| out.extend_from_slice(row)).then_some(out)
    }

    #[test]
    fn the_wavefront_unfilters_exactly_as_row_by_row() {
        if !wavefront::available() {
            eprintln!("no AVX2 on this CPU: only the row-by-row unfilter is used here");
            return;
        }
        // Widths around the 8-pixel blocks and heights around the 7- and 15-row bands,
        // and the NYU and KITTI sizes.
        for (k, &(width, height)) in [
            (1, 1),
            (1, 9),
            (2, 7),
            (3, 8),
            (7, 6),
            (8, 14),
            (9, 15),
            (15, 1),
            (16, 2),
            (17, 29),
            (64, 7),
            (5, 16),
            (23, 31),
            (640, 48),
            (1242, 22),
        ]
        .iter()
        .enumerate()
        {
            for seed in 0..5 {
                let mut raw = random_raw(k as u64 * 100 + seed, width, height);
                if seed == 4 {
                    // All Paeth: every band is a full one of two registers.
                    (0..height).for_each(|r| raw[r * (2 * width + 1)] = 4);
                }
                let mut expected = raw.clone();
                unfilter_in_place(&mut expected, width, height);
                let expected: Vec<u8> = expected
                    .chunks_exact(2 * width + 1)
                    .flat_map(|r| r[1..].to_vec())
                    .collect();
                assert_eq!(
                    wavefront_rows(&raw, width, height).unwrap(),
                    expected,
                    "{width}x{height}, seed {seed}"
                );
            }
        }
    }

    /// A PNG file around given inflated data (any filter bytes).
    fn png_from_raw(width: usize, height: usize, raw: &[u8]) -> Vec<u8> {
        let mut file = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut chunk = |kind: &[u8], body: &[u8]| {
            file.extend_from_slice(&(body.len() as u32).to_be_bytes());
            let start = file.len();
            file.extend_from_slice(kind);
            file.extend_from_slice(body);
            let crc = libdeflater::crc32(&file[start..]);
            file.extend_from_slice(&crc.to_be_bytes());
        };
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&(width as u32).to_be_bytes());
        ihdr.extend_from_slice(&(height as u32).to_be_bytes());
        ihdr.extend_from_slice(&[16, 0, 0, 0, 0]);
        chunk(b"IHDR", &ihdr);
        let mut zlib = libdeflater::Compressor::new(libdeflater::CompressionLvl::default());
        let mut compressed = vec![0; zlib.zlib_compress_bound(raw.len())];
        let n = zlib.zlib_compress(raw, &mut compressed).unwrap();
        chunk(b"IDAT", &compressed[..n]);
        chunk(b"IEND", &[]);
        file
    }

    #[test]
    fn random_filter_mixes_decode_as_the_png_crate_decodes_them() {
        // The png crate as the oracle of the whole path: rows of every filter
        // type in random order, so bands, their trailing rows and single rows
        // all occur; and a run of Paeth rows, the wavefront's best case.
        for (k, &(width, height)) in [(1, 5), (4, 9), (13, 30), (640, 40), (1242, 16)]
            .iter()
            .enumerate()
        {
            for seed in 0..3 {
                let mut raw = random_raw(1000 + k as u64 * 10 + seed, width, height);
                if seed == 2 {
                    (0..height).for_each(|r| raw[r * (2 * width + 1)] = 4);
                }
                let file = png_from_raw(width, height, &raw);
                let (_, _, reference) = super::super::decode_with_png_crate(&file, 1.0).unwrap();
                for how in [Unfilter::Wavefront, Unfilter::RowByRow] {
                    let (_, _, fast) = decode_with(&file, 1.0, how).expect("the fast path decodes it");
                    assert!(fast == reference, "{width}x{height}, seed {seed}: values differ");
                }
            }
        }
    }

    fn encode(
        width: u32,
        height: u32,
        samples: &[u16],
        filter: png::Filter,
        chunk: Option<usize>,
    ) -> Vec<u8> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        enc.set_filter(filter);
        let mut w = enc.write_header().unwrap();
        let data: Vec<u8> = samples.iter().flat_map(|v| v.to_be_bytes()).collect();
        match chunk {
            None => w.write_image_data(&data).unwrap(),
            Some(n) => {
                let mut s = w.stream_writer_with_size(n).unwrap();
                std::io::Write::write_all(&mut s, &data).unwrap();
                s.finish().unwrap();
            }
        }
        drop(w);
        out
    }

    /// A smooth depth-like field with holes, so that every filter is chosen.
    fn depth_like(width: usize, height: usize, seed: u64) -> Vec<u16> {
        let noise = bytes(seed, width * height);
        (0..width * height)
            .map(|i| {
                let (x, y) = ((i % width) as f64, (i / width) as f64);
                if noise[i] < 20 {
                    0
                } else {
                    (3000.0 + 900.0 * (x / 37.0).sin() + 40.0 * y + noise[i] as f64 / 8.0) as u16
                }
            })
            .collect()
    }

    #[test]
    fn the_fast_path_decodes_what_the_png_crate_decodes() {
        for (k, &(width, height)) in [(1, 1), (5, 3), (33, 17), (640, 480), (1242, 375)]
            .iter()
            .enumerate()
        {
            let samples = depth_like(width, height, k as u64);
            for filter in [
                png::Filter::NoFilter,
                png::Filter::Sub,
                png::Filter::Up,
                png::Filter::Avg,
                png::Filter::Paeth,
                png::Filter::Adaptive,
            ] {
                for chunk in [None, Some(1000)] {
                    let file = encode(width as u32, height as u32, &samples, filter, chunk);
                    let (w, h, fast) = decode(&file, 1000.0)
                        .unwrap_or_else(|| panic!("{width}x{height} {filter:?}: fast path refused"));
                    let (_, _, reference) = super::super::decode_with_png_crate(&file, 1000.0).unwrap();
                    assert_eq!((w, h), (width, height));
                    assert_eq!(fast.len(), reference.len());
                    let same = fast
                        .iter()
                        .zip(&reference)
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "{width}x{height} {filter:?} chunk {chunk:?}: values differ");
                }
            }
        }
    }

    /// The file with every chunk's CRC recomputed, so a test reaches past them.
    fn with_checksums_fixed(mut file: Vec<u8>) -> Vec<u8> {
        let mut pos = 8;
        while pos + 12 <= file.len() {
            let len = u32::from_be_bytes(file[pos..pos + 4].try_into().unwrap()) as usize;
            let crc = libdeflater::crc32(&file[pos + 4..pos + 8 + len]);
            file[pos + 8 + len..pos + 12 + len].copy_from_slice(&crc.to_be_bytes());
            pos += 12 + len;
        }
        file
    }

    #[test]
    fn files_the_fast_path_leaves_to_the_png_crate() {
        let samples = depth_like(9, 4, 7);
        let good = encode(9, 4, &samples, png::Filter::Paeth, None);
        assert!(decode(&good, 1.0).is_some());
        // A corrupt IDAT checksum, a truncated file, an 8-bit file, an
        // interlaced one and a broken zlib stream.
        let idat = good.windows(4).position(|w| w == b"IDAT").unwrap();
        let mut crc = good.clone();
        let idat_len = u32::from_be_bytes(good[idat - 4..idat].try_into().unwrap()) as usize;
        crc[idat + 4 + idat_len] ^= 1;
        let mut zlib = good.clone();
        zlib[idat + 4] ^= 0xff;
        let mut eight = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut eight, 2, 2);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            enc.write_header()
                .unwrap()
                .write_image_data(&[1, 2, 3, 4])
                .unwrap();
        }
        let mut interlaced = good.clone();
        interlaced[8 + 8 + 12] = 1;
        let interlaced = with_checksums_fixed(interlaced);
        let zlib = with_checksums_fixed(zlib);
        for (name, file) in [
            ("bad IDAT crc", &crc[..]),
            ("truncated", &good[..good.len() - 20]),
            ("8-bit", &eight[..]),
            ("interlaced", &interlaced[..]),
            ("broken zlib header", &zlib[..]),
        ] {
            assert!(
                decode(file, 1.0).is_none(),
                "{name}: the fast path should refuse it"
            );
        }
    }
}
