//! `lcsrl.Task`: a TriFinger task, resolved as the command line's `--task NAME|FILE`, and
//! the task arguments of the other classes.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use trifinger::Task;

use crate::errors::{anyhow_err, task_err, value_err};

/// A TriFinger task: a built-in name (`Task.builtin_names()`) or a task TOML file, resolved
/// exactly as the command line's `--task NAME|FILE`.
#[pyclass(name = "Task", module = "lcsrl", frozen)]
#[derive(Clone)]
pub struct PyTask {
    pub task: Task,
    /// The name or file it was loaded from.
    pub source: String,
}

impl PyTask {
    pub fn load(name: &str) -> PyResult<PyTask> {
        Ok(PyTask {
            task: lcsrl::cmd::train::load_task(name).map_err(anyhow_err)?,
            source: name.to_string(),
        })
    }
}

/// A task given as a `Task` or as a name or file.
pub fn task_arg(obj: &Bound<'_, PyAny>) -> PyResult<PyTask> {
    if let Ok(t) = obj.cast::<PyTask>() {
        return Ok(t.get().clone());
    }
    if let Ok(s) = obj.extract::<String>() {
        return PyTask::load(&s);
    }
    if let Ok(p) = obj.extract::<std::path::PathBuf>() {
        return PyTask::load(&p.to_string_lossy());
    }
    Err(value_err(
        "task: expected a lcsrl.Task, a built-in task name or a task TOML file",
    ))
}

/// An optional task argument, the cube by default.
pub fn task_or_cube(obj: Option<&Bound<'_, PyAny>>) -> PyResult<PyTask> {
    match obj {
        Some(o) => task_arg(o),
        None => PyTask::load("cube"),
    }
}

#[pymethods]
impl PyTask {
    #[new]
    fn new(name_or_file: &Bound<'_, PyAny>) -> PyResult<Self> {
        task_arg(name_or_file)
    }

    /// Names of the built-in tasks.
    #[staticmethod]
    fn builtin_names() -> Vec<&'static str> {
        Task::builtin_names().to_vec()
    }

    /// A task from TOML text (the format of `lcsrl task show`).
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Ok(PyTask {
            task: Task::from_toml_str(text).map_err(task_err)?,
            source: "task TOML".into(),
        })
    }

    /// The task as TOML (round-trips through `from_toml`).
    fn to_toml(&self) -> String {
        self.task.to_toml()
    }

    #[getter]
    fn name(&self) -> &str {
        &self.task.name
    }
    /// The name or file the task was loaded from.
    #[getter]
    fn source(&self) -> &str {
        &self.source
    }
    /// Control steps per episode.
    #[getter]
    fn episode_len(&self) -> usize {
        self.task.episode_len
    }
    /// Bound on each action component (m per step).
    #[getter]
    fn action_bound(&self) -> f64 {
        self.task.action_bound
    }
    /// Reward penalty at the last step when the task is not completed (eq. 14).
    #[getter]
    fn fail_penalty(&self) -> f64 {
        self.task.fail_penalty
    }
    /// Success tolerance on the object position (m).
    #[getter]
    fn success_pos(&self) -> f64 {
        self.task.success_pos
    }
    /// Success tolerance on the object yaw (rad).
    #[getter]
    fn success_yaw(&self) -> f64 {
        self.task.success_yaw
    }
    /// Goal range: (pos, yaw), goals uniform in [−pos, pos]² × [−yaw, yaw].
    #[getter]
    fn goal_range(&self) -> (f64, f64) {
        (self.task.goal.pos, self.task.goal.yaw)
    }
    /// Seconds per control step.
    #[getter]
    fn control_dt(&self) -> f64 {
        self.task.control_dt()
    }
    /// The cost weights of eq. 13 as a dict (`tip_obj`, `obj_pos`, `obj_yaw`, `u`,
    /// `final_tip_obj`, `final_obj_pos`, `final_obj_yaw`).
    fn cost_weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let w = &self.task.cost;
        let d = PyDict::new(py);
        for (k, v) in [
            ("tip_obj", w.tip_obj),
            ("obj_pos", w.obj_pos),
            ("obj_yaw", w.obj_yaw),
            ("u", w.u),
            ("final_tip_obj", w.final_tip_obj),
            ("final_obj_pos", w.final_obj_pos),
            ("final_obj_yaw", w.final_obj_yaw),
        ] {
            d.set_item(k, v)?;
        }
        Ok(d)
    }
    /// Full simulation check (`lcsrl task check`'s simulation part): the problems found, empty
    /// when the task simulates sanely.
    fn simulation_problems(&self) -> PyResult<Vec<String>> {
        trifinger::simulation_problems(&self.task).map_err(task_err)
    }

    fn __repr__(&self) -> String {
        format!("Task({:?})", self.source)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.task == other.task
    }

    /// pickle and copy: rebuilt from its TOML text and the name it was loaded from.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String, String))> {
        Ok((
            py.get_type::<PyTask>().getattr("_restore")?,
            (self.task.to_toml(), self.source.clone()),
        ))
    }

    /// [`PyTask::__reduce__`]'s inverse.
    #[staticmethod]
    fn _restore(text: &str, source: String) -> PyResult<Self> {
        Ok(PyTask {
            task: Task::from_toml_str(text).map_err(task_err)?,
            source,
        })
    }
}
