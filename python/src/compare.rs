//! `compare` and `compare_evaluators`: two prediction sets under one preset,
//! with the paired statistics of `p3d-tools compare` (the library's
//! eval::compare), from files or from two evaluators' scores in memory.
use crate::convert::{json_to_py, to_py_err};
use crate::eval::{check_interval, pairing_of, Evaluator, FlagArgs, Flags};
use p3d_tools::eval::compare::{self as paired, CompareSettings};
use p3d_tools::eval::stats::DEFAULT_SEED;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// `names=`: None gives A and B, else exactly two distinct names.
fn two_names(names: Option<Vec<String>>) -> PyResult<[String; 2]> {
    match names.as_deref() {
        None => Ok(["A".into(), "B".into()]),
        Some([a, b]) if a != b => Ok([a.clone(), b.clone()]),
        Some([a, _]) => Err(PyValueError::new_err(format!(
            "names: both sets are called {a:?}; give each its own name"
        ))),
        Some(other) => Err(PyValueError::new_err(format!(
            "names: give two names (A's, then B's), got {}",
            other.len()
        ))),
    }
}

fn settings(
    bootstrap: usize,
    ci: f64,
    permutations: usize,
    seed: u64,
    top: usize,
) -> PyResult<CompareSettings> {
    check_interval(Some(bootstrap), ci)?;
    if permutations == 0 {
        return Err(PyValueError::new_err(
            "permutations: the number of random sign patterns must be at least 1",
        ));
    }
    Ok(CompareSettings {
        bootstrap,
        ci,
        permutations,
        seed,
        top,
    })
}

/// Compare two prediction sets on the same ground truth files as
/// `p3d-tools compare --json` does and return its document: per metric the
/// figures of A and B (as the protocol aggregates them), diff = mean(B) -
/// mean(A) over the images both have, its paired bootstrap interval "ci", the
/// sign-flip permutation p-value "p" (exact up to 20 images) and "b_better",
/// the images where B is better; the same per depth band (depth_bands=); the
/// images where abs_rel differs most; the missing and failed images.
///
/// gt, pred_a, pred_b: directories (paired by name, as the CLI pairs them) or
/// files; pairs: a BTS split file or an id,gt,pred CSV resolved under them.
/// names: the two sets' names (default "A", "B"). The flags are evaluate()'s;
/// protocol="all" is refused (one preset is compared). bootstrap, ci,
/// permutations, seed and top are compare's flags of the same names.
///
/// Example:
///     >>> doc = p3d_tools.compare("nyu/test", "out/base", "out/ours", names=["base", "ours"])
///     >>> d = doc["metrics"]["abs_rel"]
///     >>> d["diff"], d["ci"], d["p"]
#[pyfunction]
#[pyo3(signature = (gt=None, pred_a=None, pred_b=None, dataset="nyu", protocol=None, *, names=None, pairs=None,
    bootstrap=1000, ci=95.0, permutations=10000, seed=DEFAULT_SEED, top=10, **flags))]
#[allow(clippy::too_many_arguments)]
pub fn compare<'py>(
    py: Python<'py>,
    gt: Option<PathBuf>,
    pred_a: Option<PathBuf>,
    pred_b: Option<PathBuf>,
    dataset: &str,
    protocol: Option<&str>,
    names: Option<Vec<String>>,
    pairs: Option<PathBuf>,
    bootstrap: usize,
    ci: f64,
    permutations: usize,
    seed: u64,
    top: usize,
    flags: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    if protocol == Some("all") {
        return Err(PyValueError::new_err(
            "protocol: compare scores one preset; give its name (e.g. \"p3depth\"), not \"all\"",
        ));
    }
    let args = FlagArgs::from_kwargs("compare", flags)?;
    let flags = Flags::new(dataset, protocol, &args)?;
    let names = two_names(names)?;
    let settings = settings(bootstrap, ci, permutations, seed, top)?;
    let mut pairings = Vec::with_capacity(2);
    for (name, pred) in names.iter().zip([pred_a, pred_b]) {
        let pred = pred.ok_or_else(|| {
            PyValueError::new_err(format!(
                "give both prediction sets: pred_a and pred_b (set {name} is missing)"
            ))
        })?;
        let pairing = pairing_of(pairs.as_deref(), gt.as_deref(), Some(&pred))
            // The same exception (OSError, ValueError), the set named.
            .map_err(|e| {
                PyErr::from_type(e.get_type(py), format!("prediction set {name}: {}", e.value(py)))
            })?;
        pairings.push(pairing);
    }
    let config = &flags.configs()[0];
    let doc = py.detach(|| {
        let sets = paired::score_two_sets(
            [&pairings[0], &pairings[1]],
            &names,
            config,
            (flags.gt_scale, flags.pred_scale),
            true,
        );
        paired::document(config, &names, &sets, &settings)
    });
    json_to_py(py, &doc.map_err(to_py_err)?)
}

/// Compare the scores two Evaluators hold (the same preset and flags, the
/// images joined by id) with compare's paired statistics, without files: the
/// document of compare(). Ids only one evaluator has are listed under
/// "missing" and left out of both.
///
/// Example:
///     >>> ev_a, ev_b = p3d_tools.Evaluator("nyu"), p3d_tools.Evaluator("nyu")
///     >>> ev_a.add_batch(gts, preds_base, ids=ids); ev_b.add_batch(gts, preds_ours, ids=ids)
///     >>> doc = p3d_tools.compare_evaluators(ev_a, ev_b, names=["base", "ours"])
///     >>> doc["metrics"]["abs_rel"]["p"]
#[pyfunction]
#[pyo3(signature = (a, b, names=None, *, bootstrap=1000, ci=95.0, permutations=10000, seed=DEFAULT_SEED, top=10))]
#[allow(clippy::too_many_arguments)]
pub fn compare_evaluators<'py>(
    py: Python<'py>,
    a: PyRef<'py, Evaluator>,
    b: PyRef<'py, Evaluator>,
    names: Option<Vec<String>>,
    bootstrap: usize,
    ci: f64,
    permutations: usize,
    seed: u64,
    top: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let names = two_names(names)?;
    let settings = settings(bootstrap, ci, permutations, seed, top)?;
    for (name, ev) in names.iter().zip([&a, &b]) {
        if ev.flags.configs().len() != 1 {
            return Err(PyValueError::new_err(format!(
                "evaluator {name} scores several presets (protocol=\"all\"); compare needs one"
            )));
        }
    }
    let config = &a.flags.configs()[0];
    if b.flags.configs()[0] != *config
        || a.flags.gt_scale != b.flags.gt_scale
        || a.flags.pred_scale != b.flags.pred_scale
    {
        return Err(PyValueError::new_err(format!(
            "the two evaluators score differently ({} {} and {} {}, or other flags): compare needs the same \
             preset and flags on both",
            a.flags.dataset.name(),
            a.flags.protocol,
            b.flags.dataset.name(),
            b.flags.protocol
        )));
    }
    let scores = |ev: &Evaluator| -> Vec<(String, p3d_tools::eval::ImageScore)> {
        ev.images
            .iter()
            .map(|(id, s)| (id.clone(), s[0].clone()))
            .collect()
    };
    let sets = paired::join(&names, scores(&a), scores(&b)).map_err(to_py_err)?;
    let doc = py.detach(|| paired::document(config, &names, &sets, &settings));
    json_to_py(py, &doc.map_err(to_py_err)?)
}
