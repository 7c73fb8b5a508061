//! OpenEXR depth: the first layer's depth-like channel as f32.
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use exr::prelude::*;
use std::path::Path;

/// Channel names that depth renderers and converters use, in order of preference.
const DEPTH_CHANNELS: [&str; 6] = ["Y", "Z", "depth", "D", "R", "V"];

pub fn read(path: &Path) -> Result<DepthMap> {
    if !path.exists() {
        return Err(Error::io(path, std::io::ErrorKind::NotFound.into()));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    check_headers(&bytes).map_err(|r| Error::format(path, format!("not a readable EXR: {r}")))?;
    // read_first_flat_layer_from_file, on the bytes already read.
    let image = exr::image::read::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(&bytes[..]))
        .map_err(|e| Error::format(path, format!("not a readable EXR: {e}")))?;
    let layer = image.layer_data;
    let (width, height) = (layer.size.width(), layer.size.height());
    let channels = &layer.channel_data.list;
    let channel = DEPTH_CHANNELS
        .iter()
        .find_map(|name| channels.iter().find(|c| c.name.to_string() == *name))
        .or_else(|| channels.first())
        .ok_or_else(|| Error::format(path, "EXR layer has no channels"))?;
    let data: Vec<f32> = match &channel.sample_data {
        FlatSamples::F16(v) => v.iter().map(|x| x.to_f32()).collect(),
        FlatSamples::F32(v) => v.clone(),
        FlatSamples::U32(v) => v.iter().map(|&x| x as f32).collect(),
    };
    DepthMap::new(width, height, data).map_err(|e| Error::format(path, e.to_string()))
}

/// Samples a file may claim per byte it holds (ZIP packs at most ~1032:1), with
/// a floor so that small files of constant depth still read.
const SAMPLES_PER_BYTE: usize = 1024;
const SAMPLES_FLOOR: usize = 1 << 20;

/// What the exr crate takes on trust, checked first (found by fuzzing): every
/// header's data window and channel count, whose samples it allocates before
/// reading any (a 5-byte change asked for 3.5 PB).
fn check_headers(bytes: &[u8]) -> std::result::Result<(), String> {
    if bytes.len() < 8 || bytes[..4] != [0x76, 0x2f, 0x31, 0x01] {
        return Err("no OpenEXR magic number (truncated or not an EXR file)".into());
    }
    let flags = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
    let multipart = flags & 0x1000 != 0;
    let budget = bytes.len().saturating_mul(SAMPLES_PER_BYTE).max(SAMPLES_FLOOR);
    let truncated = || "truncated header".to_string();
    let cstr = |pos: &mut usize| -> std::result::Result<&[u8], String> {
        let rest = bytes.get(*pos..).ok_or_else(truncated)?;
        let n = rest.iter().position(|&b| b == 0).ok_or_else(truncated)?;
        *pos += n + 1;
        Ok(&rest[..n])
    };
    let mut pos = 8;
    loop {
        let (mut window, mut channels) = (None, 0usize);
        let header_start = pos;
        loop {
            let name = cstr(&mut pos)?;
            if name.is_empty() {
                break;
            }
            let kind = cstr(&mut pos)?;
            let size = bytes.get(pos..pos + 4).ok_or_else(truncated)?;
            let size = i32::from_le_bytes([size[0], size[1], size[2], size[3]]);
            pos += 4;
            let size = usize::try_from(size).map_err(|_| format!("attribute size {size}"))?;
            let value = bytes.get(pos..pos.saturating_add(size)).ok_or_else(truncated)?;
            pos += size;
            match (name, kind) {
                (b"dataWindow", b"box2i") if size == 16 => {
                    let v: Vec<i64> = value
                        .chunks_exact(4)
                        .map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                        .collect();
                    window = Some((v[2] - v[0] + 1, v[3] - v[1] + 1));
                }
                (b"channels", b"chlist") => {
                    let mut p = 0;
                    while p < value.len() && value[p] != 0 {
                        p += value[p..].iter().position(|&b| b == 0).unwrap_or(value.len() - p) + 1 + 16;
                        channels += 1;
                    }
                }
                _ => {}
            }
        }
        if multipart && pos == header_start + 1 {
            // The empty header that ends a multi-part file's list.
            break;
        }
        if let Some((w, h)) = window {
            // An inverted window wraps to 2^32 columns in the crate.
            if w < 1 || h < 1 {
                return Err(format!("the data window is {w} x {h} pixels (damaged header?)"));
            }
            let samples = (w as u128) * (h as u128) * (channels.max(1) as u128);
            if samples > budget as u128 {
                return Err(format!(
                    "the header claims {w} x {h} pixels in {channels} channels, more than a {}-byte file \
                     can hold (damaged?)",
                    bytes.len()
                ));
            }
        }
        if !multipart {
            break;
        }
    }
    // Then the sizes as the crate itself parsed them (where a damaged header
    // reads differently to it than to the scan above).
    let meta = exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(bytes), false)
        .map_err(|e| e.to_string())?;
    for h in meta.headers.iter() {
        let (w, h_, c) = (h.layer_size.width(), h.layer_size.height(), h.channels.list.len());
        let samples = (w as u128) * (h_ as u128) * (c.max(1) as u128);
        if samples > budget as u128 {
            return Err(format!(
                "the header claims {w} x {h_} pixels in {c} channels, more than a {}-byte file can hold (damaged?)",
                bytes.len()
            ));
        }
    }
    Ok(())
}

pub fn write<W: std::io::Write + std::io::Seek>(out: W, map: &DepthMap, scale: f32) -> std::io::Result<()> {
    let samples: Vec<f32> = map.data().iter().map(|v| v * scale).collect();
    let channel = AnyChannel::new("Y", FlatSamples::F32(samples));
    let layer = Layer::new(
        (map.width(), map.height()),
        LayerAttributes::named("depth"),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(SmallVec::from_vec(vec![channel])),
    );
    Image::from_layer(layer)
        .write()
        .to_buffered(out)
        .map_err(|e| std::io::Error::other(e.to_string()))
}
