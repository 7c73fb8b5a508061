//! The toolbox's `project_depth_map.m`: a raw Kinect frame (11-bit disparities
//! in the depth camera, distorted RGB) to metric depth seen from the undistorted
//! colour camera, and the undistorted colour image.
//!
//! Every step is float64 and in the toolbox's operation order, because the
//! outputs are rounded (to pixels, to uint8, to millimetres) and BTS's files
//! are what those roundings gave in MATLAB. The steps, in order:
//!
//! 1. undistort the RGB (`undistort.m`, border white);
//! 2. the noise mask: pixels at the frame's maximum disparity, undistorted, `> 0`;
//! 3. undistort the disparities (`undistort_depth.m`: noise sources get no weight);
//! 4. values `< 600` and the mask become 2047;
//! 5. metres (`depth_rel2depth_abs.m`), clamped to 0..10;
//! 6. back-project with 1-based pixel coordinates (`depth_plane2depth_world.m`);
//! 7. rotate and translate into the colour camera (`depth_world2rgb_world.m`);
//! 8. project and round (`rgb_world2rgb_plane.m`), keep `0 < x < 640`, `0 < y < 480`;
//! 9. z-buffer: each target pixel gets the smallest depth landing on it;
//! 10. the final clamps.
use super::camera::{self, Intrinsics, HEIGHT, WIDTH};
use std::sync::OnceLock;

/// Bilinear resampling that undoes one camera's lens distortion: for every
/// output pixel, the source pixel at the top-left of its 2x2 neighbourhood and
/// the four weights, or nothing where the neighbourhood leaves the frame.
pub struct Undistortion {
    /// Row-major index of the top-left source pixel; `u32::MAX` off the frame.
    top_left: Vec<u32>,
    /// Weights of top-left, top-right, bottom-left, bottom-right.
    weights: Vec<[f64; 4]>,
}

const OFF_FRAME: u32 = u32::MAX;

impl Undistortion {
    /// The map of the toolbox's `rect` (inside `undistort.m`) for a
    /// `WIDTH x HEIGHT` frame, with `KK_new` the camera's own matrix.
    pub fn new(cam: &Intrinsics) -> Self {
        // inv(KK_new) as LAPACK forms it for an upper-triangular matrix
        // (dtrti2): the diagonal reciprocals, then -(cx * (1/fx)).
        let (ki00, ki11) = (1.0 / cam.fx, 1.0 / cam.fy);
        let (ki02, ki12) = (-(cam.cx * ki00), -(cam.cy * ki11));
        let [k1, k2, p1, p2, k3] = cam.kc;
        let n = WIDTH * HEIGHT;
        let mut top_left = vec![OFF_FRAME; n];
        let mut weights = vec![[0.0; 4]; n];
        for v in 0..HEIGHT {
            for u in 0..WIDTH {
                // Normalised ray of the 0-based pixel (u, v).
                let x = ki00 * u as f64 + ki02;
                let y = ki11 * v as f64 + ki12;
                // apply_distortion.m, term by term.
                let r2 = x * x + y * y;
                let r4 = r2 * r2;
                let r6 = r2.powf(3.0);
                let cdist = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
                let a1 = 2.0 * x * y;
                let a2 = r2 + 2.0 * (x * x);
                let a3 = r2 + 2.0 * (y * y);
                let xd = x * cdist + (p1 * a1 + p2 * a2);
                let yd = y * cdist + (p1 * a3 + p2 * a1);
                let sx = cam.fx * xd + cam.cx;
                let sy = cam.fy * yd + cam.cy;
                let (fx0, fy0) = (sx.floor(), sy.floor());
                if !(fx0 >= 0.0 && fx0 <= (WIDTH - 2) as f64 && fy0 >= 0.0 && fy0 <= (HEIGHT - 2) as f64) {
                    continue;
                }
                let (ax, ay) = (sx - fx0, sy - fy0);
                let i = v * WIDTH + u;
                top_left[i] = (fy0 as usize * WIDTH + fx0 as usize) as u32;
                weights[i] = [(1.0 - ay) * (1.0 - ax), (1.0 - ay) * ax, ay * (1.0 - ax), ay * ax];
            }
        }
        Undistortion { top_left, weights }
    }

    /// The four source indices of output pixel `i`, if it has them.
    #[inline]
    fn sources(&self, i: usize) -> Option<[usize; 4]> {
        let tl = self.top_left[i];
        (tl != OFF_FRAME).then(|| {
            let tl = tl as usize;
            [tl, tl + 1, tl + WIDTH, tl + WIDTH + 1]
        })
    }

    /// `undistort.m` at output pixel `i` of one channel: `sample(k)` is source
    /// pixel k's value; a pixel whose neighbourhood leaves the frame is 255.
    #[inline]
    fn undistort_at(&self, i: usize, sample: impl Fn(usize) -> f64) -> f64 {
        match self.sources(i) {
            None => 255.0,
            Some(s) => {
                let w = &self.weights[i];
                w[0] * sample(s[0]) + w[1] * sample(s[1]) + w[2] * sample(s[2]) + w[3] * sample(s[3])
            }
        }
    }
}

/// The colour and depth cameras' maps, built once per process.
fn maps() -> &'static (Undistortion, Undistortion) {
    static MAPS: OnceLock<(Undistortion, Undistortion)> = OnceLock::new();
    MAPS.get_or_init(|| (Undistortion::new(&camera::RGB), Undistortion::new(&camera::DEPTH)))
}

/// What `project_depth_map` returns for one frame.
pub struct Projected {
    /// Metres in the colour camera, row-major `HEIGHT x WIDTH`, 0 = no depth.
    pub depth: Vec<f64>,
    /// The undistorted colour image, interleaved RGB, row-major.
    pub rgb: Vec<u8>,
}

/// `project_depth_map(imgDepth, rgb)` on a 640x480 frame: `disparity` holds the
/// raw values as the toolbox sees them (after BTS's `swapbytes`), row-major;
/// `rgb` is interleaved 8-bit RGB, row-major.
pub fn project_depth_map(disparity: &[u16], rgb: &[u8]) -> Projected {
    assert_eq!(disparity.len(), WIDTH * HEIGHT, "a 640x480 depth frame");
    assert_eq!(rgb.len(), WIDTH * HEIGHT * 3, "a 640x480 RGB frame");
    let (rgb_map, depth_map) = maps();
    let n = WIDTH * HEIGHT;

    // 1. RGB, each channel as its own image (the same sums as the toolbox's
    //    per-channel calls), to uint8 (MATLAB's uint8: round half away from
    //    zero, saturate).
    let mut rgb_out = vec![0u8; n * 3];
    for (i, px) in rgb_out.chunks_exact_mut(3).enumerate() {
        for (c, o) in px.iter_mut().enumerate() {
            let v = rgb_map.undistort_at(i, |k| f64::from(rgb[k * 3 + c]));
            *o = round_half_away(v).clamp(0.0, 255.0) as u8;
        }
    }

    // 2. The noise mask: 255 where the raw value is the frame's maximum
    //    (not necessarily 2047), undistorted (off-frame 255), then > 0.
    let max = disparity.iter().copied().max().unwrap_or(0);
    let noise: Vec<bool> = (0..n)
        .map(|i| depth_map.undistort_at(i, |k| if disparity[k] == max { 255.0 } else { 0.0 }) > 0.0)
        .collect();

    // 3-9, pixel by pixel (each depth is projected as soon as it is known).
    let r = camera::rotation();
    let t = camera::TRANSLATION;
    let (d_cam, c_cam) = (camera::DEPTH, camera::RGB);
    let mut out = vec![f64::INFINITY; n];
    for row in 0..HEIGHT {
        // 1-based pixel coordinates in the back-projection (meshgrid(1:W,
        // 1:H)), unlike the 0-based undistortion: the toolbox's own
        // inconsistency, kept.
        let yy = (row + 1) as f64 - d_cam.cy;
        for col in 0..WIDTH {
            let i = row * WIDTH + col;
            // 3. undistort_depth.m: weights of noisy sources zeroed (the
            //    undistorted mask, indexed at the source positions),
            //    renormalised; no weight left, or off the frame: 0.
            let mut d = match depth_map.sources(i) {
                None => 0.0,
                Some(s) => {
                    let w = &depth_map.weights[i];
                    let a: [f64; 4] = std::array::from_fn(|k| if noise[s[k]] { 0.0 } else { w[k] });
                    let sum = a[0] + a[1] + a[2] + a[3];
                    if sum == 0.0 {
                        0.0
                    } else {
                        let a = a.map(|ak| ak / sum);
                        a[0] * f64::from(disparity[s[0]])
                            + a[1] * f64::from(disparity[s[1]])
                            + a[2] * f64::from(disparity[s[2]])
                            + a[3] * f64::from(disparity[s[3]])
                    }
                }
            };
            // 4. < 600 and noise -> 2047.
            if d < 600.0 || noise[i] {
                d = 2047.0;
            }
            // 5. Metres with depth_rel2depth_abs.m's two clamps (a NaN would
            //    pass both, as here; none can arise; 2047 gives a negative, so 0).
            let depth = (camera::DEPTH_PARAM1 / (camera::DEPTH_PARAM2 - d)).clamp(0.0, camera::MAX_DEPTH);
            if depth == 0.0 {
                // Projected, a depth of 0 is the translation alone, which lands
                // outside the image (`zero_depth_lands_outside_the_image`).
                continue;
            }
            // 6. Back-project. 7. Into the colour camera.
            let xx = (col + 1) as f64 - d_cam.cx;
            let p = [xx * depth / d_cam.fx, yy * depth / d_cam.fy, depth];
            let q: [f64; 3] =
                std::array::from_fn(|k| r[k][0] * p[0] + r[k][1] * p[1] + r[k][2] * p[2] + t[k]);
            // 8. Project and round; keep 0 < x < 640, 0 < y < 480 (1-based).
            let x = round_half_away(q[0] * c_cam.fx / q[2] + c_cam.cx);
            let y = round_half_away(q[1] * c_cam.fy / q[2] + c_cam.cy);
            // 9. The z-buffer. The toolbox sorts the points by depth and writes
            //    the farthest first, so the nearest wins: a minimum per target
            //    pixel (points of equal depth write the same value).
            if x > 0.0 && x < WIDTH as f64 && y > 0.0 && y < HEIGHT as f64 {
                let target = (y as usize - 1) * WIDTH + (x as usize - 1);
                if depth < out[target] {
                    out[target] = depth;
                }
            }
        }
    }
    // 10. Nobody landed -> 0; the toolbox's final clamps (> 10, < 0, NaN).
    for v in out.iter_mut() {
        *v = if v.is_infinite() || v.is_nan() || *v < 0.0 {
            0.0
        } else {
            v.min(camera::MAX_DEPTH)
        };
    }
    Projected {
        depth: out,
        rgb: rgb_out,
    }
}

/// MATLAB's `round` (half away from zero), as [`f64::round`], for |v| < 2^63,
/// without the libm call `f64::round` is on x86-64's baseline (15% of a frame's
/// instructions): truncation is one conversion there, and `|v| - trunc` is
/// exact. Beyond 2^63, NaN and infinities it gives some value of at least
/// 2^63 in magnitude, or 0 for NaN: the projection drops those points either
/// way (a NaN coordinate fails `x > 0` as in MATLAB, 0 fails it too).
#[inline]
fn round_half_away(v: f64) -> f64 {
    let a = v.abs();
    let t = (a as i64) as f64;
    let r = if a - t >= 0.5 { t + 1.0 } else { t };
    r.copysign(v)
}

/// BTS's `uint16(depth * 1000)`: millimetres, MATLAB's uint16 rounding (half
/// away from zero, saturating, NaN -> 0).
pub fn sync_depth_mm(depth: &[f64]) -> Vec<u16> {
    depth
        .iter()
        .map(|&m| {
            let v = (m * 1000.0).round();
            if v.is_nan() {
                0
            } else {
                v.clamp(0.0, 65535.0) as u16
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::{camera, round_half_away};

    /// Where a point of depth 0 lands: `R * 0 + T`, projected.
    fn zero_depth_target() -> (f64, f64) {
        let (t, c) = (camera::TRANSLATION, camera::RGB);
        (
            round_half_away(t[0] * c.fx / t[2] + c.cx),
            round_half_away(t[1] * c.fy / t[2] + c.cy),
        )
    }

    #[test]
    fn zero_depth_lands_outside_the_image() {
        // The skip of depth-0 points in the projection rests on this.
        let (x, y) = zero_depth_target();
        let inside = x > 0.0 && x < super::WIDTH as f64 && y > 0.0 && y < super::HEIGHT as f64;
        assert!(!inside, "({x}, {y})");
    }

    #[test]
    fn round_half_away_is_matlab_s_round() {
        let cases = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            639.5,
            479.49999999999994,
            4503599627370495.5,
            4503599627370497.0,
            1e18,
            -123.456,
        ];
        for v in cases {
            assert_eq!(round_half_away(v).to_bits(), v.round().to_bits(), "{v}");
        }
        assert!(round_half_away(f64::INFINITY) >= 9.2e18);
        assert_eq!(round_half_away(f64::NAN), 0.0);
    }
}
