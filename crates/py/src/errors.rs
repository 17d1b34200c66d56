//! Rust errors as Python exceptions, with the Rust messages unchanged.
//!
//! | Rust                                                          | Python                     |
//! |---------------------------------------------------------------|----------------------------|
//! | wrong shape, non-finite value, bad setting, unknown task/name | `ValueError`               |
//! | file not readable or writable                                 | `OSError`                  |
//! | MPC solve did not converge, LCP failed, sensitivity undefined | `lcsrl.SolveError`         |
//! | MuJoCo became unstable                                        | `lcsrl.SimulationError`    |
//! | step after the episode's end                                  | `RuntimeError`             |
//! | training or evaluation failed (anyhow chain)                  | `lcsrl.LcsrlError`         |
//!
//! `SolveError` and `SimulationError` derive from `RuntimeError`; all three are
//! `lcsrl.LcsrlError`s only by name (`LcsrlError` itself derives from `RuntimeError`).

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    lcsrl,
    LcsrlError,
    PyRuntimeError,
    "A training or evaluation run failed (the message is the command line's)."
);
pyo3::create_exception!(
    lcsrl,
    SolveError,
    PyRuntimeError,
    "A numerical solve failed: the LCS-MPC did not converge, an LCP had no solution, or a sensitivity is undefined."
);
pyo3::create_exception!(
    lcsrl,
    SimulationError,
    PyRuntimeError,
    "MuJoCo became unstable during a step (the episode cannot go on; call reset)."
);

pub fn lcs_err(e: lcs::LcsError) -> PyErr {
    use lcs::LcsError as E;
    let msg = e.to_string();
    match e {
        E::Dimension(_) | E::NonFinite(_) | E::ModelFile(_) | E::Config(_) | E::NotConvex(_) => {
            PyValueError::new_err(msg)
        }
        E::Lcp(_) => SolveError::new_err(msg),
        E::Io(_) => PyOSError::new_err(msg),
    }
}

pub fn mpc_err(e: mpc::MpcError) -> PyErr {
    use mpc::MpcError as E;
    let msg = e.to_string();
    match e {
        E::Lcs(inner) => {
            let mapped = lcs_err(inner);
            Python::attach(|py| PyErr::from_type(mapped.get_type(py), msg))
        }
        E::Problem(_) | E::WarmStart(_) | E::Settings(_) => PyValueError::new_err(msg),
        E::NotConverged { .. } | E::Sensitivity(_) => SolveError::new_err(msg),
    }
}

pub fn task_err(e: trifinger::TaskError) -> PyErr {
    use trifinger::TaskError as E;
    let msg = e.to_string();
    match e {
        E::Io { .. } => PyOSError::new_err(msg),
        E::EpisodeOver { .. } => PyRuntimeError::new_err(msg),
        E::Simulation(_) => SimulationError::new_err(msg),
        E::UnknownTask { .. }
        | E::Parse { .. }
        | E::Invalid { .. }
        | E::ActionLength { .. }
        | E::NonFiniteAction { .. }
        | E::Ycb { .. }
        | E::Model(_) => PyValueError::new_err(msg),
    }
}

pub fn learn_err(e: learn::LearnError) -> PyErr {
    use learn::LearnError as E;
    match e {
        E::Lcs(inner) => lcs_err(inner),
        E::Task(inner) => task_err(inner),
        E::Mpc(inner) => mpc_err(inner),
        E::Config(_) => PyValueError::new_err(e.to_string()),
        E::Checkpoint(_) => LcsrlError::new_err(e.to_string()),
    }
}

/// An `anyhow` chain from the command line's code: the typed error at its root decides the
/// exception, the message is the whole chain as the CLI prints it.
pub fn anyhow_err(e: anyhow::Error) -> PyErr {
    let msg = format!("{e:#}");
    let root = e.root_cause();
    Python::attach(|py| {
        let ty = if let Some(t) = root.downcast_ref::<trifinger::TaskError>() {
            match t {
                trifinger::TaskError::Io { .. } => py.get_type::<PyOSError>(),
                trifinger::TaskError::Simulation(_) => py.get_type::<SimulationError>(),
                _ => py.get_type::<PyValueError>(),
            }
        } else if let Some(learn::LearnError::Config(_)) = root.downcast_ref::<learn::LearnError>()
        {
            py.get_type::<PyValueError>()
        } else if root.downcast_ref::<std::io::Error>().is_some() {
            py.get_type::<PyOSError>()
        } else {
            py.get_type::<LcsrlError>()
        };
        PyErr::from_type(ty, msg)
    })
}

pub fn value_err(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}
