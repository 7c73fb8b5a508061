//! The Kinect calibration of NYU Depth v2, the toolbox's `camera_params.m`.
//!
//! The values are the toolbox's, digit for digit (17 significant digits, more
//! than a double needs, kept so that they can be compared with the file). Two
//! of its conventions are odd and copied as they are (see [`rotation`] and
//! [`TRANSLATION`]).
#![allow(clippy::excessive_precision)]

/// Frame size of every raw dump (the toolbox asserts it).
pub const WIDTH: usize = 640;
pub const HEIGHT: usize = 480;

/// `maxDepth`: metres beyond this are clamped to it.
pub const MAX_DEPTH: f64 = 10.0;

/// `depthParam1`, `depthParam2`: metres = P1 / (P2 - disparity).
pub const DEPTH_PARAM1: f64 = 351.3;
pub const DEPTH_PARAM2: f64 = 1092.5;

/// A camera's pinhole intrinsics and Bouguet (Caltech toolbox) distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// k1, k2, p1, p2, k3, in the toolbox's `kc` order.
    pub kc: [f64; 5],
}

/// The colour camera.
pub const RGB: Intrinsics = Intrinsics {
    fx: 5.1885790117450188e+02,
    fy: 5.1946961112127485e+02,
    cx: 3.2558244941119034e+02,
    cy: 2.5373616633400465e+02,
    kc: [
        2.0796615318809061e-01,
        -5.8613825163911781e-01,
        7.2231363135888329e-04,
        1.0479627195765181e-03,
        4.9856986684705107e-01,
    ],
};

/// The depth (infrared) camera.
pub const DEPTH: Intrinsics = Intrinsics {
    fx: 5.8262448167737955e+02,
    fy: 5.8269103270988637e+02,
    cx: 3.1304475870804731e+02,
    cy: 2.3844389626620386e+02,
    kc: [
        -9.9897236553084481e-02,
        3.9065324602765344e-01,
        1.9290592870229277e-03,
        -1.9422022475975055e-03,
        -5.1031725053400578e-01,
    ],
};

/// `camera_params.m`'s nine rotation numbers, in the order it lists them.
const ROTATION_LIST: [f64; 9] = [
    9.9997798940829263e-01,
    5.0518419386157446e-03,
    4.3011152014118693e-03,
    -5.0359919480810989e-03,
    9.9998051861143999e-01,
    -3.6879781309514218e-03,
    -4.3196624923060242e-03,
    3.6662365748484798e-03,
    9.9998394948385538e-01,
];

/// The depth-to-colour translation, as the column vector the toolbox adds:
/// quirk of `depth_world2rgb_world.m`, which builds `T = [t_x; t_z; t_y]`, so
/// the second entry is `t_z` and the third `t_y`. Copied as it is: BTS's frames
/// were projected with it.
pub const TRANSLATION: [f64; 3] = [
    2.5031875059141302e-02,  // t_x
    -2.9342312935846411e-04, // t_z
    6.6238747008330102e-04,  // t_y
];

/// The depth-to-colour rotation R (row-major) as `camera_params.m` makes it:
/// `R0 = -reshape(list, [3 3])` (MATLAB fills column by column), then
/// `R = inv(R0')`. Quirk: the negated matrix and the inverse of the transpose
/// are the toolbox's; the inverse is formed numerically, as MATLAB does.
pub fn rotation() -> [[f64; 3]; 3] {
    // R0' (the transpose of the column-filled matrix) is the list filled row by row.
    let mut r0t = [[0.0; 3]; 3];
    for (k, v) in ROTATION_LIST.iter().enumerate() {
        r0t[k / 3][k % 3] = -v;
    }
    invert(r0t)
}

/// A 3x3 inverse by LU with partial pivoting, as LAPACK's `dgetrf` + `dgetri`
/// (MATLAB's `inv`) form it: the rounding is theirs to the last bits or so,
/// which is far below what the projection's rounding can see (margins of
/// 1e-7 pixel, the golden README).
#[allow(clippy::needless_range_loop)] // the textbook indices read best here
pub(crate) fn invert(a: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut lu = a;
    let mut perm = [0usize, 1, 2];
    for col in 0..3 {
        let pivot = (col..3)
            .max_by(|&i, &j| lu[i][col].abs().total_cmp(&lu[j][col].abs()))
            .unwrap_or(col);
        lu.swap(col, pivot);
        perm.swap(col, pivot);
        for row in col + 1..3 {
            lu[row][col] /= lu[col][col];
            for k in col + 1..3 {
                lu[row][k] -= lu[row][col] * lu[col][k];
            }
        }
    }
    // Solve LU x = P e_j for each column j.
    let mut inv = [[0.0; 3]; 3];
    for j in 0..3 {
        let mut x = [0.0; 3];
        for (i, xi) in x.iter_mut().enumerate() {
            *xi = if perm[i] == j { 1.0 } else { 0.0 };
        }
        for i in 0..3 {
            for k in 0..i {
                x[i] -= lu[i][k] * x[k];
            }
        }
        for i in (0..3).rev() {
            for k in i + 1..3 {
                x[i] -= lu[i][k] * x[k];
            }
            x[i] /= lu[i][i];
        }
        for i in 0..3 {
            inv[i][j] = x[i];
        }
    }
    inv
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rotation_is_a_rotation_close_to_minus_the_identity() {
        let r = rotation();
        for (i, row) in r.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let want = if i == j { -1.0 } else { 0.0 };
                assert!((v - want).abs() < 0.01, "R[{i}][{j}] = {v}");
            }
        }
        // inv(R0') of a near-orthogonal R0 is R0 itself to ~1e-6.
        let r0 = |i: usize, j: usize| -ROTATION_LIST[j * 3 + i];
        for (i, row) in r.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                assert!((v - r0(i, j)).abs() < 1e-4);
            }
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn invert_inverts() {
        let a = [[2.0, 1.0, 0.5], [0.0, 3.0, 1.0], [1.0, 0.0, 4.0]];
        let inv = invert(a);
        for i in 0..3 {
            for j in 0..3 {
                let s: f64 = (0..3).map(|k| a[i][k] * inv[k][j]).sum();
                assert!((s - f64::from(i == j)).abs() < 1e-14);
            }
        }
    }
}
