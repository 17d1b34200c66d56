//! `lcsrl.ScriptedPolicy`: the scripted policies of `lcsrl rollout --policy`.

use std::sync::Mutex;

use numpy::PyArray1;
use pyo3::prelude::*;
use trifinger::NX;

use crate::arrays::{vec1, vector};
use crate::env::goal_of;
use crate::errors::value_err;
use crate::task::task_or_cube;

/// Scripted policies of the `trifinger` crate (those of `lcsrl rollout --policy`).
#[pyclass(name = "ScriptedPolicy", module = "lcsrl")]
pub struct PyScripted {
    inner: Mutex<lcsrl::cmd::rollout::Scripted>,
}

#[pymethods]
impl PyScripted {
    /// `kind`: "push" (one fingertip pushes the object toward the goal) or "random"
    /// (uniform in ±action_bound, drawn from `seed`).
    #[new]
    #[pyo3(signature = (task=None, kind="push", seed=0))]
    fn new(task: Option<&Bound<'_, PyAny>>, kind: &str, seed: u64) -> PyResult<Self> {
        use lcsrl::cmd::rollout::{PolicyKind, Scripted};
        let task = task_or_cube(task)?;
        let k = match kind {
            "push" => PolicyKind::Push,
            "random" => PolicyKind::Random,
            other => {
                return Err(value_err(format!(
                    "unknown scripted policy {other:?} (known: push, random)"
                )))
            }
        };
        Ok(Self {
            inner: Mutex::new(Scripted::new(k, &task.task, seed)),
        })
    }

    /// Call at each reset.
    fn reset(&self) {
        self.inner.lock().unwrap_or_else(|e| e.into_inner()).reset();
    }

    /// The action (6,) for state x (9,) and goal (3,).
    fn act<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let xv = vector(x, "x", NX)?;
        let gv = vector(goal, "goal", 3)?;
        let mut xa = [0.0; NX];
        xa.copy_from_slice(&xv);
        let u = self
            .inner
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .act(&xa, &goal_of(&gv));
        Ok(vec1(py, u.to_vec()))
    }
}
