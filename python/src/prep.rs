//! Files and data preparation: depth I/O in every format the CLI reads and
//! writes, the NYU toolbox fill, the evaluation crops.
use crate::convert::{as_ndarray, depth_map, depth_to_array, image_shape, rgb_image, to_array2, to_py_err};
use crate::eval::parse_enum;
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray2, PyArray3, PyUntypedArrayMethods};
use p3d_tools::depth::crop::Crop;
use p3d_tools::io::DepthScale;
use p3d_tools::prep::inpaint::{FillOptions, FillSolver};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PySlice;
use std::path::PathBuf;

/// PNG values per metre when none is given: NYU's millimetres, as `inpaint`.
const DEFAULT_PNG_SCALE: f32 = 1000.0;

fn png_scale(scale: Option<f32>) -> PyResult<DepthScale> {
    let s = scale.unwrap_or(DEFAULT_PNG_SCALE);
    if !(s > 0.0) || !s.is_finite() {
        return Err(PyValueError::new_err(format!(
            "scale must be a positive number of PNG values per metre, got {s}"
        )));
    }
    // Float files (.npy, .exr, .pfm) hold metres: the scale is the PNG's only.
    Ok(DepthScale::png(s))
}

/// Read a depth map in metres (float32, H x W) from .png, .npy, .exr or .pfm.
///
/// scale: a 16-bit PNG's values per metre (default 1000, NYU's millimetres;
/// KITTI: 256); float files hold metres. Raises OSError for a file that
/// cannot be opened, ValueError for content that is not a depth map.
///
/// Example:
///     >>> gt = p3d_tools.read_depth("sync_depth_00000.png")          # NYU, mm
///     >>> gt = p3d_tools.read_depth("0000000005.png", scale=256)     # KITTI
#[pyfunction]
#[pyo3(signature = (path, scale=None))]
pub fn read_depth<'py>(
    py: Python<'py>,
    path: PathBuf,
    scale: Option<f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let scale = png_scale(scale)?;
    let map = py
        .detach(|| p3d_tools::io::read_depth(&path, scale))
        .map_err(to_py_err)?;
    depth_to_array(py, map)
}

/// Write a depth map in metres atomically (a temporary file, then a rename);
/// the extension picks the format (.png: uint16 round(metres * scale), 0 for
/// missing; .npy, .exr, .pfm: float32 metres).
///
/// array: H x W float32/float64 metres (or uint16 stored integers at scale);
/// scale: the PNG's values per metre (default 1000).
///
/// Example:
///     >>> p3d_tools.write_depth("pred_00000.png", pred)               # mm
///     >>> p3d_tools.write_depth("pred_00000.npy", pred)               # metres
#[pyfunction]
#[pyo3(signature = (path, array, scale=None))]
pub fn write_depth(
    py: Python<'_>,
    path: PathBuf,
    array: &Bound<'_, PyAny>,
    scale: Option<f32>,
) -> PyResult<()> {
    let scale = png_scale(scale)?;
    let map = depth_map(array, "array", scale)?;
    py.detach(|| p3d_tools::io::write_depth(&path, &map, scale))
        .map_err(to_py_err)
}

/// Read an RGB image (.png or .jpg, decoded as the CLI decodes it) as an
/// H x W x 3 uint8 array: the rgb argument fill_depth takes.
///
/// Example:
///     >>> rgb = p3d_tools.read_rgb("rgb_00000.png")
///     >>> rgb.shape, rgb.dtype
///     ((480, 640, 3), dtype('uint8'))
#[pyfunction]
pub fn read_rgb<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let img = py.detach(|| p3d_tools::io::read_rgb(&path)).map_err(to_py_err)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let a = Array3::from_shape_vec((h, w, 3), img.into_raw())
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

/// Fill the holes of a raw depth map: the NYU toolbox's colorization
/// (fill_depth_colorization.m), solved exactly, as `p3d-tools inpaint`.
///
/// rgb: H x W x 3 uint8; depth: H x W metres (float32/float64; 0, 10 m and
/// NaN are missing) or uint16 stored integers divided by scale (default
/// 1000); alpha: the data term's weight; paste_known: copy measured depths
/// back (not the toolbox's behaviour). Returns float64 metres (the CLI's
/// output files hold these values as float32).
///
/// Example:
///     >>> rgb = p3d_tools.read_rgb("rgb_00000.png")
///     >>> raw = p3d_tools.read_depth("raw_depth_00000.png")
///     >>> filled = p3d_tools.fill_depth(rgb, raw)
#[pyfunction]
#[pyo3(signature = (rgb, depth, scale=None, alpha=1.0, paste_known=false))]
pub fn fill_depth<'py>(
    py: Python<'py>,
    rgb: &Bound<'py, PyAny>,
    depth: &Bound<'py, PyAny>,
    scale: Option<f32>,
    alpha: f64,
    paste_known: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let scale = png_scale(scale)?;
    let (h, w, rgb) = rgb_image(rgb, "rgb")?;
    let raw = depth_map(depth, "depth", scale)?;
    if raw.shape() != (h, w) {
        return Err(PyValueError::new_err(format!(
            "rgb is {h}x{w} but depth is {}x{}",
            raw.height(),
            raw.width()
        )));
    }
    let opts = FillOptions {
        alpha,
        paste_known,
        ..Default::default()
    };
    // One frame: the solver's parallel path, as `inpaint --rgb ... --depth ...` runs it.
    let filled = py
        .detach(|| FillSolver::new(w, h).and_then(|s| s.fill(&rgb, raw.data(), &opts)))
        .map_err(|e| PyValueError::new_err(format!("depth: {e}")))?;
    to_array2(py, h, w, filled)
}

/// The evaluation crop `name` of an H x W (or H x W x C) array, as a view:
/// eigen-nyu (rows 45:471, cols 41:601 of 480x640), eigen-nyu-toolbox,
/// garg, eigen-kitti (fractions of the size), kb (the 352x1216 KITTI
/// benchmark window), none.
///
/// Example:
///     >>> p3d_tools.crop(np.zeros((480, 640)), "eigen-nyu").shape
///     (426, 560)
#[pyfunction]
pub fn crop<'py>(array: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    let c: Crop = parse_enum("name", name)?;
    let arr = as_ndarray(array, "array")?;
    let shape = arr.shape();
    let (h, w) = match shape {
        [h, w, ..] if shape.len() <= 3 => (*h, *w),
        _ => image_shape(shape, "array")?,
    };
    let r = c.rect(h, w).map_err(to_py_err)?;
    // A numpy slice: a view of the input, any dtype, channels kept.
    let py = array.py();
    let rows = PySlice::new(py, r.top as isize, r.bottom as isize, 1);
    let cols = PySlice::new(py, r.left as isize, r.right as isize, 1);
    arr.get_item((rows, cols))
}

/// A depth map nearest-resized to width x height, as `p3d-tools resize --to
/// WxH` resizes depth: the centre-aligned rule src = floor((dst + 0.5) * in /
/// out), values never averaged, so holes (0, NaN) stay holes and edges stay
/// sharp.
///
/// array: H x W float32/float64 metres or uint16 stored integers divided by
/// scale (default 1000). Returns float32 metres, height x width.
///
/// Example:
///     >>> small = p3d_tools.resize_depth(np.ones((968, 1296), np.float32), 640, 480)
///     >>> small.shape
///     (480, 640)
#[pyfunction]
#[pyo3(signature = (array, width, height, scale=None))]
pub fn resize_depth<'py>(
    py: Python<'py>,
    array: &Bound<'py, PyAny>,
    width: usize,
    height: usize,
    scale: Option<f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    if width == 0 || height == 0 {
        return Err(PyValueError::new_err(format!(
            "width and height must be at least 1, got {width}x{height}"
        )));
    }
    let scale = png_scale(scale)?;
    let map = depth_map(array, "array", scale)?;
    let out = py.detach(|| p3d_tools::depth::resize::resize_depth(&map, width, height));
    depth_to_array(py, out)
}
