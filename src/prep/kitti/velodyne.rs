//! Depth from a Velodyne scan, exactly as monodepth2's
//! `kitti_utils.generate_depth_map` computes it (the ground truth of the
//! `eigen` split that `export_gt_depth.py` writes and every self-supervised
//! paper reports on).
use super::calib::{dot4, Projection};
use crate::error::{Error, Result};
use std::path::Path;

/// A depth map as `generate_depth_map` returns it: float64, row-major, 0 = no point.
#[derive(Clone, Debug, PartialEq)]
pub struct VelodyneDepth {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<f64>,
}

impl VelodyneDepth {
    /// The map rounded once to float32 (`gt_depth.astype(np.float32)`).
    pub fn to_f32(&self) -> Vec<f32> {
        self.depth.iter().map(|&d| d as f32).collect()
    }

    /// KITTI's 16-bit encoding of the float64 map: `np.round(depth * 256)`
    /// (ties to even) clipped to 0..=65535, 0 = no point.
    pub fn to_png_u16(&self) -> Vec<u16> {
        self.depth
            .iter()
            .map(|&d| (d * 256.0).round_ties_even().clamp(0.0, 65535.0) as u16)
            .collect()
    }

    /// Pixels with a point.
    pub fn valid_pixels(&self) -> usize {
        self.depth.iter().filter(|&&d| d > 0.0).count()
    }
}

/// A scan of at most this many bytes is read (a real one is about 1.9 MB; 2^31
/// bytes would be 134 M points).
const MAX_SCAN_BYTES: u64 = 1 << 31;

/// Reads a KITTI `.bin` scan: float32 x, y, z, reflectance per point.
/// `np.fromfile(..., np.float32).reshape(-1, 4)`: a length that is not a
/// multiple of 16 bytes (a truncated file) is an error.
pub fn read_scan(path: &Path) -> Result<Vec<[f32; 4]>> {
    let len = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    if len > MAX_SCAN_BYTES {
        return Err(Error::format(
            path,
            format!("{len} bytes: larger than any Velodyne scan (refusing to read it)"),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.len() % 16 != 0 {
        return Err(Error::format(
            path,
            format!(
                "{} bytes is not a whole number of points (16 bytes each: float32 x, y, z, \
                 reflectance): the scan is truncated or not a KITTI .bin",
                bytes.len()
            ),
        ));
    }
    Ok(bytes
        .chunks_exact(16)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
            [f(0), f(4), f(8), f(12)]
        })
        .collect())
}

/// `generate_depth_map(calib_dir, velo_filename, cam, vel_depth)` on points
/// already read, under `proj` (the camera's projection and `S_rect_02`'s size).
///
/// Step by step, as monodepth2 does it:
/// 1. keep points with x >= 0 (the only "behind" test: points between the
///    sensor and the image plane survive with negative projective depth);
/// 2. q = M · (x, y, z, 1) in float64 (reflectance replaced by 1), each row
///    rounded as numpy's BLAS rounds it ([`super::calib`]'s `dot4`);
///    u = q0 / q2, v = q1 / q2; depth = q2, or the point's x with `vel_depth`;
/// 3. col = round(u) - 1, row = round(v) - 1, numpy's `np.round` (ties to
///    even); keep 0 <= col < W, 0 <= row < H;
/// 4. every kept point writes its depth in file order (the last write wins);
/// 5. duplicates: see `resolve_duplicates` (monodepth2's linear-index quirk);
/// 6. negative depths become 0.
pub fn generate_depth_map(points: &[[f32; 4]], proj: &Projection, vel_depth: bool) -> VelodyneDepth {
    let (w, h) = (proj.width, proj.height);
    let m = &proj.matrix;
    // Kept points in file order: (row, col, depth).
    let mut kept: Vec<(usize, usize, f64)> = Vec::new();
    for p in points {
        if !(p[0] >= 0.0) {
            continue;
        }
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        // One row of np.dot(P_velo2im, velo.T), rounded as numpy's BLAS does (calib::dot4).
        let row = |r: &[f64; 4]| dot4(*r, [x, y, z, 1.0]);
        let q2 = row(&m[2]);
        let u = row(&m[0]) / q2;
        let v = row(&m[1]) / q2;
        let depth = if vel_depth { x } else { q2 };
        let col = u.round_ties_even() - 1.0;
        let rowf = v.round_ties_even() - 1.0;
        // NaN (q2 = 0 with q0 = 0) fails every comparison and is dropped, as in numpy.
        if col >= 0.0 && rowf >= 0.0 && col < w as f64 && rowf < h as f64 {
            kept.push((rowf as usize, col as usize, depth));
        }
    }
    let mut depth = vec![0.0f64; w * h];
    for &(r, c, d) in &kept {
        depth[r * w + c] = d;
    }
    resolve_duplicates(&kept, w, &mut depth);
    for d in &mut depth {
        if *d < 0.0 {
            *d = 0.0;
        }
    }
    VelodyneDepth {
        width: w,
        height: h,
        depth,
    }
}

/// Several points on one pixel: monodepth2's duplicate pass.
///
/// Quirk kept (monodepth2 `kitti_utils.sub2ind`): the points are grouped by the
/// linear index `row * (W - 1) + col - 1` (W - 1, not W), and for every index
/// shared by two or more points the pixel of the group's *first* point (file
/// order) gets the minimum depth of the whole group. For points on one pixel
/// that is "nearest wins"; but pixel (r, 0) and pixel (r - 1, W - 1) share an
/// index, so the first one's pixel gets the minimum over both pixels' points
/// and the other keeps its last-written depth.
fn resolve_duplicates(kept: &[(usize, usize, f64)], w: usize, depth: &mut [f64]) {
    // Group by index: (first point, minimum depth, count). The order the groups
    // are applied in does not matter: each writes only its first point's pixel,
    // and a pixel has one index, so no two groups write the same pixel.
    let mut first: std::collections::HashMap<i64, (usize, f64, u32)> = Default::default();
    for (k, &(r, c, d)) in kept.iter().enumerate() {
        let idx = r as i64 * (w as i64 - 1) + c as i64 - 1;
        first
            .entry(idx)
            .and_modify(|(_, min, n)| {
                // numpy's .min(): NaN would propagate, but no kept depth is NaN
                // (x is finite where u, v are; q2 is finite there too).
                if d < *min {
                    *min = d;
                }
                *n += 1;
            })
            .or_insert((k, d, 1));
    }
    for (_, &(k, min, n)) in first.iter() {
        if n > 1 {
            let (r, c, _) = kept[k];
            depth[r * w + c] = min;
        }
    }
}

/// [`read_scan`] + [`generate_depth_map`].
pub fn depth_from_scan(scan: &Path, proj: &Projection, vel_depth: bool) -> Result<VelodyneDepth> {
    Ok(generate_depth_map(&read_scan(scan)?, proj, vel_depth))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera looking along the Velodyne's x axis: u = 10·(-y)/x + 5.5, v = 10·(-z)/x + 4.5.
    fn proj(w: usize, h: usize) -> Projection {
        Projection {
            matrix: [
                [5.5, -10.0, 0.0, 0.0],
                [4.5, 0.0, -10.0, 0.0],
                [1.0, 0.0, 0.0, 0.0],
            ],
            width: w,
            height: h,
        }
    }

    #[test]
    fn nearest_wins_and_ties_round_to_even() {
        let p = proj(10, 8);
        // u = 5.5 -> 6 (ties to even) -> col 5; v = 4.5 -> 4 -> row 3.
        let pts = [[2.0, 0.0, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0], [3.0, 0.0, 0.0, 0.0]];
        let d = generate_depth_map(&pts, &p, false);
        assert_eq!(d.depth[3 * 10 + 5], 1.0);
        assert_eq!(d.valid_pixels(), 1);
    }

    #[test]
    fn the_linear_index_joins_a_row_end_with_the_next_row_start() {
        let p = proj(10, 8);
        // Pixel (2, 9) then pixel (3, 0): indices 2*9+9-1 = 26 and 3*9+0-1 = 26.
        // u = 10 -> col 9 needs -10y/x = 4.5 => y = -0.45x; row 2: v = 3 => -10z/x = -1.5.
        let a = [10.0f32, -4.5, 1.5, 0.0];
        // col 0: u in [0.5, 1.5) -> u = 1 => -10y/x = -4.5 => y = 0.45x; row 3: v = 4 => z = 0.05x.
        let c = [20.0f32, 9.0, 1.0, 0.0];
        let d = generate_depth_map(&[a, c], &p, false);
        // The first point's pixel gets the minimum of both; the other keeps its own.
        assert_eq!(d.depth[2 * 10 + 9], 10.0);
        assert_eq!(d.depth[3 * 10], 20.0);
        let d = generate_depth_map(&[c, a], &p, false);
        assert_eq!(d.depth[3 * 10], 10.0);
        assert_eq!(d.depth[2 * 10 + 9], 10.0);
    }

    #[test]
    fn truncated_scans_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("0000000000.bin");
        std::fs::write(&f, [0u8; 20]).unwrap();
        let e = read_scan(&f).unwrap_err().to_string();
        assert!(e.contains("0000000000.bin") && e.contains("truncated"), "{e}");
    }
}
