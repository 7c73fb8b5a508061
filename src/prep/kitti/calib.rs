//! KITTI raw calibration files (`calib_cam_to_cam.txt`, `calib_velo_to_cam.txt`)
//! read as monodepth2's `kitti_utils.read_calib_file` reads them, and the
//! projection matrix `generate_depth_map` builds from them.
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::path::Path;

/// One value of a calibration file: numbers where the whole value parsed as
/// floats, else the text (monodepth2 keeps the string and fails only when a
/// key it uses is not numeric).
#[derive(Clone, Debug, PartialEq)]
pub enum CalibValue {
    Numbers(Vec<f64>),
    Text(String),
}

/// `key: value` lines, as `read_calib_file` parses them:
/// - every line is split at its first `:`; a line without one (a blank line
///   included) is an error, as Python's tuple unpacking fails on it;
/// - the value is stripped; if it holds only `0-9 . e + - space`, it is split
///   on *single* spaces and each piece parsed as a float; if any piece fails
///   (an empty piece from two spaces, `1e`, an empty value) the text is kept;
/// - a key given twice keeps its last value (a Python dict).
pub fn parse_calib(text: &str, path: &Path) -> Result<HashMap<String, CalibValue>> {
    let mut out = HashMap::new();
    // Python's readlines() splits after each '\n'; a last line without one is
    // still a line, and there is no empty line after a final '\n'.
    for (n, line) in text.split_inclusive('\n').enumerate() {
        let Some((key, value)) = line.split_once(':') else {
            return Err(Error::format(
                path,
                format!(
                    "line {}: no `:` in {:?} (monodepth2's read_calib_file needs `key: value` on every line)",
                    n + 1,
                    line.trim_end_matches(['\n', '\r'])
                ),
            ));
        };
        let value = value.trim_matches(PY_WHITESPACE);
        let numeric = value.chars().all(|c| "0123456789.e+- ".contains(c));
        let parsed = if numeric {
            value.split(' ').map(parse_py_float).collect::<Option<Vec<f64>>>()
        } else {
            None
        };
        let v = match parsed {
            Some(v) => CalibValue::Numbers(v),
            None => CalibValue::Text(value.to_string()),
        };
        out.insert(key.to_string(), v);
    }
    Ok(out)
}

/// The characters Python's `str.strip()` removes (ASCII ones; the files are ASCII).
const PY_WHITESPACE: &[char] = &[
    ' ', '\t', '\n', '\r', '\x0b', '\x0c', '\x1c', '\x1d', '\x1e', '\x1f',
];

/// Python's `float()` on a piece made of `0-9 . e + -` only: an optional sign,
/// digits with at most one `.` (at least one digit), an optional exponent
/// `e[+-]digits`. Rust's parser agrees on all of these and on what they reject
/// except that it takes no exponent without a mantissa digit either, so the
/// grammar is checked here and the conversion (correctly rounded in both) is Rust's.
fn parse_py_float(s: &str) -> Option<f64> {
    let b = s.as_bytes();
    let mut i = 0;
    if i < b.len() && (b[i] == b'+' || b[i] == b'-') {
        i += 1;
    }
    let (mut digits, mut dot) = (0, false);
    while i < b.len() && (b[i].is_ascii_digit() || (b[i] == b'.' && !dot)) {
        if b[i] == b'.' {
            dot = true;
        } else {
            digits += 1;
        }
        i += 1;
    }
    if digits == 0 {
        return None;
    }
    if i < b.len() && b[i] == b'e' {
        i += 1;
        if i < b.len() && (b[i] == b'+' || b[i] == b'-') {
            i += 1;
        }
        let start = i;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        if i == start {
            return None;
        }
    }
    if i != b.len() {
        return None;
    }
    s.parse().ok()
}

/// Reads and parses one calibration file.
pub fn read_calib_file(path: &Path) -> Result<HashMap<String, CalibValue>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.len() > MAX_CALIB_BYTES {
        return Err(Error::format(
            path,
            format!(
                "{} bytes: not a KITTI calibration file (they are about 3 kB)",
                bytes.len()
            ),
        ));
    }
    let text = String::from_utf8(bytes)
        .map_err(|_| Error::format(path, "not text (invalid UTF-8): not a KITTI calibration file"))?;
    parse_calib(&text, path)
}

/// Far above the real files (3 kB), far below anything that would hurt.
const MAX_CALIB_BYTES: usize = 1 << 20;

/// `key`'s numbers, exactly `n` of them (monodepth2 reshapes them and fails otherwise).
fn numbers<'a>(
    calib: &'a HashMap<String, CalibValue>,
    key: &str,
    n: usize,
    path: &Path,
) -> Result<&'a [f64]> {
    match calib.get(key) {
        Some(CalibValue::Numbers(v)) if v.len() == n => Ok(v),
        Some(CalibValue::Numbers(v)) => Err(Error::format(
            path,
            format!("`{key}` has {} numbers, expected {n}", v.len()),
        )),
        Some(CalibValue::Text(t)) => Err(Error::format(
            path,
            format!("`{key}` is not a list of numbers separated by single spaces: {t:?}"),
        )),
        None => Err(Error::format(path, format!("no `{key}` line"))),
    }
}

/// What `generate_depth_map` takes from the two files for one camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Projection {
    /// M = P_rect_0C · R_rect_00 (as 4x4) · [R | T] (as 4x4): 3x4, row-major, float64.
    pub matrix: [[f64; 4]; 3],
    /// The image size, from `S_rect_02` (width, height).
    pub width: usize,
    pub height: usize,
}

impl Projection {
    /// The projection of camera `cam` (2 or 3) from the calibration folder of a date.
    ///
    /// Quirk kept (monodepth2 `generate_depth_map`): the image size is always
    /// `S_rect_02` and the rectifying rotation always `R_rect_00`, whatever the
    /// camera; only the projection `P_rect_0C` follows `cam`.
    pub fn from_calib_dir(dir: &Path, cam: u8) -> Result<Self> {
        let cam_path = dir.join("calib_cam_to_cam.txt");
        let velo_path = dir.join("calib_velo_to_cam.txt");
        let cam2cam = read_calib_file(&cam_path)?;
        let velo2cam = read_calib_file(&velo_path)?;
        Self::from_calib(&cam2cam, &cam_path, &velo2cam, &velo_path, cam)
    }

    pub fn from_calib(
        cam2cam: &HashMap<String, CalibValue>,
        cam_path: &Path,
        velo2cam: &HashMap<String, CalibValue>,
        velo_path: &Path,
        cam: u8,
    ) -> Result<Self> {
        let r = numbers(velo2cam, "R", 9, velo_path)?;
        let t = numbers(velo2cam, "T", 3, velo_path)?;
        let r_rect = numbers(cam2cam, "R_rect_00", 9, cam_path)?;
        let p = numbers(cam2cam, &format!("P_rect_0{cam}"), 12, cam_path)?;
        let s = numbers(cam2cam, "S_rect_02", 2, cam_path)?;
        // `S_rect_02[::-1].astype(np.int32)`: truncation toward zero.
        let size = |v: f64, what: &str| {
            let i = v.trunc();
            if (1.0..=65535.0).contains(&i) {
                Ok(i as usize)
            } else {
                Err(Error::format(
                    cam_path,
                    format!("`S_rect_02` {what} {v} is not an image size (1..65535)"),
                ))
            }
        };
        let (width, height) = (size(s[0], "width")?, size(s[1], "height")?);
        let mut tv = [[0.0f64; 4]; 4];
        let mut rr = [[0.0f64; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                tv[i][j] = r[3 * i + j];
                rr[i][j] = r_rect[3 * i + j];
            }
            tv[i][3] = t[i];
        }
        tv[3][3] = 1.0;
        rr[3][3] = 1.0;
        let mut pm = [[0.0f64; 4]; 3];
        for i in 0..3 {
            pm[i].copy_from_slice(&p[4 * i..4 * i + 4]);
        }
        // np.dot(np.dot(P_rect, R_cam2rect), velo2cam), each entry as `dot4`.
        let pr = matmul(&pm, &rr);
        let matrix = matmul(&pr, &tv);
        Ok(Projection {
            matrix,
            width,
            height,
        })
    }
}

fn matmul(a: &[[f64; 4]; 3], b: &[[f64; 4]; 4]) -> [[f64; 4]; 3] {
    let mut out = [[0.0; 4]; 3];
    for i in 0..3 {
        for j in 0..4 {
            out[i][j] = dot4(a[i], [b[0][j], b[1][j], b[2][j], b[3][j]]);
        }
    }
    out
}

/// One entry of a float64 `np.dot`, rounded as the reference's numpy computed it.
///
/// Quirk kept (numpy `np.dot` -> OpenBLAS `dgemm`, the Haswell kernel numpy's wheels
/// pick on AVX2 machines, where monodepth2's golden outputs were made): each dot product
/// is a chain of fused multiply-adds in k order, `fma(a3, b3, fma(a2, b2, fma(a1, b1,
/// a0 * b0)))`. Plain sums differ in the last bit in 5 of the 12 entries of the real
/// 2011_09_26 projection matrix and in about 15 % of the projected depths, which moves
/// projective depths (vel_depth=False) by an ulp. Used for the matrix and for every point.
#[inline]
pub(crate) fn dot4(a: [f64; 4], b: [f64; 4]) -> f64 {
    a[3].mul_add(b[3], a[2].mul_add(b[2], a[1].mul_add(b[1], a[0] * b[0])))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_parse_as_read_calib_file_does() {
        let p = Path::new("c.txt");
        let c = parse_calib(
            "calib_time: 09-Jan-2012 13:57:47\nR: 1 0 -2.5e-3\nS:  1 2\nE:\nX: 1.e5 .5 +3\n",
            p,
        )
        .unwrap();
        assert_eq!(c["calib_time"], CalibValue::Text("09-Jan-2012 13:57:47".into()));
        assert_eq!(c["R"], CalibValue::Numbers(vec![1.0, 0.0, -2.5e-3]));
        // Stripped first, so the double space is inside: "1 2" after strip? No:
        // strip removes the leading spaces, leaving "1 2".
        assert_eq!(c["S"], CalibValue::Numbers(vec![1.0, 2.0]));
        assert_eq!(c["E"], CalibValue::Text(String::new()));
        assert_eq!(c["X"], CalibValue::Numbers(vec![1e5, 0.5, 3.0]));
        let c = parse_calib("A: 1  2\nB: 1e\nC: -\n", p).unwrap();
        assert!(matches!(c["A"], CalibValue::Text(_)));
        assert!(matches!(c["B"], CalibValue::Text(_)));
        assert!(matches!(c["C"], CalibValue::Text(_)));
        let e = parse_calib("A: 1\n\nB: 2\n", p).unwrap_err().to_string();
        assert!(e.contains("c.txt") && e.contains("line 2"), "{e}");
    }
}
