//! The official KITTI depth-prediction benchmark, as its devkit computes it
//! (`devkit_depth.zip`: `cpp/evaluate_depth.cpp` `depthError`, `cpp/io_depth.h`
//! `interpolateBackground`, `cpp/utils.h` `statMean`), so that `eval --protocol
//! kitti-devkit` gives the numbers of the KITTI evaluation server.
//!
//! It differs from the Eigen-style protocols in four ways, each copied here:
//! 1. the prediction's missing pixels (0) are filled by `interpolateBackground`
//!    before scoring ([`interpolate_background`]);
//! 2. its nine metrics are its own ([`NAMES`]): `squared_relative` is
//!    mean(((g - p) / g)^2), not Eigen's mean((g - p)^2 / g); the inverse-depth
//!    errors are in 1/m;
//! 3. every ground-truth pixel with a value counts: no caps, no crop;
//! 4. the arithmetic is the devkit's: float32 sums over the pixels with the
//!    columns outer and the rows inner, double logarithms and inverses rounded to
//!    float32, the dataset figure a float32 sum over images ([`mean`]). This moves
//!    results in the 4th-5th significant digit against float64 and gives NaN where
//!    the devkit does (float32 cancellation in the scale-invariant error; a row
//!    that has no prediction stays invalid, -1 m, after the interpolation).

use crate::eval::pairs::Pairing;
use std::path::Path;

/// The devkit's metrics, in its order and with the names of the golden data.
pub const NAMES: [&str; 9] = [
    "mae",
    "rmse",
    "inverse_mae",
    "inverse_rmse",
    "log_mae",
    "log_rmse",
    "scale_invariant_log",
    "abs_relative",
    "squared_relative",
];

/// The server's columns: (name, metric index, factor). SILog, sqErrorRel and
/// absErrorRel in % (x100), iRMSE and iMAE in 1/km (x1000), MAE and RMSE in mm
/// (x1000, as the server's depth completion table prints them).
pub const SERVER_COLUMNS: [(&str, usize, f64); 7] = [
    ("SILog", 6, 100.0),
    ("sqErrorRel", 8, 100.0),
    ("absErrorRel", 7, 100.0),
    ("iRMSE", 3, 1000.0),
    ("iMAE", 2, 1000.0),
    ("MAE", 0, 1000.0),
    ("RMSE", 1, 1000.0),
];

/// The devkit's value of a pixel that has no depth.
const INVALID: f32 = -1.0;

/// One image's result: the nine float32 values and what explains a NaN.
#[derive(Clone, Debug, PartialEq)]
pub struct DevkitScore {
    pub values: [f32; 9],
    /// Ground-truth pixels scored.
    pub n_gt_valid: usize,
    /// Ground-truth pixels where the prediction is still invalid after the
    /// interpolation (they make the log errors NaN).
    pub n_invalid_after_interpolation: usize,
    /// Why a value is NaN, in the devkit's terms; `None` when none is.
    pub nan_reason: Option<String>,
}

/// `DepthImage::interpolateBackground` (io_depth.h) on a row-major prediction
/// whose invalid pixels are negative. Rows first: a run of invalid pixels with
/// valid ones on both sides takes the smaller of its two neighbours (a run
/// that starts at column 0 is left to the next step); then the row's first
/// valid value fills the pixels before it and its last valid value those after
/// it. Then columns: the first and the last row with a value fill the rows
/// above and below them. An all-invalid row between two rows with values stays
/// invalid, as in the devkit.
pub fn interpolate_background(d: &mut [f32], width: usize, height: usize) {
    let valid = |x: f32| x >= 0.0;
    for row in d.chunks_exact_mut(width).take(height) {
        let mut count = 0usize;
        for u in 0..width {
            if valid(row[u]) {
                if count >= 1 {
                    let (u1, u2) = (u - count, u - 1);
                    // The devkit's condition `u1 > 0 && u2 < width - 1`.
                    if u1 > 0 && u2 + 1 < width {
                        let fill = row[u1 - 1].min(row[u2 + 1]);
                        row[u1..=u2].fill(fill);
                    }
                }
                count = 0;
            } else {
                count += 1;
            }
        }
        if let Some(first) = row.iter().position(|&x| valid(x)) {
            let v = row[first];
            row[..first].fill(v);
        }
        if let Some(last) = row.iter().rposition(|&x| valid(x)) {
            let v = row[last];
            row[last + 1..].fill(v);
        }
    }
    for u in 0..width {
        let at = |v: usize| v * width + u;
        if let Some(first) = (0..height).find(|&v| valid(d[at(v)])) {
            let x = d[at(first)];
            for v in 0..first {
                d[at(v)] = x;
            }
        }
        if let Some(last) = (0..height).rev().find(|&v| valid(d[at(v)])) {
            let x = d[at(last)];
            for v in last + 1..height {
                d[at(v)] = x;
            }
        }
    }
}

/// `depthError`: the nine metrics of one image. `gt` and `pred` are row-major
/// `height x width` metres of the same size; a ground truth counts where it is
/// positive (the devkit reads 0 as no value), a prediction is a value where it
/// is positive and finite, and is interpolated elsewhere. `Err` where no
/// ground-truth pixel has a value (the devkit stops: "Ground truth defect").
pub fn score(gt: &[f32], pred: &[f32], width: usize, height: usize) -> Result<DevkitScore, String> {
    assert_eq!(gt.len(), width * height);
    assert_eq!(pred.len(), width * height);
    let mut ipol: Vec<f32> = pred
        .iter()
        .map(|&p| if p > 0.0 && p.is_finite() { p } else { INVALID })
        .collect();
    interpolate_background(&mut ipol, width, height);

    let mut e = [0.0f32; 9];
    let mut log_sum = 0.0f32;
    let (mut n, mut invalid) = (0usize, 0usize);
    // Columns outer, rows inner: the devkit's order, which moves the float32
    // sums at the 1e-4 level against row-major order.
    for u in 0..width {
        for v in 0..height {
            let g = gt[v * width + u];
            if !(g > 0.0) {
                continue;
            }
            let p = ipol[v * width + u];
            invalid += (p < 0.0) as usize;
            let d = (g - p).abs();
            let d_sq = d * d;
            // `fabs(1.0 / g - 1.0 / p)` and `fabs(log(g) - log(p))` in double,
            // stored as float.
            let d_inv = (1.0 / f64::from(g) - 1.0 / f64::from(p)).abs() as f32;
            let log_diff = f64::from(g).ln() - f64::from(p).ln();
            let d_log = log_diff.abs() as f32;
            e[0] += d;
            e[1] += d_sq;
            e[2] += d_inv;
            e[3] += d_inv * d_inv;
            e[4] += d_log;
            e[5] += d_log * d_log;
            log_sum = (f64::from(log_sum) + log_diff) as f32;
            e[7] += d / g;
            e[8] += d_sq / (g * g);
            n += 1;
        }
    }
    if n == 0 {
        return Err("no ground-truth pixel has a value (the devkit stops: \"Ground truth defect\")".into());
    }
    let nf = n as f32;
    let squared_log = e[5] / nf;
    let values = [
        e[0] / nf,
        (e[1] / nf).sqrt(),
        e[2] / nf,
        (e[3] / nf).sqrt(),
        e[4] / nf,
        squared_log.sqrt(),
        (squared_log - log_sum * log_sum / (nf * nf)).sqrt(),
        e[7] / nf,
        e[8] / nf,
    ];
    let nan_reason = if invalid > 0 {
        let row = empty_row(&ipol, width, height);
        Some(match row {
            Some(r) => format!(
                "row {r} has no prediction and no row pass or column pass fills it: the devkit leaves it \
                 invalid (-1 m), so at {invalid} ground-truth pixels the log errors are NaN and the \
                 absolute ones count gt + 1"
            ),
            None => format!("the prediction has no value at all: {invalid} ground-truth pixels stay invalid"),
        })
    } else if values[6].is_nan() {
        Some(
            "scale_invariant_log is NaN: in float32, mean(dlog^2) - (sum dlog / n)^2 is negative \
             (cancellation), as in the devkit"
                .to_string(),
        )
    } else {
        None
    };
    Ok(DevkitScore {
        values,
        n_gt_valid: n,
        n_invalid_after_interpolation: invalid,
        nan_reason,
    })
}

/// The first row still without a value after the interpolation.
fn empty_row(ipol: &[f32], width: usize, height: usize) -> Option<usize> {
    (0..height).find(|&v| ipol[v * width..(v + 1) * width].iter().all(|&x| x < 0.0))
}

/// The devkit's own pairing, set against `eval`'s: it takes every `*.png` of
/// each folder in byte order and pairs the i-th with the i-th, never comparing
/// names, so a missing or extra file shifts every later pair (or, with unequal
/// counts, it stops). The files are the pairing's own (paired, missing and
/// extra), so the folders are not listed again. `None` where the devkit would
/// give `pairing`'s pairs; otherwise what it would do instead, naming the first
/// file where the two part.
pub fn byte_order_divergence(pairing: &Pairing) -> Option<String> {
    let paired = pairing.pairs.iter();
    let gts = sorted_pngs(
        paired
            .clone()
            .map(|p| p.gt.as_path())
            .chain(pairing.missing.iter().map(|m| m.path.as_path()))
            .collect(),
    );
    let preds = sorted_pngs(
        paired
            .map(|p| p.pred.as_path())
            .chain(pairing.extra.iter().map(|m| m.path.as_path()))
            .collect(),
    );
    if gts.len() != preds.len() {
        return Some(format!(
            "the devkit would stop here: {} ground-truth and {} prediction PNG files (it pairs the \
             i-th file of each folder and needs equal counts)",
            gts.len(),
            preds.len()
        ));
    }
    let by_name: std::collections::HashMap<&Path, &Path> = pairing
        .pairs
        .iter()
        .map(|p| (p.gt.as_path(), p.pred.as_path()))
        .collect();
    let (g, p) = gts
        .iter()
        .zip(&preds)
        .find(|(g, p)| by_name.get(**g) != Some(*p))?;
    let ours = by_name
        .get(*g)
        .map_or("no prediction".to_string(), |q| q.display().to_string());
    Some(format!(
        "the devkit pairs files by sorted index, not by name: it would score {} against {}, \
         where eval pairs it with {} (and every later pair would shift likewise)",
        g.display(),
        p.display(),
        ours
    ))
}

/// The `.png` files among `files`, in byte order (the devkit's `alphasort`).
fn sorted_pngs(files: Vec<&Path>) -> Vec<&Path> {
    let mut v: Vec<&Path> = files
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    v.sort_by(|a, b| {
        a.as_os_str()
            .as_encoded_bytes()
            .cmp(b.as_os_str().as_encoded_bytes())
    });
    v
}

/// `statMean`: the dataset figure, a float32 sum of the per-image values in
/// order divided by the number of images (NaN propagates).
pub fn mean(images: &[[f32; 9]]) -> Option<[f32; 9]> {
    if images.is_empty() {
        return None;
    }
    let mut sum = [0.0f32; 9];
    for v in images {
        for (s, x) in sum.iter_mut().zip(v) {
            *s += x;
        }
    }
    Some(sum.map(|s| s / images.len() as f32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_follows_the_devkit_rules() {
        let x = -1.0;
        // Row 0: an interior gap takes the smaller neighbour; leading and
        // trailing runs copy the nearest value. Row 1: empty, between two rows
        // with values: stays invalid. Row 2: a gap from column 0 (u1 = 0) is
        // not interpolated but extrapolated from the first value.
        let mut d = vec![
            x, 2.0, x, x, 5.0, x, //
            x, x, x, x, x, x, //
            x, x, 3.0, x, 1.0, 4.0, //
        ];
        interpolate_background(&mut d, 6, 3);
        assert_eq!(&d[0..6], &[2.0, 2.0, 2.0, 2.0, 5.0, 5.0]);
        assert_eq!(&d[6..12], &[x; 6]);
        assert_eq!(&d[12..18], &[3.0, 3.0, 3.0, 1.0, 1.0, 4.0]);
        // Columns: empty rows above the first and below the last copy them.
        let mut d = vec![x, x, 7.0, 8.0, x, x];
        interpolate_background(&mut d, 2, 3);
        assert_eq!(d, vec![7.0, 8.0, 7.0, 8.0, 7.0, 8.0]);
    }

    #[test]
    fn an_empty_interior_row_makes_the_log_errors_nan() {
        let gt = vec![2.0f32; 6];
        let pred = vec![2.0, 2.0, 0.0, 0.0, 2.0, 2.0];
        let s = score(&gt, &pred, 2, 3).unwrap();
        assert_eq!(s.n_invalid_after_interpolation, 2);
        assert!(s.values[4].is_nan() && s.values[6].is_nan());
        // MAE counts gt + 1 at the invalid pixels: (0 + 0 + 3 + 3 + 0 + 0) / 6.
        assert_eq!(s.values[0], 1.0);
        assert!(s.nan_reason.unwrap().contains("row 1 has no prediction"));
        assert!(score(&[0.0; 4], &[1.0; 4], 2, 2).is_err());
    }

    #[test]
    fn squared_relative_is_relative_and_the_mean_is_float32() {
        let s = score(&[2.0, 4.0], &[1.0, 5.0], 2, 1).unwrap();
        // ((1/2)^2 + (1/4)^2) / 2, not Eigen's ((1)^2/2 + 1/4) / 2.
        assert_eq!(s.values[8], 0.15625);
        let m = mean(&[[1.0; 9], [f32::NAN; 9]]).unwrap();
        assert!(m[0].is_nan());
        assert_eq!(mean(&[[0.1; 9], [0.2; 9]]).unwrap()[0], (0.1f32 + 0.2f32) / 2.0);
    }
}
