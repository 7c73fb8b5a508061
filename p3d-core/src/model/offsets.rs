//! The offset head (OFFSET): from the offset branch's channels, the seed map
//! `sigmoid(c0)` and the initial offsets `tanh(c1..3) * OFFSET_THRESHOLD`, each pixel's
//! vector to the seed pixel whose plane it takes; then the cascaded refinement
//! (ITERATIVE_REFINEMENT steps, each adding the offsets resampled at the current seeds by
//! `grid_sample`) and the seed map resampled at the final seeds.

use candle_core::{Tensor, D};

use super::planes::get_coords;
use crate::error::Result;
use crate::ops::{grid_sample, Padding};

/// The seed map and the initial offsets of the raw (N, 4, H, W) offset output.
pub(super) struct Seeds {
    /// `sigmoid(offset_feat[:, 0])` (N, 1, H, W).
    pub(super) seed_map: Tensor,
    /// `tanh(offset_feat[:, 1:3]) * OFFSET_THRESHOLD` (N, 2, H, W).
    offset: Tensor,
    /// The same as (N, H, W, 2).
    pub(super) offset0: Tensor,
    /// The `grid_sample` grid of the pixels themselves (N, H, W, 2).
    grid: Tensor,
}

/// The offsets after the refinement and where they point.
pub(super) struct Refined {
    /// (N, H, W, 2), normalised grid units, x first.
    pub(super) offset_refined: Tensor,
    /// `clamp(grid + offset_refined, -1, 1)` (N, H, W, 2).
    pub(super) ocoords: Tensor,
    /// `grid_sample(seed_map, ocoords)` (zeros padding).
    pub(super) seed_map_offset: Tensor,
}

impl Seeds {
    pub(super) fn from_features(offset_feat: &Tensor, offset_threshold: f64) -> Result<Self> {
        let dev = offset_feat.device();
        let dtype = offset_feat.dtype();
        let (n, _, oh, ow) = offset_feat.dims4()?;
        let seed_map = candle_nn::ops::sigmoid(&offset_feat.narrow(1, 0, 1)?)?;
        let offset = (offset_feat.narrow(1, 1, 2)?.tanh()? * offset_threshold)?;
        let offset0 = offset.permute((0, 2, 3, 1))?.contiguous()?;
        let (gu, gv) = get_coords(oh, ow, true, dev)?;
        let (gu, gv) = (gu.to_dtype(dtype)?, gv.to_dtype(dtype)?);
        let grid = Tensor::stack(
            &[
                gu.squeeze(1)?.broadcast_as((n, oh, ow))?,
                gv.squeeze(1)?.broadcast_as((n, oh, ow))?,
            ],
            D::Minus1,
        )?;
        Ok(Self {
            seed_map,
            offset,
            offset0,
            grid,
        })
    }

    /// `steps` refinement steps (`offset += grid_sample(offset, coords)`), then the seed map
    /// at the final seeds.
    pub(super) fn refine(&self, steps: usize) -> Result<Refined> {
        let coords_of = |off_nchw: &Tensor| -> Result<Tensor> {
            let o = off_nchw.permute((0, 2, 3, 1))?;
            Ok((&self.grid + o)?.clamp(-1.0, 1.0)?.contiguous()?)
        };
        let mut offset = self.offset.clone();
        let mut ocoords = coords_of(&offset)?;
        for _ in 0..steps {
            offset = (&offset + grid_sample(&offset, &ocoords, Padding::Zeros)?)?;
            ocoords = coords_of(&offset)?;
        }
        let offset_refined = offset.permute((0, 2, 3, 1))?.contiguous()?;
        let seed_map_offset = grid_sample(&self.seed_map, &ocoords, Padding::Zeros)?;
        Ok(Refined {
            offset_refined,
            ocoords,
            seed_map_offset,
        })
    }
}
