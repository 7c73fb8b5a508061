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
    let image = read_first_flat_layer_from_file(path)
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
