//! The plane-coefficient head (`parameterized_disparity`, `pqrs2depth`): the depth
//! branch's 4 channels as one plane per pixel, (p, q, r) normalised to unit length and the
//! scale s, evaluated at the pixel's coordinates ([`get_coords`]) as a disparity of at
//! least 1/MAX_DEPTH, and the depth as its inverse; and the same planes read at the offset
//! seed pixels ([`Planes::depth_at`]).

use candle_core::{Device, Tensor};

use crate::error::Result;
use crate::ops::{grid_sample, Padding};

/// `EPSILON` of the official `plane_param_layers.py`.
pub const PLANE_EPS: f64 = 1e-6;

/// Normalised plane coefficients p, q, r and the raw scale s (each (N, 1, H, W)) of the
/// depth branch's output, with the coordinates (U, V) they are evaluated at.
pub(super) struct Planes {
    pub(super) p: Tensor,
    pub(super) q: Tensor,
    pub(super) r: Tensor,
    pub(super) s: Tensor,
    u: Tensor,
    v: Tensor,
}

impl Planes {
    /// `parameterized_disparity`'s normalisation of the raw (N, 4, H, W) `depth_feat`.
    pub(super) fn from_features(depth_feat: &Tensor) -> Result<Self> {
        let dev = depth_feat.device();
        let dtype = depth_feat.dtype();
        let (p, q, r, s) = split4(depth_feat)?;
        let norm = (p.sqr()? + q.sqr()? + r.sqr()?)?.affine(1.0, PLANE_EPS)?.sqrt()?;
        let p = p.div(&norm)?;
        let q = q.div(&norm)?;
        let r = r.div(&norm)?;
        let (_, _, oh, ow) = p.dims4()?;
        let (u, v) = get_coords(oh, ow, false, dev)?;
        let (u, v) = (u.to_dtype(dtype)?, v.to_dtype(dtype)?);
        Ok(Self { p, q, r, s, u, v })
    }

    /// The depth of each pixel's own plane (`depth_init`).
    pub(super) fn depth(&self, max_depth: f64) -> Result<Tensor> {
        let disp_init = plane_disparity(&self.p, &self.q, &self.r, &self.s, &self.u, &self.v, max_depth)?;
        Ok(disp_init.recip()?)
    }

    /// The depth of the planes sampled at `ocoords` (N, H, W, 2), the seed pixels (border
    /// padding), evaluated at each pixel's own coordinates: same formula, no
    /// renormalisation (`depth_offset`).
    pub(super) fn depth_at(&self, ocoords: &Tensor, max_depth: f64) -> Result<Tensor> {
        let pqrs = Tensor::cat(&[&self.p, &self.q, &self.r, &self.s], 1)?;
        let pqrs_off = grid_sample(&pqrs, ocoords, Padding::Border)?;
        let (po, qo, ro, so) = split4(&pqrs_off)?;
        let disp_offset = plane_disparity(&po, &qo, &ro, &so, &self.u, &self.v, max_depth)?;
        Ok(disp_offset.recip()?)
    }
}

/// The 4 channels of (N, 4, H, W) as (N, 1, H, W) views.
pub(super) fn split4(x: &Tensor) -> Result<(Tensor, Tensor, Tensor, Tensor)> {
    Ok((
        x.narrow(1, 0, 1)?,
        x.narrow(1, 1, 1)?,
        x.narrow(1, 2, 1)?,
        x.narrow(1, 3, 1)?,
    ))
}

/// The official `get_coords(1, H, W, fix_axis)` as (U, V) of shape (1, 1, 1, W) and
/// (1, 1, H, 1), evaluated in f32 in the official order of operations.
///
/// `fix_axis=false` (the plane-to-disparity coordinates) gives
/// `U(x) = 2*((x-(W-1)/2)/max(W,H))/(W-1) - 1`, about -1 everywhere: a quirk the released
/// weights learned, copied here. `fix_axis=true` gives the `grid_sample` grid
/// `2x/(W-1) - 1`.
pub fn get_coords(h: usize, w: usize, fix_axis: bool, dev: &Device) -> Result<(Tensor, Tensor)> {
    let m = h.max(w) as f32;
    let axis = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|i| {
                let mut c = i as f32;
                if !fix_axis {
                    c = (c - ((n as f32 - 1.0) / 2.0)) / m;
                }
                c /= (n - 1) as f32;
                (c - 0.5) * 2.0
            })
            .collect()
    };
    let u = Tensor::from_vec(axis(w), (1, 1, 1, w), dev)?;
    let v = Tensor::from_vec(axis(h), (1, 1, h, 1), dev)?;
    Ok((u, v))
}

/// `(p*U + q*V + r) * s` clamped to >= 1/max_depth (`pqrs2depth`, `parameterized_disparity`).
fn plane_disparity(
    p: &Tensor,
    q: &Tensor,
    r: &Tensor,
    s: &Tensor,
    u: &Tensor,
    v: &Tensor,
    max_depth: f64,
) -> Result<Tensor> {
    let d = (p.broadcast_mul(u)? + q.broadcast_mul(v)?)?.add(r)?.mul(s)?;
    Ok(d.maximum(1.0 / max_depth)?)
}
