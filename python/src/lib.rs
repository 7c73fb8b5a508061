//! The native half of the `p3d_tools` Python package: thin wrappers over the
//! library the CLI uses, so Python and the CLI give bit-identical numbers.
//! The docstrings are the functions' doc comments; the signatures are
//! repeated in p3d_tools/__init__.pyi for type checkers.
mod compare;
mod convert;
mod eval;
mod ibims;
mod model;
mod prep;

use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(eval::evaluate, m)?)?;
    m.add_class::<eval::Evaluator>()?;
    m.add_function(wrap_pyfunction!(eval::evaluate_dirs, m)?)?;
    m.add_function(wrap_pyfunction!(compare::compare, m)?)?;
    m.add_function(wrap_pyfunction!(compare::compare_evaluators, m)?)?;
    m.add_function(wrap_pyfunction!(ibims::evaluate_ibims, m)?)?;
    m.add_class::<model::PyP3Depth>()?;
    m.add_function(wrap_pyfunction!(model::_write_testweights, m)?)?;
    m.add_function(wrap_pyfunction!(convert::_scored_in_place, m)?)?;
    m.add_function(wrap_pyfunction!(prep::read_depth, m)?)?;
    m.add_function(wrap_pyfunction!(prep::write_depth, m)?)?;
    m.add_function(wrap_pyfunction!(prep::read_rgb, m)?)?;
    m.add_function(wrap_pyfunction!(prep::fill_depth, m)?)?;
    m.add_function(wrap_pyfunction!(prep::crop, m)?)?;
    m.add_function(wrap_pyfunction!(prep::resize_depth, m)?)?;
    m.add("DEFAULT_SEED", p3d_tools::eval::stats::DEFAULT_SEED)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
