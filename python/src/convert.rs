//! Python values in and out: depth arrays (numpy or anything `numpy.asarray`
//! takes), the library's errors as Python exceptions, JSON documents as dicts.
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods};
use p3d_tools::io::DepthScale;
use p3d_tools::{DepthMap, DepthView};
use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use serde_json::Value;

/// The library's error as the exception a Python user expects: the operating
/// system's refusals as OSError, everything else (bad content, inputs that do
/// not go together) as ValueError. The message is the CLI's.
pub fn to_py_err(e: p3d_tools::Error) -> PyErr {
    match e {
        p3d_tools::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// Any array-like as a numpy array, without a copy where its memory allows:
/// torch CPU tensors, lists and objects with `__array__` go through
/// `numpy.asarray`, objects that only speak DLPack (`__dlpack__`) through
/// `numpy.from_dlpack`. A numpy array is kept as it is.
pub fn as_ndarray<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyUntypedArray>> {
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        return Ok(a.clone());
    }
    let np = obj.py().import("numpy")?;
    let dlpack_only = !obj.hasattr("__array__")? && obj.hasattr("__dlpack__")?;
    let (how, a) = if dlpack_only {
        ("numpy.from_dlpack", np.call_method1("from_dlpack", (obj,)))
    } else {
        ("numpy.asarray", np.call_method1("asarray", (obj,)))
    };
    let a = a.map_err(|e| {
        PyTypeError::new_err(format!(
            "{name} must be a numpy array (or convertible with numpy.asarray or numpy.from_dlpack), got {}; \
             {how} says: {e}",
            type_name(obj)
        ))
    })?;
    Ok(a.cast_into::<PyUntypedArray>()?)
}

pub fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "object".into())
}

fn shape_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    format!("({})", parts.join(", "))
}

/// (height, width) of an H x W or H x W x 1 array.
pub fn image_shape(shape: &[usize], name: &str) -> PyResult<(usize, usize)> {
    match shape {
        [h, w] | [h, w, 1] => Ok((*h, *w)),
        _ => Err(PyValueError::new_err(format!(
            "{name} must be a depth map of shape H x W or H x W x 1, got shape {}",
            shape_text(shape)
        ))),
    }
}

/// The values in C (row-major) order, copied: a C-contiguous array as one
/// slice, any other layout (transposed, sliced, negative strides) element by
/// element.
fn collect<T: numpy::Element + Copy, U>(a: &PyReadonlyArrayDyn<'_, T>, f: impl Fn(T) -> U) -> Vec<U> {
    // as_slice also accepts Fortran order (memory order, not C order): test C first.
    match a.is_c_contiguous().then(|| a.as_slice().ok()).flatten() {
        Some(s) => s.iter().map(|&v| f(v)).collect(),
        None => a.as_array().iter().map(|&v| f(v)).collect(),
    }
}

/// A depth map as the scorer reads it: a float32 C-contiguous array in
/// metres borrowed as it is (no copy), anything else converted into a map of
/// its own.
pub enum DepthInput<'py> {
    Borrowed {
        array: PyReadonlyArrayDyn<'py, f32>,
        width: usize,
        height: usize,
    },
    Owned(DepthMap),
}

impl DepthInput<'_> {
    /// The values, row-major. A borrowed array must not be written to by
    /// another Python thread while it is scored with the GIL released (the
    /// rule numpy's own GIL-free loops ask of their callers).
    pub fn view(&self) -> DepthView<'_> {
        match self {
            DepthInput::Borrowed { array, width, height } => {
                let data = array.as_slice().expect("checked C-contiguous when borrowed");
                DepthView::new(*width, *height, data).expect("checked H x W when borrowed")
            }
            DepthInput::Owned(map) => map.view(),
        }
    }

    pub fn into_map(self) -> DepthMap {
        match self {
            DepthInput::Owned(map) => map,
            borrowed => borrowed.view().to_map(),
        }
    }
}

/// One depth map in metres from float32, float64 (cast to float32, as
/// `astype(np.float32)`) or uint16 (stored integers) input. The division by
/// the scale is the file readers': `value as f32 / scale` for uint16 (the PNG
/// reader), `value /= scale` for floats only where the scale is not 1. A
/// float32 C-contiguous array with scale 1 is borrowed, not copied.
pub fn depth_input<'py>(obj: &Bound<'py, PyAny>, name: &str, scale: DepthScale) -> PyResult<DepthInput<'py>> {
    let arr = as_ndarray(obj, name)?;
    let (h, w) = image_shape(arr.shape(), name)?;
    let data: Vec<f32> = if let Ok(a) = arr.extract::<PyReadonlyArrayDyn<'py, f32>>() {
        // as_slice also accepts Fortran order (memory order, not C order): test C first.
        if scale.float == 1.0 && a.is_c_contiguous() && a.as_slice().is_ok() {
            return Ok(DepthInput::Borrowed {
                array: a,
                width: w,
                height: h,
            });
        }
        scaled(collect(&a, |v| v), scale.float)
    } else if let Ok(a) = arr.extract::<PyReadonlyArrayDyn<f64>>() {
        scaled(collect(&a, |v| v as f32), scale.float)
    } else if let Ok(a) = arr.extract::<PyReadonlyArrayDyn<u16>>() {
        let s = scale.png;
        collect(&a, |v| v as f32 / s)
    } else {
        return Err(PyTypeError::new_err(format!(
            "{name} must have dtype float32, float64 or uint16 (uint16: stored integers, divided by the scale), got {}",
            arr.dtype()
        )));
    };
    Ok(DepthInput::Owned(DepthMap::new(w, h, data).map_err(to_py_err)?))
}

/// [`depth_input`] as a map of its own (for the functions that keep or change it).
pub fn depth_map(obj: &Bound<'_, PyAny>, name: &str, scale: DepthScale) -> PyResult<DepthMap> {
    Ok(depth_input(obj, name, scale)?.into_map())
}

fn scaled(mut v: Vec<f32>, scale: f32) -> Vec<f32> {
    if scale != 1.0 {
        // Division, not multiplication by 1/scale: the file readers' arithmetic.
        v.iter_mut().for_each(|x| *x /= scale);
    }
    v
}

/// An H x W x 3 uint8 RGB image, row-major interleaved (the image crate's layout).
pub fn rgb_image(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(usize, usize, Vec<u8>)> {
    let arr = as_ndarray(obj, name)?;
    let (h, w) = match arr.shape() {
        [h, w, 3] => (*h, *w),
        s => {
            return Err(PyValueError::new_err(format!(
                "{name} must be an RGB image of shape H x W x 3, got shape {}",
                shape_text(s)
            )))
        }
    };
    let a = arr
        .extract::<PyReadonlyArrayDyn<u8>>()
        .map_err(|_| PyTypeError::new_err(format!("{name} must have dtype uint8, got {}", arr.dtype())))?;
    Ok((h, w, collect(&a, |v| v)))
}

/// An owned H x W buffer as a numpy array, handed over without a copy.
pub fn to_array2<'py, T: numpy::Element>(
    py: Python<'py>,
    h: usize,
    w: usize,
    data: Vec<T>,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    let a = Array2::from_shape_vec((h, w), data).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

pub fn depth_to_array<'py>(py: Python<'py>, map: DepthMap) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let (h, w) = map.shape();
    to_array2(py, h, w, map.into_data())
}

/// A JSON document as Python objects, keys in the document's order; numbers
/// as int where the document holds an integer, else float (the same values
/// `json.loads` gives for the CLI's output).
pub fn json_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => (*b).into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_u64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => s.as_str().into_pyobject(py)?.into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(json_to_py(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, item) in map {
                dict.set_item(k, json_to_py(py, item)?)?;
            }
            dict.into_any()
        }
    })
}

/// Test hook: whether `array` is scored in place (borrowed) by evaluate and
/// the Evaluator, rather than converted into a map of its own first.
#[pyfunction]
#[pyo3(signature = (array, scale=None))]
pub fn _scored_in_place(array: &Bound<'_, PyAny>, scale: Option<f32>) -> PyResult<bool> {
    let scale = match scale {
        Some(s) => DepthScale { png: s, float: s },
        None => DepthScale::png(1000.0),
    };
    Ok(matches!(
        depth_input(array, "array", scale)?,
        DepthInput::Borrowed { .. }
    ))
}
