//! Python bindings of edirl's tabular engine (the `edirl._edirl` extension module; `python/edirl/` re-exports it).

mod birl;
mod convert;
mod design;
mod maze;
mod mdp;

use pyo3::prelude::*;

#[pymodule]
fn _edirl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<mdp::PyTransitions>()?;
    m.add_class::<mdp::PyMdp>()?;
    m.add_class::<mdp::Solution>()?;
    m.add_class::<mdp::PyTrajectory>()?;
    m.add_class::<birl::BirlResult>()?;
    m.add_function(wrap_pyfunction!(mdp::demonstrate, m)?)?;
    m.add_function(wrap_pyfunction!(birl::birl, m)?)?;
    m.add_function(wrap_pyfunction!(design::bayesian_regret, m)?)?;
    m.add_function(wrap_pyfunction!(design::maximin_design, m)?)?;
    m.add_function(wrap_pyfunction!(maze::maze_experiment, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
