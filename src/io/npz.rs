//! NumPy `.npz` (a zip of `.npy` members): the reader of `gt_depths.npz`
//! (monodepth2's `export_gt_depth.py`, `np.savez_compressed(..., data=...)`)
//! and its writer.
//!
//! `data` is a float32 (N, H, W) array when every map has one size, and a 1-D
//! *object* array of float32 (H, W) arrays (a pickle inside the `.npy`) when
//! they differ; both are read, the pickle by [`super::pickle`], which accepts
//! numpy arrays of numeric dtypes and nothing else. Sizes are checked before
//! anything is allocated: a member's declared size against its compressed
//! size (deflate packs at most 1032:1) and a ceiling, the `.npy` header and
//! shape against the member's length.
use super::pickle::{read_numpy_pickle, write_object_array_f32, NumericArray, NumericDtype, PickledArray};
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use std::io::{Read, Write};
use std::path::Path;

/// No member larger than this is inflated (the 697 eigen maps are 1.3 GB).
const MAX_MEMBER_BYTES: u64 = 8 << 30;

/// The maps of one member of an `.npz` (default `data`, or the only member),
/// each H x W float32 in metres, in the array's order.
pub fn read_npz_maps(path: &Path, key: Option<&str>) -> Result<Vec<DepthMap>> {
    let bad = |why: String| Error::format(path, why);
    let arrays = match read_npz_array(path, key)? {
        PickledArray::Numeric(a) => match a.shape.len() {
            2 => vec![a],
            3 => split_first_axis(a),
            _ => {
                return Err(bad(format!(
                    "an array of shape {:?}: expected (N, H, W) or (H, W) maps",
                    a.shape
                )))
            }
        },
        PickledArray::Objects(items) => items,
    };
    arrays
        .into_iter()
        .enumerate()
        .map(|(k, a)| {
            let (h, w) = match a.shape.as_slice() {
                [h, w] | [1, h, w] | [h, w, 1] => (*h, *w),
                s => return Err(bad(format!("item {k} has shape {s:?}; expected an H x W map"))),
            };
            DepthMap::new(w, h, a.to_f32_c_order()).map_err(|e| bad(format!("item {k}: {e}")))
        })
        .collect()
}

/// One member of an `.npz` (default `data`, or the only member) as stored:
/// a numeric array of any shape, or an object array's items.
pub fn read_npz_array(path: &Path, key: Option<&str>) -> Result<PickledArray> {
    let bytes = read_member(path, key)?;
    parse_npy(&bytes).map_err(|e| Error::format(path, format!("member is not a readable .npy: {e}")))
}

/// (N, H, W) in C order -> N arrays of (H, W). A Fortran-ordered one is first
/// brought to C order.
fn split_first_axis(a: NumericArray) -> Vec<NumericArray> {
    let (n, h, w) = (a.shape[0], a.shape[1], a.shape[2]);
    let values = a.to_f32_c_order();
    let f4 = NumericDtype {
        kind: b'f',
        size: 4,
        big_endian: false,
    };
    (0..n)
        .map(|k| NumericArray {
            shape: vec![h, w],
            dtype: f4,
            fortran: false,
            data: values[k * h * w..(k + 1) * h * w]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
        })
        .collect()
}

/// The bytes of member `<key>.npy` (or the only member), inflated and checked
/// against its CRC.
fn read_member(path: &Path, key: Option<&str>) -> Result<Vec<u8>> {
    let bad = |why: String| Error::format(path, why);
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut zip = zip::ZipArchive::new(std::io::BufReader::new(file))
        .map_err(|e| bad(format!("not a readable .npz (zip): {e}")))?;
    let names: Vec<String> = zip
        .file_names()
        .filter_map(|n| n.ok())
        .map(|n| n.into_owned())
        .collect();
    let wanted = match key {
        Some(k) => format!("{k}.npy"),
        None if names.iter().any(|n| n == "data.npy") => "data.npy".to_string(),
        None if names.len() == 1 => names[0].clone(),
        None => {
            return Err(bad(format!(
                "no member `data` among {names:?}: name the array to read"
            )))
        }
    };
    let Some(index) = zip.index_for_name(&wanted) else {
        return Err(bad(format!("no member {wanted} (the archive holds {names:?})")));
    };
    let entry = zip
        .by_index_raw(index)
        .map_err(|e| bad(format!("{wanted}: {e}")))?;
    let (size, csize, crc, method) = (
        entry.size(),
        entry.compressed_size(),
        entry.crc32(),
        entry.compression(),
    );
    // Deflate packs at most 1032:1; a stored member is as long as its data.
    if csize > file_len || size > MAX_MEMBER_BYTES || size > csize.saturating_mul(1032) + (1 << 20) {
        return Err(bad(format!(
            "{wanted}: declares {size} bytes from {csize} compressed in a {file_len}-byte file (damaged?)"
        )));
    }
    let mut raw = Vec::with_capacity(csize as usize);
    entry
        .take(csize)
        .read_to_end(&mut raw)
        .map_err(|e| bad(format!("{wanted}: {e}")))?;
    // By number: the zip crate is built without its deflate feature (flate2 inflates here).
    let data = match method {
        zip::CompressionMethod::STORE => raw,
        zip::CompressionMethod::DEFLATE => {
            let mut out = Vec::with_capacity(size.min(64 << 20) as usize);
            flate2::read::DeflateDecoder::new(&raw[..])
                .take(size + 1)
                .read_to_end(&mut out)
                .map_err(|e| bad(format!("{wanted}: damaged deflate data: {e}")))?;
            out
        }
        _ => {
            return Err(bad(format!(
                "{wanted}: compression {method:?}; numpy writes stored or deflated members"
            )))
        }
    };
    if data.len() as u64 != size {
        return Err(bad(format!(
            "{wanted}: {} bytes where the archive declares {size} (truncated or damaged)",
            data.len()
        )));
    }
    let mut c = flate2::Crc::new();
    c.update(&data);
    if c.sum() != crc {
        return Err(bad(format!("{wanted}: CRC mismatch (the archive is damaged)")));
    }
    Ok(data)
}

/// A `.npy` held in memory: a numeric array, or an object array's pickle.
fn parse_npy(bytes: &[u8]) -> std::result::Result<PickledArray, String> {
    super::npy_check_header(bytes)?;
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        _ => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
    };
    let header = std::str::from_utf8(&bytes[start..start + len]).map_err(|_| "the header is not text")?;
    let body = &bytes[start + len..];
    let descr = dict_string(header, "descr").ok_or("no 'descr' in the header")?;
    let fortran = match dict_raw(header, "fortran_order") {
        Some(v) if v.starts_with("True") => true,
        Some(v) if v.starts_with("False") => false,
        _ => return Err("no 'fortran_order' in the header".into()),
    };
    let shape = dict_shape(header).ok_or("no readable 'shape' in the header")?;
    if descr == "|O" {
        return read_numpy_pickle(body);
    }
    let dtype = NumericDtype::parse_descr(&descr)
        .ok_or_else(|| format!("dtype {descr:?} is not numeric (bool, integer or float)"))?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .and_then(|n| n.checked_mul(dtype.size))
        .ok_or_else(|| format!("shape {shape:?} overflows"))?;
    if count != body.len() {
        return Err(format!(
            "shape {shape:?} of {descr} needs {count} bytes, the member has {}",
            body.len()
        ));
    }
    Ok(PickledArray::Numeric(NumericArray {
        shape,
        dtype,
        fortran,
        data: body.to_vec(),
    }))
}

/// The text after `'key':` in a header dict, leading spaces skipped.
fn dict_raw<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat = format!("'{key}':");
    let at = header.find(&pat)? + pat.len();
    Some(header[at..].trim_start())
}

fn dict_string(header: &str, key: &str) -> Option<String> {
    let v = dict_raw(header, key)?.strip_prefix('\'')?;
    Some(v[..v.find('\'')?].to_string())
}

fn dict_shape(header: &str) -> Option<Vec<usize>> {
    let v = dict_raw(header, "shape")?.strip_prefix('(')?;
    let inner = &v[..v.find(')')?];
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().ok())
        .collect()
}

/// Writes `maps` (H x W float32 each) as the `.npz` `np.savez_compressed(path,
/// key=np.array(maps))` writes: one deflated member `<key>.npy` holding a
/// float32 (N, H, W) array when all maps have one size, else a 1-D object
/// array of them (numpy's pickle). `values(k)` gives map k's values, so that
/// the caller need not hold every dense map at once.
pub fn write_npz_maps<W: Write>(
    out: W,
    key: &str,
    shapes: &[[usize; 2]],
    mut values: impl FnMut(usize) -> Vec<f32>,
) -> std::io::Result<()> {
    let uniform = shapes.windows(2).all(|p| p[0] == p[1]) && !shapes.is_empty();
    let header = if uniform {
        format!(
            "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}, {}), }}",
            shapes.len(),
            shapes[0][0],
            shapes[0][1]
        )
    } else {
        format!(
            "{{'descr': '|O', 'fortran_order': False, 'shape': ({},), }}",
            shapes.len()
        )
    };
    // numpy pads the header with spaces and a newline to a multiple of 64 bytes.
    let total = (10 + header.len() + 1).div_ceil(64) * 64;
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&((total - 10) as u16).to_le_bytes());
    npy.extend_from_slice(header.as_bytes());
    npy.resize(total - 1, b' ');
    npy.push(b'\n');

    // Deflate into memory (the maps are ~99% zeros: the eigen test set's 1.3 GB
    // packs to ~13 MB) with the CRC and length of the uncompressed stream.
    struct Counting<W: Write> {
        inner: W,
        crc: flate2::Crc,
    }
    impl<W: Write> Write for Counting<W> {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let n = self.inner.write(buf)?;
            self.crc.update(&buf[..n]);
            Ok(n)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.inner.flush()
        }
    }
    let enc = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::default());
    let mut w = Counting {
        inner: enc,
        crc: flate2::Crc::new(),
    };
    w.write_all(&npy)?;
    if uniform {
        for k in 0..shapes.len() {
            let v = values(k);
            let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            w.write_all(&bytes)?;
        }
    } else {
        write_object_array_f32(&mut w, shapes, values)?;
    }
    let (crc, size) = (w.crc.sum(), w.crc.amount() as u64);
    let data = w.inner.finish()?;
    let size32 = u32::try_from(size)
        .map_err(|_| std::io::Error::other("the maps exceed 4 GiB (zip64 is not written)"))?;
    let csize32 =
        u32::try_from(data.len()).map_err(|_| std::io::Error::other("the compressed maps exceed 4 GiB"))?;
    zip_one(out, &format!("{key}.npy"), crc, size32, csize32, &data)
}

/// One deflated member, then the central directory: a zip any reader takes
/// (no data descriptor, no zip64), dated 1980-01-01 00:00 as numpy's are.
fn zip_one<W: Write>(
    mut out: W,
    name: &str,
    crc: u32,
    size: u32,
    csize: u32,
    data: &[u8],
) -> std::io::Result<()> {
    let (time, date) = (0u16, 0x21u16);
    let mut local = Vec::new();
    local.extend_from_slice(&0x04034b50u32.to_le_bytes());
    local.extend_from_slice(&20u16.to_le_bytes()); // version needed
    local.extend_from_slice(&0u16.to_le_bytes()); // flags
    local.extend_from_slice(&8u16.to_le_bytes()); // deflate
    local.extend_from_slice(&time.to_le_bytes());
    local.extend_from_slice(&date.to_le_bytes());
    local.extend_from_slice(&crc.to_le_bytes());
    local.extend_from_slice(&csize.to_le_bytes());
    local.extend_from_slice(&size.to_le_bytes());
    local.extend_from_slice(&(name.len() as u16).to_le_bytes());
    local.extend_from_slice(&0u16.to_le_bytes());
    local.extend_from_slice(name.as_bytes());
    out.write_all(&local)?;
    out.write_all(data)?;
    let mut central = Vec::new();
    central.extend_from_slice(&0x02014b50u32.to_le_bytes());
    central.extend_from_slice(&20u16.to_le_bytes()); // made by
    central.extend_from_slice(&local[4..30]); // version needed .. extra length
    central.extend_from_slice(&0u16.to_le_bytes()); // comment length
    central.extend_from_slice(&0u16.to_le_bytes()); // disk
    central.extend_from_slice(&0u16.to_le_bytes()); // internal attributes
    central.extend_from_slice(&(0o100644u32 << 16).to_le_bytes()); // external: a regular file
    central.extend_from_slice(&0u32.to_le_bytes()); // local header offset
    central.extend_from_slice(name.as_bytes());
    let cd_offset = local.len() as u64 + data.len() as u64;
    let cd_offset =
        u32::try_from(cd_offset).map_err(|_| std::io::Error::other("the archive exceeds 4 GiB"))?;
    out.write_all(&central)?;
    let mut end = Vec::new();
    end.extend_from_slice(&0x06054b50u32.to_le_bytes());
    end.extend_from_slice(&[0, 0, 0, 0]); // disk numbers
    end.extend_from_slice(&1u16.to_le_bytes());
    end.extend_from_slice(&1u16.to_le_bytes());
    end.extend_from_slice(&(central.len() as u32).to_le_bytes());
    end.extend_from_slice(&cd_offset.to_le_bytes());
    end.extend_from_slice(&0u16.to_le_bytes());
    out.write_all(&end)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip(shapes: &[[usize; 2]]) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("gt.npz");
        let value = |k: usize| -> Vec<f32> {
            (0..shapes[k][0] * shapes[k][1])
                .map(|i| (i * (k + 1)) as f32 * 0.25)
                .collect()
        };
        let f = std::fs::File::create(&p).unwrap();
        write_npz_maps(f, "data", shapes, value).unwrap();
        let maps = read_npz_maps(&p, None).unwrap();
        assert_eq!(maps.len(), shapes.len());
        for (k, m) in maps.iter().enumerate() {
            assert_eq!((m.height(), m.width()), (shapes[k][0], shapes[k][1]));
            assert_eq!(m.data(), &value(k)[..]);
        }
    }

    #[test]
    fn one_size_and_two_sizes_read_back() {
        round_trip(&[[3, 4], [3, 4]]);
        round_trip(&[[3, 4], [2, 5], [3, 4]]);
    }

    /// numpy's own files: its protocol-4 pickle (memo, frames, STACK_GLOBAL of
    /// numpy._core), a plain stack, and a big-endian Fortran-order float64 one.
    #[test]
    fn numpys_own_files_read() {
        let f = |n: &str| Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/npz").join(n);
        let a: Vec<f32> = (0..12).map(|i| i as f32 / 4.0).collect();
        let b = [0.0f32, 1.5, 0.0, 2.25, 0.0, 80.0];
        for name in ["object_stored.npz", "object_deflated.npz"] {
            let m = read_npz_maps(&f(name), None).unwrap();
            assert_eq!(
                (m[0].height(), m[0].width(), m[1].height(), m[1].width()),
                (3, 4, 2, 3)
            );
            assert_eq!((m[0].data(), m[1].data()), (&a[..], &b[..]), "{name}");
        }
        let a2: Vec<f32> = a.iter().map(|v| v * 2.0).collect();
        let m = read_npz_maps(&f("uniform_stored.npz"), None).unwrap();
        assert_eq!((m[0].data(), m[1].data()), (&a[..], &a2[..]));
        let m = read_npz_maps(&f("fortran_f8_stored.npz"), None).unwrap();
        assert_eq!((m[0].data(), m[1].data()), (&a[..], &a[..]));
    }

    #[test]
    fn headers_parse() {
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (5, 375, 1242), }";
        assert_eq!(dict_string(h, "descr").as_deref(), Some("<f4"));
        assert_eq!(dict_shape(h), Some(vec![5, 375, 1242]));
        assert_eq!(dict_shape("{'shape': (5,), }"), Some(vec![5]));
        assert_eq!(dict_shape("{'shape': (), }"), Some(vec![]));
    }
}
