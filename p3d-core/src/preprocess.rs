//! Input preprocessing: the official transforms (`ToTensor` + ImageNet `Normalize`).

use candle_core::{Device, Tensor};

use crate::config::MIN_INPUT_SIZE;
use crate::error::{P3dError, Result};

/// `DATA.NORMALIZE_MEAN` of the official configs (ImageNet).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// `DATA.NORMALIZE_STD` of the official configs (ImageNet).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

fn check_size(h: usize, w: usize, len: usize, per_pixel: usize) -> Result<()> {
    if len != h * w * per_pixel {
        return Err(P3dError::Input(format!(
            "buffer of {len} values does not hold a {h}x{w}x{per_pixel} image"
        )));
    }
    if h < MIN_INPUT_SIZE || w < MIN_INPUT_SIZE {
        return Err(P3dError::ImageTooSmall {
            h,
            w,
            min: MIN_INPUT_SIZE,
        });
    }
    Ok(())
}

/// Interleaved 8-bit RGB (row-major H x W x 3) -> ImageNet-normalised (1, 3, H, W) f32:
/// `(v/255 - mean) / std` per channel.
pub fn preprocess_rgb8(rgb: &[u8], h: usize, w: usize, device: &Device) -> Result<Tensor> {
    check_size(h, w, rgb.len(), 3)?;
    let plane = h * w;
    let mut out = vec![0f32; 3 * plane];
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * plane + i] = (px[c] as f32 / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        }
    }
    Ok(Tensor::from_vec(out, (1, 3, h, w), device)?)
}

/// Interleaved RGB already in [0, 1] (H x W x 3 f32) -> normalised (1, 3, H, W).
pub fn preprocess_rgb_f32(rgb: &[f32], h: usize, w: usize, device: &Device) -> Result<Tensor> {
    check_size(h, w, rgb.len(), 3)?;
    let plane = h * w;
    let mut out = vec![0f32; 3 * plane];
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * plane + i] = (px[c] - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        }
    }
    Ok(Tensor::from_vec(out, (1, 3, h, w), device)?)
}

/// A (1, 1, H, W) or (H, W) map -> row-major `Vec<f32>` with its (H, W), for writing
/// depth, confidence or plane maps.
pub fn map_to_vec(t: &Tensor) -> Result<(usize, usize, Vec<f32>)> {
    let dims = t.dims().to_vec();
    let (h, w) = match dims.as_slice() {
        [h, w] | [1, h, w] | [1, 1, h, w] => (*h, *w),
        d => {
            return Err(P3dError::Input(format!(
                "expected a single-channel map, got shape {d:?}"
            )))
        }
    };
    let v = t
        .to_dtype(candle_core::DType::F32)?
        .flatten_all()?
        .to_vec1::<f32>()?;
    Ok((h, w, v))
}

/// A (1, H, W, 2) offset field (such as [`crate::P3DepthOutput::offset_refined`]) -> its
/// (H, W) and the row-major x (width) and y (height) components, in normalised grid units
/// (multiply by (W-1)/2 or (H-1)/2 for pixels).
pub fn offsets_to_vecs(t: &Tensor) -> Result<(usize, usize, Vec<f32>, Vec<f32>)> {
    let (h, w) = match t.dims() {
        [1, h, w, 2] => (*h, *w),
        d => {
            return Err(P3dError::Input(format!(
                "expected a (1, H, W, 2) offset field, got shape {d:?}"
            )))
        }
    };
    let v = t
        .to_dtype(candle_core::DType::F32)?
        .flatten_all()?
        .to_vec1::<f32>()?;
    let (dx, dy) = v.chunks_exact(2).map(|p| (p[0], p[1])).unzip();
    Ok((h, w, dx, dy))
}
