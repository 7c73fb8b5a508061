//! `evaluate` and `Evaluator`: the CLI's presets on arrays. The flags are
//! mapped onto the library exactly as `eval`'s command line is (ProtocolFlags
//! in src/cmd/eval.rs), and the document comes from the same report code, so
//! both front ends give the same numbers and the same JSON.
use crate::convert::{depth_input, json_to_py, to_py_err, type_name, DepthInput};
use clap::ValueEnum;
use p3d_tools::depth::crop::Crop;
use p3d_tools::eval::merge::ScoreSet;
use p3d_tools::eval::metric_set::MetricSet;
use p3d_tools::eval::protocol::{parse_bands, protocol, Dataset, EvalConfig, Overrides, Split};
use p3d_tools::eval::request::{ProtocolRequest, Resolved};
use p3d_tools::eval::scaling::Scaling;
use p3d_tools::eval::{report, score_views, ImageScore, ProtocolResult};
use p3d_tools::io::DepthScale;
use p3d_tools::DepthView;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList, PyString, PyType};
use rayon::prelude::*;

/// A clap value name (case-insensitive, as the command line takes it), or a
/// ValueError that names the argument and lists the accepted values.
pub fn parse_enum<T: ValueEnum>(arg: &str, value: &str) -> PyResult<T> {
    T::from_str(value, true).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value())
            .map(|p| p.get_name().to_string())
            .collect();
        PyValueError::new_err(format!(
            "{arg}: unknown value {value:?}; expected one of {}",
            names.join(", ")
        ))
    })
}

/// `depth_bands` as the command line's text ("0,5,10") or a sequence of edges.
fn bands_text(obj: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(s.to_string());
    }
    let edges: Vec<f64> = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "depth_bands must be a string such as \"0,5,10\" or a sequence of numbers, got {}",
            type_name(obj)
        ))
    })?;
    // Rust's shortest round-trip formatting: parse_bands reads back the same f64s.
    Ok(edges.iter().map(|e| e.to_string()).collect::<Vec<_>>().join(","))
}

/// `bootstrap=` and `ci=` as `--bootstrap N` (N >= 1) and `--ci` (0 < ci < 100) take them.
pub fn check_interval(bootstrap: Option<usize>, ci: f64) -> PyResult<()> {
    if !(ci > 0.0 && ci < 100.0) {
        return Err(PyValueError::new_err(format!(
            "ci: the interval must lie strictly between 0 and 100 percent, got {ci}"
        )));
    }
    if bootstrap == Some(0) {
        return Err(PyValueError::new_err(
            "bootstrap: the number of resamples must be at least 1",
        ));
    }
    Ok(())
}

/// The preset(s), overrides and scales of one evaluation: the command line's
/// `--dataset ... --protocol ...` and the override flags, resolved by the
/// library's [`ProtocolRequest`] as the CLI resolves them.
#[derive(Clone, Debug)]
pub struct Flags {
    pub dataset: Dataset,
    pub protocol: String,
    pub resolved: Resolved,
    pub gt_scale: DepthScale,
    pub pred_scale: DepthScale,
}

/// The keyword flags (`**flags`), as Python passes them.
#[derive(Default)]
pub struct FlagArgs<'py> {
    pub split: Option<String>,
    pub crop: Option<String>,
    pub min_depth: Option<f64>,
    pub max_depth: Option<f64>,
    pub gt_min: Option<f64>,
    pub gt_max: Option<f64>,
    pub scale: Option<String>,
    pub gt_scale: Option<f32>,
    pub pred_scale: Option<f32>,
    pub depth_bands: Option<Bound<'py, PyAny>>,
    pub alignment_max_res: Option<usize>,
}

/// The flags' keywords: the CLI's override flags, spelled with underscores.
pub const FLAG_NAMES: [&str; 11] = [
    "split",
    "crop",
    "min_depth",
    "max_depth",
    "gt_min",
    "gt_max",
    "scale",
    "gt_scale",
    "pred_scale",
    "depth_bands",
    "alignment_max_res",
];

impl<'py> FlagArgs<'py> {
    /// The `**flags` of `function`: a keyword it does not know is a
    /// TypeError, as Python's own; None is "not given"; a value of the
    /// wrong type is a TypeError naming the keyword.
    pub fn from_kwargs(function: &str, kwargs: Option<&Bound<'py, PyDict>>) -> PyResult<Self> {
        let mut a = FlagArgs::default();
        let Some(kwargs) = kwargs else {
            return Ok(a);
        };
        for (key, value) in kwargs.iter() {
            let key: String = key.extract()?;
            if value.is_none() {
                continue;
            }
            fn typed<'py, T: FromPyObjectOwned<'py>>(
                key: &str,
                what: &str,
                v: &Bound<'py, PyAny>,
            ) -> PyResult<T> {
                v.extract::<T>()
                    .map_err(|_| PyTypeError::new_err(format!("{key} must be {what}, got {}", type_name(v))))
            }
            let text = |v: &Bound<'py, PyAny>| typed::<String>(&key, "a string", v);
            let number = |v: &Bound<'py, PyAny>| typed::<f64>(&key, "a number", v);
            match key.as_str() {
                "split" => a.split = Some(text(&value)?),
                "crop" => a.crop = Some(text(&value)?),
                "scale" => a.scale = Some(text(&value)?),
                "min_depth" => a.min_depth = Some(number(&value)?),
                "max_depth" => a.max_depth = Some(number(&value)?),
                "gt_min" => a.gt_min = Some(number(&value)?),
                "gt_max" => a.gt_max = Some(number(&value)?),
                "gt_scale" => a.gt_scale = Some(number(&value)? as f32),
                "pred_scale" => a.pred_scale = Some(number(&value)? as f32),
                "depth_bands" => a.depth_bands = Some(value),
                "alignment_max_res" => {
                    a.alignment_max_res = Some(typed::<usize>(&key, "a whole number >= 0", &value)?)
                }
                other => {
                    let hint = FLAG_NAMES
                        .iter()
                        .find(|n| **n == other.replace('-', "_").to_lowercase())
                        .map(|n| format!(" (did you mean {n}?)"))
                        .unwrap_or_default();
                    return Err(PyTypeError::new_err(format!(
                        "{function}() got an unexpected keyword argument {other:?}{hint}; the flags are {}",
                        FLAG_NAMES.join(", ")
                    )));
                }
            }
        }
        Ok(a)
    }
}

fn enum_flag<T: ValueEnum>(arg: &str, value: &Option<String>) -> PyResult<Option<T>> {
    value.as_deref().map(|s| parse_enum::<T>(arg, s)).transpose()
}

impl Flags {
    pub fn new(dataset: &str, protocol_name: Option<&str>, a: &FlagArgs<'_>) -> PyResult<Self> {
        let dataset: Dataset = parse_enum("dataset", dataset)?;
        let name = protocol_name.unwrap_or("p3depth").to_string();
        if dataset == Dataset::Ibims || name == "ibims" {
            return Err(PyValueError::new_err(
                "the ibims protocol scores the iBims-1 files (NAME.mat: planes, edges, masks), which arrays \
                 do not carry; run `p3d-tools eval --dataset ibims`, or convert the set (p3d-tools adapt \
                 ibims) and evaluate with dataset=\"generic\"",
            ));
        }
        // The argument named the Python way; the library then checks the same.
        for (arg, v) in [("gt_scale", a.gt_scale), ("pred_scale", a.pred_scale)] {
            if let Some(v) = v {
                if !(v > 0.0) || !v.is_finite() {
                    return Err(PyValueError::new_err(format!(
                        "{arg} must be a positive number of values per metre, got {v}"
                    )));
                }
            }
        }
        if name != "all" {
            protocol(&name).map_err(|e| PyValueError::new_err(format!("protocol: {e}")))?;
        }
        let depth_bands = a.depth_bands.as_ref().map(bands_text).transpose()?;
        if let Some(text) = &depth_bands {
            parse_bands(text).map_err(|e| PyValueError::new_err(format!("depth_bands: {e}")))?;
        }
        let request = ProtocolRequest {
            dataset,
            protocol: Some(name.clone()),
            overrides: Overrides {
                split: enum_flag::<Split>("split", &a.split)?,
                min_depth: a.min_depth,
                max_depth: a.max_depth,
                gt_min: a.gt_min,
                gt_max: a.gt_max,
                crop: enum_flag::<Crop>("crop", &a.crop)?,
                scaling: enum_flag::<Scaling>("scale", &a.scale)?,
                alignment_max_res: a.alignment_max_res,
            },
            depth_bands,
            gt_scale: a.gt_scale,
            pred_scale: a.pred_scale,
        };
        let resolved = request.resolve(true).map_err(to_py_err)?;
        let (gt_scale, pred_scale) = request.scales().map_err(to_py_err)?;
        Ok(Flags {
            dataset,
            protocol: name,
            resolved,
            gt_scale,
            pred_scale,
        })
    }

    pub fn configs(&self) -> &[EvalConfig] {
        &self.resolved.configs
    }

    fn maps<'py>(
        &self,
        gt: &Bound<'py, PyAny>,
        pred: &Bound<'py, PyAny>,
        gt_name: &str,
        pred_name: &str,
    ) -> PyResult<(DepthInput<'py>, DepthInput<'py>)> {
        Ok((
            depth_input(gt, gt_name, self.gt_scale)?,
            depth_input(pred, pred_name, self.pred_scale)?,
        ))
    }

    /// Every config's score of one pair, or the first reason one failed.
    fn score_all(&self, gt: DepthView<'_>, pred: DepthView<'_>) -> Result<Vec<ImageScore>, String> {
        self.configs()
            .iter()
            .map(|c| score_views(gt, pred, c).map_err(|why| format!("{} protocol: {why}", c.protocol.name)))
            .collect()
    }
}

/// One image's figures: the metric set's nine names (NaN kept as float NaN)
/// and the valid pixel count.
fn score_dict<'py>(py: Python<'py>, set: MetricSet, s: &ImageScore) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, v) in set.names().iter().zip(s.metrics.values()) {
        d.set_item(*name, v)?;
    }
    d.set_item("valid_pixels", s.valid_pixels)?;
    Ok(d)
}

/// The result of `evaluate`: one dict, or with protocol="all" one per preset.
fn scores_to_py<'py>(py: Python<'py>, flags: &Flags, scores: &[ImageScore]) -> PyResult<Bound<'py, PyAny>> {
    if !flags.resolved.all {
        return Ok(score_dict(py, flags.configs()[0].protocol.metric_set, &scores[0])?.into_any());
    }
    let d = PyDict::new(py);
    for (c, s) in flags.configs().iter().zip(scores) {
        d.set_item(c.protocol.name, score_dict(py, c.protocol.metric_set, s)?)?;
    }
    Ok(d.into_any())
}

/// Score one image under an evaluation preset, exactly as `p3d-tools eval` does.
///
/// gt, pred: depth maps, H x W or H x W x 1 numpy arrays (or anything
/// numpy.asarray takes): float32/float64 in metres, or uint16 stored integers
/// divided by gt_scale / pred_scale (default: the dataset's PNG scale, 1000;
/// KITTI 256). dataset: nyu, kitti, scannet, sunrgbd, diode, eth3d, generic.
/// protocol: p3depth (default), p3depth-code, bts, zoedepth, monodepth2,
/// monodepth2-benchmark, marigold, marigold-disparity, kitti-devkit, or "all".
/// The keyword flags are the CLI's: split, crop, min_depth, max_depth, gt_min,
/// gt_max, scale (none, median, mean, lstsq, lstsq-disparity), gt_scale,
/// pred_scale, depth_bands, alignment_max_res.
///
/// Returns a dict of the protocol's nine metrics and valid_pixels (with
/// protocol="all", one such dict per preset, keyed by its name). Raises
/// ValueError where the CLI would report the image as failed (size mismatch,
/// no valid pixel), TypeError for a dtype it cannot read.
///
/// Example:
///     >>> import numpy as np, p3d_tools
///     >>> gt = np.full((480, 640), 2.0, np.float32)
///     >>> m = p3d_tools.evaluate(gt, gt * 1.1, dataset="nyu", protocol="bts")
///     >>> round(m["abs_rel"], 3), m["valid_pixels"]
///     (0.1, 238560)
#[pyfunction]
#[pyo3(signature = (gt, pred, dataset="nyu", protocol=None, **flags))]
pub fn evaluate<'py>(
    py: Python<'py>,
    gt: &Bound<'py, PyAny>,
    pred: &Bound<'py, PyAny>,
    dataset: &str,
    protocol: Option<&str>,
    flags: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let args = FlagArgs::from_kwargs("evaluate", flags)?;
    let flags = Flags::new(dataset, protocol, &args)?;
    let (g, p) = flags.maps(gt, pred, "gt", "pred")?;
    let (g, p) = (g.view(), p.view());
    let scores = py
        .detach(|| flags.score_all(g, p))
        .map_err(PyValueError::new_err)?;
    scores_to_py(py, &flags, &scores)
}

/// Scores accumulated image by image or batch by batch, reported as
/// `p3d-tools eval --json` reports them.
///
/// Evaluator(dataset="nyu", protocol="p3depth", **flags) takes the same
/// arguments as evaluate(). The images are kept as a set keyed by id and the
/// means are summed in id order (the CLI's pairing order), so result() is the
/// same bits whatever order the images were added in and however they were
/// split between evaluators: merge() joins them, pickle and copy round-trip,
/// state_dict() / from_state() carry one between processes (torch.distributed
/// ranks, Slurm tasks). An id added twice with the same scores (a
/// DistributedSampler's padding) is counted once; with different scores it
/// raises ValueError. Give ids when evaluators are merged: the default ids are
/// indices, which two evaluators share.
///
/// Example:
///     >>> import numpy as np, p3d_tools
///     >>> ev = p3d_tools.Evaluator("nyu", "bts")
///     >>> gts = np.full((4, 480, 640), 2.0, np.float32)
///     >>> ev.add_batch(gts, gts * 1.1)
///     >>> doc = ev.result(bootstrap=1000, ci=95)
///     >>> doc["images"], round(doc["metrics"]["abs_rel"], 3)
///     (4, 0.1)
#[pyclass(module = "p3d_tools._native", subclass)]
pub struct Evaluator {
    pub(crate) flags: Flags,
    /// The construction arguments (dataset, protocol, the flag keywords), kept
    /// for state_dict(): the state names its settings, not only its numbers.
    dataset: String,
    protocol: Option<String>,
    kwargs: Py<PyDict>,
    /// One score per config for every id, in id order: the summation order.
    pub(crate) images: ScoreSet,
}

/// The version of state_dict()'s layout.
const STATE_VERSION: u32 = 1;

impl Evaluator {
    fn next_id(&self, offset: usize) -> String {
        (self.images.len() + offset).to_string()
    }

    fn results(&self) -> Vec<ProtocolResult> {
        self.images.results(self.flags.configs())
    }

    fn build(
        py: Python<'_>,
        dataset: &str,
        protocol: Option<&str>,
        flags: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let args = FlagArgs::from_kwargs("Evaluator", flags)?;
        let flags_parsed = Flags::new(dataset, protocol, &args)?;
        let kwargs = match flags {
            Some(d) => d.copy()?,
            None => PyDict::new(py),
        };
        Ok(Evaluator {
            images: ScoreSet::new(flags_parsed.configs().len()),
            flags: flags_parsed,
            dataset: dataset.to_string(),
            protocol: protocol.map(str::to_string),
            kwargs: kwargs.unbind(),
        })
    }

    /// Whether `other` scores as this one does (the same resolved configs and
    /// scales), so that their scores may be merged.
    fn same_settings(&self, other: &Evaluator) -> bool {
        self.flags.configs() == other.flags.configs()
            && self.flags.gt_scale == other.flags.gt_scale
            && self.flags.pred_scale == other.flags.pred_scale
    }
}

/// The items of a batch: a B x H x W (or B x H x W x 1) array's images, or a
/// sequence's elements (which may differ in size).
fn batch_items<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Vec<Bound<'py, PyAny>>> {
    if let Ok(a) = obj.cast::<numpy::PyUntypedArray>() {
        use numpy::PyUntypedArrayMethods;
        if !matches!(a.ndim(), 3 | 4) {
            return Err(PyValueError::new_err(format!(
                "{name} must be a batch of shape B x H x W or B x H x W x 1, got {} dimension(s)",
                a.ndim()
            )));
        }
    }
    if obj.cast::<PyString>().is_ok() {
        return Err(PyTypeError::new_err(format!(
            "{name} must be a batch of arrays, got a string"
        )));
    }
    obj.try_iter()
        .map_err(|_| {
            PyTypeError::new_err(format!(
                "{name} must be a batch (an array or a sequence of arrays), got {}",
                type_name(obj)
            ))
        })?
        .collect()
}

#[pymethods]
impl Evaluator {
    #[new]
    #[pyo3(signature = (dataset="nyu", protocol=None, **flags))]
    fn new(
        py: Python<'_>,
        dataset: &str,
        protocol: Option<&str>,
        flags: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        Evaluator::build(py, dataset, protocol, flags)
    }

    /// Score one pair and keep it; id (default: its index) names it in per_image().
    ///
    /// Raises ValueError (and keeps nothing) where the image cannot be scored,
    /// or where id is already here with different scores (the same scores:
    /// counted once).
    ///
    /// Example:
    ///     >>> ev = p3d_tools.Evaluator("nyu")
    ///     >>> ev.add(gt, pred, id="00000")
    #[pyo3(signature = (gt, pred, id=None))]
    fn add(
        &mut self,
        py: Python<'_>,
        gt: &Bound<'_, PyAny>,
        pred: &Bound<'_, PyAny>,
        id: Option<String>,
    ) -> PyResult<()> {
        let id = id.unwrap_or_else(|| self.next_id(0));
        let (g, p) = self.flags.maps(gt, pred, "gt", "pred")?;
        let (g, p) = (g.view(), p.view());
        let flags = &self.flags;
        let scores = py
            .detach(|| flags.score_all(g, p))
            .map_err(|why| PyValueError::new_err(format!("image {id}: {why}")))?;
        self.images.insert(id, scores).map_err(to_py_err)?;
        Ok(())
    }

    /// Score a batch in parallel, without holding the GIL while scoring.
    ///
    /// gts, preds: B x H x W (or B x H x W x 1) arrays, or sequences of H x W
    /// arrays; ids: one name per image (default: their indices). All or
    /// nothing: if one image cannot be scored, ValueError names it and none of
    /// the batch is kept (nor where an id repeats with different scores).
    ///
    /// Example:
    ///     >>> ev = p3d_tools.Evaluator("kitti", "bts", split="eigen")
    ///     >>> ev.add_batch(gt_batch, pred_batch, ids=["a", "b"])
    #[pyo3(signature = (gts, preds, ids=None))]
    fn add_batch(
        &mut self,
        py: Python<'_>,
        gts: &Bound<'_, PyAny>,
        preds: &Bound<'_, PyAny>,
        ids: Option<Vec<String>>,
    ) -> PyResult<()> {
        let gts = batch_items(gts, "gts")?;
        let preds = batch_items(preds, "preds")?;
        if gts.len() != preds.len() {
            return Err(PyValueError::new_err(format!(
                "gts has {} image(s) but preds has {}",
                gts.len(),
                preds.len()
            )));
        }
        let ids = match ids {
            Some(ids) if ids.len() != gts.len() => {
                return Err(PyValueError::new_err(format!(
                    "ids has {} entries for {} image(s)",
                    ids.len(),
                    gts.len()
                )))
            }
            Some(ids) => ids,
            None => (0..gts.len()).map(|k| self.next_id(k)).collect(),
        };
        // Read (float32 C-contiguous arrays borrowed, others converted)
        // while holding the GIL; scored in parallel without it.
        let inputs = gts
            .iter()
            .zip(&preds)
            .enumerate()
            .map(|(k, (g, p))| {
                self.flags
                    .maps(g, p, &format!("gts[{k}]"), &format!("preds[{k}]"))
            })
            .collect::<PyResult<Vec<_>>>()?;
        let views: Vec<(DepthView<'_>, DepthView<'_>)> =
            inputs.iter().map(|(g, p)| (g.view(), p.view())).collect();
        let flags = &self.flags;
        let scored: Vec<Result<Vec<ImageScore>, String>> =
            py.detach(|| views.par_iter().map(|&(g, p)| flags.score_all(g, p)).collect());
        // All or nothing: a failed image leaves the evaluator as it was.
        let mut batch = ScoreSet::new(self.images.configs());
        for (id, s) in ids.into_iter().zip(scored) {
            let s = s.map_err(|why| PyValueError::new_err(format!("image {id}: {why}")))?;
            batch.insert(id, s).map_err(to_py_err)?;
        }
        self.images.merge(&batch).map_err(to_py_err)?;
        Ok(())
    }

    /// The `eval --json` document of the images added so far: the protocol,
    /// its settings, images, valid_pixels, metrics (means), failed (always
    /// empty: add raises instead), and with bootstrap=N the percentile
    /// intervals metrics_ci (ci percent, the CLI's random stream for seed).
    ///
    /// Example:
    ///     >>> doc = ev.result(bootstrap=1000, ci=90, seed=7)
    ///     >>> lo, hi = doc["metrics_ci"]["abs_rel"]
    #[pyo3(signature = (bootstrap=None, ci=95.0, seed=p3d_tools::eval::stats::DEFAULT_SEED))]
    fn result<'py>(
        &self,
        py: Python<'py>,
        bootstrap: Option<usize>,
        ci: f64,
        seed: u64,
    ) -> PyResult<Bound<'py, PyAny>> {
        if self.images.is_empty() {
            return Err(PyValueError::new_err(
                "nothing to evaluate: add images first (add or add_batch)",
            ));
        }
        check_interval(bootstrap, ci)?;
        let mut results = self.results();
        let doc = py.detach(|| {
            if let Some(n) = bootstrap {
                results.iter_mut().for_each(|r| r.bootstrap(n, ci, seed));
            }
            report::request_document(&self.flags.resolved, &results, &[])
        });
        json_to_py(py, &doc)
    }

    /// One dict per image (per image and preset with protocol="all"): id,
    /// [protocol,] the nine metrics and valid_pixels, in id order.
    ///
    /// Example:
    ///     >>> rows = ev.per_image()
    ///     >>> rows[0]["id"], rows[0]["abs_rel"]
    fn per_image<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        let several = self.flags.configs().len() > 1;
        for (id, scores) in self.images.iter() {
            for (c, s) in self.flags.configs().iter().zip(scores) {
                let d = PyDict::new(py);
                d.set_item("id", id)?;
                if several {
                    d.set_item("protocol", c.protocol.name)?;
                }
                d.update(score_dict(py, c.protocol.metric_set, s)?.as_mapping())?;
                list.append(d)?;
            }
        }
        Ok(list)
    }

    fn __len__(&self) -> usize {
        self.images.len()
    }

    /// Add another evaluator's images (the same dataset, protocol and flags):
    /// afterwards result() is what one evaluator given all the images in any
    /// order returns. An id in both with the same scores is counted once; with
    /// different scores ValueError names it and nothing is merged.
    ///
    /// Example:
    ///     >>> a, b = p3d_tools.Evaluator("nyu"), p3d_tools.Evaluator("nyu")
    ///     >>> a.add(gt0, pred0, id="0"); b.add(gt1, pred1, id="1")
    ///     >>> a.merge(b)
    ///     >>> len(a)
    ///     2
    fn merge(&mut self, other: PyRef<'_, Evaluator>) -> PyResult<()> {
        if !self.same_settings(&other) {
            return Err(PyValueError::new_err(format!(
                "cannot merge {} into {}: the evaluators score under different settings (dataset,                  protocol or flags); merge needs the same on both",
                other.__repr__(),
                self.__repr__()
            )));
        }
        self.images.merge(&other.images).map_err(to_py_err)
    }

    /// The evaluator as plain data for transport (torch.distributed's
    /// all_gather_object, a file, a queue): {"version", "dataset", "protocol",
    /// "flags", "scores"}, the scores as compact bytes (every float as its
    /// bits). from_state() rebuilds it; pickle and copy use the same.
    ///
    /// Example:
    ///     >>> state = ev.state_dict()
    ///     >>> p3d_tools.Evaluator.from_state(state).result() == ev.result()
    ///     True
    fn state_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("version", STATE_VERSION)?;
        d.set_item("dataset", &self.dataset)?;
        d.set_item("protocol", &self.protocol)?;
        d.set_item("flags", self.kwargs.bind(py).copy()?)?;
        d.set_item("scores", PyBytes::new(py, &self.images.to_bytes()))?;
        Ok(d)
    }

    /// The evaluator state_dict() described. Raises ValueError for a state
    /// this version cannot read (it names what is wrong).
    ///
    /// Example:
    ///     >>> ev2 = p3d_tools.Evaluator.from_state(ev.state_dict())
    #[classmethod]
    fn from_state<'py>(cls: &Bound<'py, PyType>, state: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let state = state.cast::<PyDict>().map_err(|_| {
            PyTypeError::new_err(format!(
                "state must be the dict Evaluator.state_dict() returns, got {}",
                type_name(state)
            ))
        })?;
        let get = |key: &str| -> PyResult<Bound<'py, PyAny>> {
            state.get_item(key)?.ok_or_else(|| {
                PyValueError::new_err(format!("state: no {key:?} entry (not an Evaluator state)"))
            })
        };
        let version: u32 = get("version")?
            .extract()
            .map_err(|_| PyValueError::new_err("state: \"version\" must be a whole number"))?;
        if version != STATE_VERSION {
            return Err(PyValueError::new_err(format!(
                "state: version {version}, but this p3d_tools reads version {STATE_VERSION}"
            )));
        }
        let dataset: String = get("dataset")?
            .extract()
            .map_err(|_| PyValueError::new_err("state: \"dataset\" must be a string"))?;
        let protocol: Option<String> = get("protocol")?
            .extract()
            .map_err(|_| PyValueError::new_err("state: \"protocol\" must be a string or None"))?;
        let flags = get("flags")?;
        let flags = flags
            .cast::<PyDict>()
            .map_err(|_| PyValueError::new_err("state: \"flags\" must be a dict"))?;
        let scores = get("scores")?;
        let scores = scores
            .cast::<PyBytes>()
            .map_err(|_| PyValueError::new_err("state: \"scores\" must be bytes"))?;
        let set = ScoreSet::from_bytes(scores.as_bytes(), "state[\"scores\"]").map_err(to_py_err)?;
        // Through the class itself, so that a subclass (p3d_tools.Evaluator,
        // whose result() is a Report) comes back as itself; its settings are
        // checked as the constructor checks them.
        let ev = cls.call((dataset, protocol), Some(flags))?;
        {
            let mut inner = ev.cast::<Evaluator>()?.borrow_mut();
            if set.configs() != inner.images.configs() {
                return Err(PyValueError::new_err(format!(
                    "state: the scores hold {} protocol(s) per image but its settings resolve to {}",
                    set.configs(),
                    inner.images.configs()
                )));
            }
            inner.images = set;
        }
        Ok(ev)
    }

    /// pickle and copy: rebuilt by from_state() from state_dict().
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyDict>,))> {
        let py = slf.py();
        let from_state = slf.get_type().getattr("from_state")?;
        Ok((from_state, (slf.borrow().state_dict(py)?,)))
    }

    fn __repr__(&self) -> String {
        format!(
            "Evaluator(dataset={:?}, protocol={:?}, images={})",
            self.flags.dataset.name(),
            self.flags.protocol,
            self.images.len()
        )
    }
}

/// The (ground truth, prediction) pairs of a list file, two directories or two
/// files: the library's rule, as `eval` applies it.
pub fn pairing_of(
    pairs: Option<&std::path::Path>,
    gt: Option<&std::path::Path>,
    pred: Option<&std::path::Path>,
) -> PyResult<p3d_tools::eval::pairs::Pairing> {
    match p3d_tools::eval::pairs::pair_inputs(pairs, gt, pred) {
        Some(pairing) => pairing.map_err(to_py_err),
        None => Err(PyValueError::new_err(
            "give gt and pred (files or directories), or pairs=FILE",
        )),
    }
}

/// Score files as `p3d-tools eval --json` does and return its document: gt
/// and pred are two directories (paired by name, as the CLI pairs them), two
/// files, or the roots of a pairs list (a BTS split file or a CSV with id, gt,
/// pred columns). Images that cannot be scored are listed under "failed"
/// (with their reason), as the CLI lists them; ground truths without a
/// prediction too.
///
/// The flags are those of `evaluate` (split, crop, min_depth, max_depth,
/// gt_min, gt_max, scale, gt_scale, pred_scale, depth_bands,
/// alignment_max_res); bootstrap, ci and seed as `eval --bootstrap N --ci
/// --seed`. Raises ValueError when no pair is found.
///
/// Example:
///     >>> doc = p3d_tools.evaluate_dirs("nyu/test", "pred/nyu", dataset="nyu", protocol="bts")
///     >>> doc["metrics"]["abs_rel"], len(doc["per_image"])
#[pyfunction]
#[pyo3(signature = (gt=None, pred=None, dataset="nyu", protocol=None, *, pairs=None, bootstrap=None,
    ci=95.0, seed=p3d_tools::eval::stats::DEFAULT_SEED, **flags))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate_dirs<'py>(
    py: Python<'py>,
    gt: Option<std::path::PathBuf>,
    pred: Option<std::path::PathBuf>,
    dataset: &str,
    protocol: Option<&str>,
    pairs: Option<std::path::PathBuf>,
    bootstrap: Option<usize>,
    ci: f64,
    seed: u64,
    flags: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let args = FlagArgs::from_kwargs("evaluate_dirs", flags)?;
    let flags = Flags::new(dataset, protocol, &args)?;
    check_interval(bootstrap, ci)?;
    let pairing = pairing_of(pairs.as_deref(), gt.as_deref(), pred.as_deref())?;
    if pairing.pairs.is_empty() {
        let why: Vec<String> = pairing
            .missing
            .iter()
            .map(|m| format!("{}: {}", m.id, m.reason))
            .collect();
        return Err(PyValueError::new_err(format!(
            "nothing to evaluate: no (ground truth, prediction) pairs were found{}",
            if why.is_empty() {
                String::new()
            } else {
                format!(" ({})", why.join("; "))
            }
        )));
    }
    let doc = py.detach(|| {
        let (mut results, failed) =
            p3d_tools::eval::score_pairing(&pairing, flags.configs(), flags.gt_scale, flags.pred_scale, true);
        if let Some(n) = bootstrap {
            results.iter_mut().for_each(|r| r.bootstrap(n, ci, seed));
        }
        report::request_document(&flags.resolved, &results, &failed)
    });
    json_to_py(py, &doc)
}
