//! Python bindings of edirl (the `edirl._edirl` extension module; `python/edirl/` re-exports it): the tabular
//! engine, the continuous tasks with their designs (`continuous`), learned rewards and trajectories (`reward`),
//! the continuous experiment (`experiment`).

mod birl;
mod continuous;
mod convert;
mod design;
mod experiment;
mod interrupt;
mod maze;
mod mdp;
mod reward;
mod structured;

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
    m.add_class::<structured::PyStructuredSet>()?;
    m.add_function(wrap_pyfunction!(structured::structured_design, m)?)?;
    m.add_function(wrap_pyfunction!(maze::maze_experiment, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::continuous_experiment, m)?)?;
    m.add_class::<continuous::TaskEnv>()?;
    m.add_class::<continuous::VecTaskEnv>()?;
    m.add_class::<reward::PyLearnedReward>()?;
    m.add_function(wrap_pyfunction!(reward::read_trajectories, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
