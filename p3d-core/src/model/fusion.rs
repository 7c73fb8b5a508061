//! The confidence fusion (USE_CONFIDENCE): the final depth
//! `(1 - c) * depth_init + c * depth_offset`, the confidence c the seed map (1) or the seed
//! map resampled at the seeds (2); without a confidence (0), `depth_init + depth_offset`.

use candle_core::Tensor;

use crate::config::Confidence;
use crate::error::Result;

/// The fused depth and the confidence map used (`None` for [`Confidence::None`]).
pub(super) fn fuse(
    mode: Confidence,
    seed_map: &Tensor,
    seed_map_offset: &Tensor,
    depth_init: &Tensor,
    depth_offset: &Tensor,
) -> Result<(Tensor, Option<Tensor>)> {
    Ok(match mode {
        Confidence::None => ((depth_init + depth_offset)?, None),
        c => {
            let conf = if c == Confidence::Seed {
                seed_map.clone()
            } else {
                seed_map_offset.clone()
            };
            let fused = (conf.affine(-1.0, 1.0)?.mul(depth_init)? + conf.mul(depth_offset)?)?;
            (fused, Some(conf))
        }
    })
}
