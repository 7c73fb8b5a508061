//! The planarity errors (`compute_planarity_error`): each annotated plane's
//! predicted points, scaled to the ground truth's median depth on the plane,
//! back-projected, fitted with a least-squares plane; flatness is the RMS
//! distance to that plane (cm), orientation the angle to the annotated normal
//! (degrees).
use super::numpy::pairwise_sum;
use crate::eval::scaling::median;

/// The script's 5 % rule: a plane counts only with at least 5 % of a
/// 640 x 480 image's pixels valid on it. The denominator is hard-coded in the
/// script, whatever the image size.
pub const MIN_PLANE_FRACTION: f64 = 0.05;
pub const SCRIPT_IMAGE_PIXELS: f64 = 640.0 * 480.0;

/// The camera as the script reads `calib` (MATLAB layout, 1-based principal
/// point).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calib {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Calib {
    /// `calib[0,0]`, `calib[1,1]`, `calib[2,0]`, `calib[2,1]` of the row-major
    /// 3x3 `calib` (the transpose of K).
    pub fn from_matlab(calib: &[f64; 9]) -> Calib {
        Calib {
            fx: calib[0],
            fy: calib[4],
            cx: calib[6],
            cy: calib[7],
        }
    }
}

/// One plane's errors; `None` under the 5 % rule (the script's nan).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneFit {
    /// 100 x RMS distance of the scaled points to their fitted plane, cm.
    pub flatness_cm: f64,
    /// Angle between the fitted and the annotated normal, degrees in [0, 90].
    pub orientation_deg: f64,
}

/// Fits one plane. `pixels` are the (row, col) of the plane's valid pixels in
/// row-major order, `gt` and `pred` their depths (float64 of the work dtype's
/// values), `normal_gt` the table's columns 4..6 (used as stored).
pub fn fit_plane(
    pixels: &[(usize, usize)],
    gt: &[f64],
    pred: &[f64],
    calib: &Calib,
    normal_gt: [f64; 3],
) -> Option<PlaneFit> {
    let n = pixels.len();
    if (n as f64) / SCRIPT_IMAGE_PIXELS < MIN_PLANE_FRACTION {
        return None;
    }
    // Scale the prediction to the ground truth's median on this plane
    // (np.nanmedian: the mean of the two middle values for an even count, the
    // same rule as the median scaling of the papers' presets).
    let (Some(med_pred), Some(med_gt)) = (median(pred), median(gt)) else {
        return None; // a NaN ground truth (a damaged file): no fit
    };
    let ratio = med_pred / med_gt;
    // Back-projection with 1-based pixel coordinates, as the script's meshgrid.
    let points: Vec<[f64; 3]> = pixels
        .iter()
        .zip(pred)
        .map(|(&(r, c), &p)| {
            let s = p / ratio;
            let (c, r) = ((c + 1) as f64, (r + 1) as f64);
            [
                ((c - calib.cx) * s) / calib.fx,
                s,
                ((-(r - calib.cy)) * s) / calib.fy,
            ]
        })
        .collect();
    let centre: [f64; 3] = std::array::from_fn(|k| pairwise_sum(n, &|i| points[i][k]) / n as f64);
    // The covariance's eigenvector of the smallest eigenvalue is the normal of
    // the least-squares plane (PCA's third component). Centred sums keep it
    // accurate on the near-degenerate planes of a near-perfect prediction.
    let mut cov = [[0.0f64; 3]; 3];
    for a in 0..3 {
        for b in a..3 {
            let s = pairwise_sum(n, &|i| (points[i][a] - centre[a]) * (points[i][b] - centre[b]));
            cov[a][b] = s / n as f64;
            cov[b][a] = cov[a][b];
        }
    }
    let mut normal = smallest_eigenvector(cov);
    let d = -dot(normal, centre);
    let dist = |i: usize| dot(points[i], normal) + d;
    let mean_dist = pairwise_sum(n, &dist) / n as f64;
    let var = pairwise_sum(n, &|i| (dist(i) - mean_dist).powi(2)) / n as f64;
    let flatness_cm = var.sqrt() * 100.0;
    // The fitted normal's sign is arbitrary: turn it to the annotated one's side.
    if dot(normal, normal_gt) < 0.0 {
        normal = normal.map(|v| -v);
    }
    let cross = [
        normal_gt[1] * normal[2] - normal_gt[2] * normal[1],
        normal_gt[2] * normal[0] - normal_gt[0] * normal[2],
        normal_gt[0] * normal[1] - normal_gt[1] * normal[0],
    ];
    let orientation_deg =
        dot(cross, cross).sqrt().atan2(dot(normal_gt, normal)) * 180.0 / std::f64::consts::PI;
    Some(PlaneFit {
        flatness_cm,
        orientation_deg,
    })
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The unit eigenvector of a symmetric 3x3 matrix's smallest eigenvalue, by
/// cyclic Jacobi rotations (converges to full double precision in a handful of
/// sweeps).
fn smallest_eigenvector(mut a: [[f64; 3]; 3]) -> [f64; 3] {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..64 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            // signum(+0) = 1: a zero theta rotates by 45 degrees.
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A <- J^T A J, V <- V J.
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| c * rp[k] - s * rq[k]);
            a[q] = std::array::from_fn(|k| s * rp[k] + c * rq[k]);
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let k = (0..3)
        .min_by(|&i, &j| a[i][i].total_cmp(&a[j][j]))
        .expect("three");
    let e = [v[0][k], v[1][k], v[2][k]];
    let norm = dot(e, e).sqrt();
    e.map(|x| x / norm)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CALIB: Calib = Calib {
        fx: 550.0,
        fy: 550.0,
        cx: 320.5,
        cy: 240.5,
    };

    /// The z-depth of the plane n.P + d = 0 seen through pixel (r, c), in the
    /// script's frame (X right, Y forward = depth, Z up).
    fn plane_depth(n: [f64; 3], d: f64, r: usize, c: usize) -> f64 {
        let x = ((c + 1) as f64 - CALIB.cx) / CALIB.fx;
        let z = -((r + 1) as f64 - CALIB.cy) / CALIB.fy;
        -d / (n[0] * x + n[1] + n[2] * z)
    }

    fn plane_pixels() -> Vec<(usize, usize)> {
        (100..300).flat_map(|r| (100..300).map(move |c| (r, c))).collect()
    }

    #[test]
    fn an_exact_plane_is_flat_and_found_at_its_orientation() {
        let n = {
            let v = [0.3f64, -0.9, 0.2];
            let l = dot(v, v).sqrt();
            v.map(|x| x / l)
        };
        let px = plane_pixels();
        let gt: Vec<f64> = px.iter().map(|&(r, c)| plane_depth(n, 3.0, r, c)).collect();
        // A scaled prediction: the median scaling removes the scale.
        let pred: Vec<f64> = gt.iter().map(|g| 1.7 * g).collect();
        let fit = fit_plane(&px, &gt, &pred, &CALIB, n).expect("large enough");
        assert!(fit.flatness_cm < 1e-9, "{fit:?}");
        assert!(fit.orientation_deg < 1e-6, "{fit:?}");
        // The annotated normal's sign does not matter.
        let flipped = fit_plane(&px, &gt, &pred, &CALIB, n.map(|v| -v)).unwrap();
        assert!(flipped.orientation_deg < 1e-6);
    }

    #[test]
    fn a_tilted_fit_reports_the_angle_and_noise_the_rms_distance() {
        let px = plane_pixels();
        // A fronto-parallel wall at 2 m; the annotation is tilted by 10 deg.
        let gt: Vec<f64> = px.iter().map(|_| 2.0).collect();
        let t = 10f64.to_radians();
        let fit = fit_plane(&px, &gt, &gt, &CALIB, [t.sin(), -t.cos(), 0.0]).unwrap();
        assert!((fit.orientation_deg - 10.0).abs() < 1e-9, "{fit:?}");
        // +-1 cm alternating noise along the depth axis: RMS distance ~1 cm.
        let pred: Vec<f64> = (0..px.len())
            .map(|i| if i % 2 == 0 { 2.01 } else { 1.99 })
            .collect();
        let fit = fit_plane(&px, &gt, &pred, &CALIB, [0.0, -1.0, 0.0]).unwrap();
        assert!((fit.flatness_cm - 1.0).abs() < 0.01, "{fit:?}");
    }

    #[test]
    fn planes_under_five_percent_of_640x480_are_skipped() {
        let px: Vec<(usize, usize)> = (0..15359).map(|i| (i / 640, i % 640)).collect();
        let d = vec![2.0; px.len()];
        assert_eq!(fit_plane(&px, &d, &d, &CALIB, [0.0, -1.0, 0.0]), None);
        let px: Vec<(usize, usize)> = (0..15360).map(|i| (i / 640, i % 640)).collect();
        let d = vec![2.0; px.len()];
        assert!(fit_plane(&px, &d, &d, &CALIB, [0.0, -1.0, 0.0]).is_some());
    }

    #[test]
    fn jacobi_finds_the_smallest_axis() {
        let e = smallest_eigenvector([[4.0, 1.0, 0.0], [1.0, 3.0, 0.0], [0.0, 0.0, 0.5]]);
        assert!((e[2].abs() - 1.0).abs() < 1e-15 && e[0].abs() < 1e-15);
    }
}
