//! The P3Depth network from Python: the checkpoint loaded as `p3d-tools infer`
//! loads it, an image framed as `infer --dataset` frames it, every output the
//! CLI can save returned as numpy arrays.
use crate::convert::{depth_to_array, rgb_image, to_py_err};
use crate::eval::parse_enum;
use numpy::ndarray::{Array2, Array3};
use numpy::IntoPyArray;
use p3d_core::{map_to_vec, offsets_to_vecs, Device, P3DepthConfig};
use p3d_tools::infer::Framing;
use p3d_tools::DepthMap;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

fn core_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{e}"))
}

/// The P3Depth network (Patil et al., CVPR 2022) on the CPU, loaded from a
/// checkpoint as `p3d-tools infer --checkpoint` loads it: .ckpt (PyTorch
/// Lightning), .pth (a state dict, plain or wrapped) or .safetensors, with a
/// `net.`, `module.` or no key prefix; the backbone and the multi-scale
/// guidance are read from the weights.
///
/// threads: the worker threads of the forward (default: rayon's global pool,
/// one per core); dataset: "nyu" or "kitti", the defaults of MAX_DEPTH (10 or
/// 80 m, as `infer --dataset`); max_depth: MAX_DEPTH in metres;
/// refinement_steps: ITERATIVE_REFINEMENT (default 3).
///
/// Example:
///     >>> model = p3d_tools.P3Depth("p3depth_nyu.ckpt", threads=8)
///     >>> out = model.predict(p3d_tools.read_rgb("rgb_00000.png"), dataset="nyu")
///     >>> out["depth"].shape, out["planes"].shape
///     ((480, 640), (428, 560, 4))
#[pyclass(name = "P3Depth", frozen, module = "p3d_tools")]
pub struct PyP3Depth {
    model: p3d_core::P3Depth,
    pool: Option<rayon::ThreadPool>,
    checkpoint: PathBuf,
}

impl PyP3Depth {
    fn in_pool<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(p) => p.install(f),
            None => f(),
        }
    }
}

fn framing(dataset: Option<&str>) -> PyResult<Framing> {
    match dataset {
        None => Ok(Framing::None),
        Some(d) => parse_enum("dataset", d),
    }
}

#[pymethods]
impl PyP3Depth {
    #[new]
    #[pyo3(signature = (checkpoint, threads=None, *, dataset=None, max_depth=None, refinement_steps=3))]
    fn new(
        py: Python<'_>,
        checkpoint: PathBuf,
        threads: Option<usize>,
        dataset: Option<&str>,
        max_depth: Option<f64>,
        refinement_steps: usize,
    ) -> PyResult<Self> {
        let framing = framing(dataset)?;
        let mut cfg = match framing {
            Framing::Kitti => P3DepthConfig::kitti(),
            _ => P3DepthConfig::nyu(),
        };
        cfg.max_depth = max_depth.unwrap_or(framing.max_depth());
        cfg.iterative_refinement = refinement_steps;
        let pool = match threads {
            Some(0) => return Err(PyValueError::new_err("threads must be at least 1")),
            Some(n) => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?,
            ),
            None => None,
        };
        if !checkpoint.exists() {
            return Err(PyOSError::new_err(format!(
                "checkpoint {}: no such file",
                checkpoint.display()
            )));
        }
        let load = || p3d_core::load_model_auto(&checkpoint, &cfg, &Device::Cpu);
        let model = py
            .detach(|| match &pool {
                Some(p) => p.install(load),
                None => load(),
            })
            .map_err(|e| PyValueError::new_err(format!("loading {}: {e}", checkpoint.display())))?;
        Ok(Self {
            model,
            pool,
            checkpoint,
        })
    }

    /// Depth for one H x W x 3 uint8 RGB image, framed as `p3d-tools infer
    /// --dataset` frames it: "nyu" (a 480x640 image; the Eigen crop goes in,
    /// the output comes back on the 480x640 canvas, 0 outside the crop),
    /// "kitti" (the 352x1216 KITTI-benchmark window in and out), None (the
    /// whole image; the output nearest-resized to its size).
    ///
    /// Returns a dict of numpy float32 arrays, the values `infer` writes:
    /// "depth" (metres, framed as above: infer's output file), and at the
    /// network's output resolution h x w (`--save init,confidence,offsets,planes`):
    /// "depth_init" (depth of the planes at each pixel), "confidence" (h x w
    /// in [0, 1], None for a model without one), "offsets" (h x w x 2,
    /// normalised grid units, x first), "planes" (h x w x 4: p, q, r, s).
    ///
    /// Example:
    ///     >>> out = model.predict(rgb, dataset="nyu")
    ///     >>> p3d_tools.evaluate(gt, out["depth"], dataset="nyu")["abs_rel"]
    #[pyo3(signature = (rgb, dataset=None))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        rgb: &Bound<'py, PyAny>,
        dataset: Option<&str>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let framing = framing(dataset)?;
        let (h, w, data) = rgb_image(rgb, "rgb")?;
        let img = image::RgbImage::from_raw(w as u32, h as u32, data)
            .ok_or_else(|| PyValueError::new_err("rgb: size does not match its data"))?;
        let place = framing
            .placement(h, w)
            .map_err(|e| PyValueError::new_err(format!("rgb: {e}").replace("--dataset", "dataset=")))?;
        let cut = place.cut(&img).map_err(to_py_err)?;
        type Outs = (
            DepthMap,
            (usize, usize, Vec<f32>),
            Option<(usize, usize, Vec<f32>)>,
            (usize, usize, Vec<f32>, Vec<f32>),
            Vec<(usize, usize, Vec<f32>)>,
        );
        let run = || -> Result<Outs, PyErr> {
            let out = self
                .model
                .infer_rgb8(cut.as_raw(), cut.height() as usize, cut.width() as usize)
                .map_err(core_err)?;
            let (oh, ow, depth) = map_to_vec(&out.depth_final).map_err(core_err)?;
            let depth = DepthMap::new(ow, oh, depth)
                .and_then(|d| place.place(&d))
                .map_err(to_py_err)?;
            let init = map_to_vec(&out.depth_init).map_err(core_err)?;
            let conf = match &out.confidence {
                Some(c) => Some(map_to_vec(c).map_err(core_err)?),
                None => None,
            };
            let offs = offsets_to_vecs(&out.offset_refined).map_err(core_err)?;
            let planes = [&out.p, &out.q, &out.r, &out.s]
                .iter()
                .map(|t| map_to_vec(t))
                .collect::<Result<Vec<_>, _>>()
                .map_err(core_err)?;
            Ok((depth, init, conf, offs, planes))
        };
        let (depth, init, conf, offs, planes) = py.detach(|| self.in_pool(run))?;
        let d = PyDict::new(py);
        d.set_item("depth", depth_to_array(py, depth)?)?;
        let plane = |(h, w, v): (usize, usize, Vec<f32>)| -> PyResult<_> {
            Ok(Array2::from_shape_vec((h, w), v)
                .map_err(|e| PyValueError::new_err(e.to_string()))?
                .into_pyarray(py))
        };
        d.set_item("depth_init", plane(init)?)?;
        match conf {
            Some(c) => d.set_item("confidence", plane(c)?)?,
            None => d.set_item("confidence", py.None())?,
        }
        let channels = |h: usize, w: usize, chans: &[&[f32]]| -> PyResult<_> {
            let n = chans.len();
            let mut v = Vec::with_capacity(h * w * n);
            for i in 0..h * w {
                v.extend(chans.iter().map(|c| c[i]));
            }
            Ok(Array3::from_shape_vec((h, w, n), v)
                .map_err(|e| PyValueError::new_err(e.to_string()))?
                .into_pyarray(py))
        };
        let (oh, ow, dx, dy) = offs;
        d.set_item("offsets", channels(oh, ow, &[&dx, &dy])?)?;
        let (ph, pw) = (planes[0].0, planes[0].1);
        let chans: Vec<&[f32]> = planes.iter().map(|m| m.2.as_slice()).collect();
        d.set_item("planes", channels(ph, pw, &chans)?)?;
        Ok(d)
    }

    /// MAX_DEPTH in metres.
    #[getter]
    fn max_depth(&self) -> f64 {
        self.model.config().max_depth
    }

    fn __repr__(&self) -> String {
        let c = self.model.config();
        format!(
            "P3Depth({:?}, backbone={:?}, max_depth={}, refinement_steps={})",
            self.checkpoint.display().to_string(),
            c.backbone,
            c.max_depth,
            c.iterative_refinement
        )
    }
}

/// Write the deterministic test weights `p3d-testweights-v1` (a full
/// ResNet-101 P3Depth built from the forward fixture's tensors) as
/// .safetensors: the fixture the tests compare `predict` with `infer` on.
#[pyfunction]
pub fn _write_testweights(py: Python<'_>, fixture: PathBuf, path: PathBuf) -> PyResult<()> {
    py.detach(|| {
        let sd = p3d_core::testweights_from_file(&fixture, &P3DepthConfig::nyu())?;
        p3d_core::weights::save_safetensors(&sd, &path)
    })
    .map_err(core_err)
}
