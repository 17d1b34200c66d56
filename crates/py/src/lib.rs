//! The Python extension module `lcsrl._lcsrl` (PyO3): the TriFinger environments, the LCS,
//! the LCS-MPC with its sensitivities, training and evaluation, each a thin layer over the
//! workspace's crates. The pure-Python package `lcsrl` (python/lcsrl) re-exports it and adds
//! the Gymnasium environments and the JAX function. No Rust panic crosses into Python: every
//! error is returned and raised as a Python exception (`errors`).

mod arrays;
mod bench;
mod env;
mod errors;
mod model;
mod mpc;
mod scripted;
mod task;
mod train;
mod vec_env;
mod workers;

use pyo3::prelude::*;

#[pymodule]
fn _lcsrl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<task::PyTask>()?;
    m.add_class::<env::PyEnv>()?;
    m.add_class::<vec_env::PyVecEnv>()?;
    m.add_class::<scripted::PyScripted>()?;
    m.add_class::<model::PyLcs>()?;
    m.add_class::<mpc::PyMpc>()?;
    m.add_class::<mpc::PySolution>()?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(train::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(train::evaluation_set, m)?)?;
    m.add_function(wrap_pyfunction!(bench::env_steps_ms, m)?)?;
    m.add_function(wrap_pyfunction!(bench::vec_steps_s, m)?)?;
    m.add_function(wrap_pyfunction!(bench::mpc_solves_ms, m)?)?;
    m.add("LcsrlError", py.get_type::<errors::LcsrlError>())?;
    m.add("SolveError", py.get_type::<errors::SolveError>())?;
    m.add("SimulationError", py.get_type::<errors::SimulationError>())?;
    m.add("NX", trifinger::NX)?;
    m.add("NU", trifinger::NU)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
