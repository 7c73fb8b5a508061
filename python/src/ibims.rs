//! `evaluate_ibims`: the iBims-1 folders scored as `eval --dataset ibims`
//! scores them (the official script v0.9's 14 figures), as its JSON document.
use crate::convert::{json_to_py, to_py_err};
use p3d_tools::eval::ibims::dataset::{score_dataset, PredictionSet};
use p3d_tools::eval::ibims::report::{json_document, IbimsBootstrap};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// Scores an iBims-1 folder as the official "Ibims Evaluation Script v0.9"
/// does and returns `p3d-tools eval --dataset ibims --json`'s document: the
/// 14 figures under the script's names (rel, sq_rel, rms, log10, thr1-3,
/// dde_0, dde_p, dde_m, pe_fla, pe_ori, dbe_acc, dbe_com; None where the
/// script gives nan), units, work dtype, images, planes and failures.
///
/// gt is the folder of NAME.mat (imagelist.txt in it or its parent), pred a
/// folder of NAME_results.mat (pred_depths) or NAME.{exr,npy,pfm,png} (PNG
/// divided by pred_scale, default 1000). bootstrap, ci and seed as
/// `eval --bootstrap N --ci --seed` (images resampled, planes with them).
///
/// Example:
///     >>> doc = p3d_tools.evaluate_ibims("ibims1_core_mat", "out/ibims")
///     >>> doc["metrics"]["pe_fla"], doc["metrics"]["dbe_com"]
#[pyfunction]
#[pyo3(signature = (gt, pred, *, bootstrap=None, ci=95.0, seed=p3d_tools::eval::stats::DEFAULT_SEED, pred_scale=None))]
pub fn evaluate_ibims<'py>(
    py: Python<'py>,
    gt: std::path::PathBuf,
    pred: std::path::PathBuf,
    bootstrap: Option<usize>,
    ci: f64,
    seed: u64,
    pred_scale: Option<f32>,
) -> PyResult<Bound<'py, PyAny>> {
    crate::eval::check_interval(bootstrap, ci)?;
    for (arg, dir) in [("gt", &gt), ("pred", &pred)] {
        if !dir.is_dir() {
            return Err(PyValueError::new_err(format!(
                "{arg}: {} is not a folder",
                dir.display()
            )));
        }
    }
    let sets = [PredictionSet {
        name: None,
        dir: pred,
    }];
    let doc = py.detach(|| -> p3d_tools::Result<serde_json::Value> {
        let scores = score_dataset(&gt, &sets, pred_scale.unwrap_or(1000.0), true)?;
        let ci: Vec<Option<IbimsBootstrap>> = scores
            .sets
            .iter()
            .map(|s| bootstrap.and_then(|n| s.result.bootstrap(n, ci, seed)))
            .collect();
        Ok(json_document(&scores.sets, &scores.failed, &ci))
    });
    json_to_py(py, &doc.map_err(to_py_err)?)
}
