//! `lcsrl.TriFingerEnv` (one environment): the `trifinger` crate's `Env` as it is, plus what
//! Gymnasium's goal-conditioned interface needs. The vector environment is in `vec_env`, the
//! task in `task`.

use std::sync::Mutex;

use numpy::{PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use trifinger::render::{frame_rgb, Frame, FRAME_SIZE};
use trifinger::{stage_cost, Env, Goal, StepResult, NU, NX};

use crate::arrays::{vec1, vec2, vector};
use crate::errors::task_err;
use crate::task::{task_or_cube, PyTask};

pub(crate) fn goal_of(v: &[f64]) -> Goal {
    Goal {
        pos: [v[0], v[1]],
        yaw: v[2],
    }
}

/// What one step gives Python: x_{t+1}, reward, done, success, position and yaw errors,
/// the cost, the cost's goal-free part (C with the goal at the object's own pose), and the
/// object pose of x_t (the achieved goal before the step).
pub(crate) type StepOut = (
    [f64; NX],
    f64,
    bool,
    bool,
    f64,
    f64,
    f64,
    f64,
    [f64; 3],
    [f64; 2],
);

/// One step with what goal relabelling needs.
pub(crate) fn step_env(env: &mut Env, u: &[f64]) -> Result<StepOut, trifinger::TaskError> {
    let x = env.state();
    let r: StepResult = env.step(u)?;
    let b = env.task().action_bound;
    let mut uc = [0.0; NU];
    for (c, v) in uc.iter_mut().zip(u) {
        *c = v.clamp(-b, b);
    }
    // The goal terms of eq. 13 vanish when the goal is the object's own pose x_t.
    let own = Goal {
        pos: [x[0], x[1]],
        yaw: x[2],
    };
    let w = &env.task().cost;
    let goal_free = stage_cost(w, &x, &uc, &own);
    // Its two terms apart, each exactly as eq. 13's sum holds it (the other terms exact
    // zeros): the fingertips' (u = 0) and the action's (tips on the object). With them
    // compute_reward repeats the step's sum term by term, equal to the last bit.
    let tip_obj = stage_cost(w, &x, &[0.0; NU], &own);
    let mut on_obj = x;
    for i in 0..3 {
        on_obj[3 + 2 * i] = x[0];
        on_obj[4 + 2 * i] = x[1];
    }
    let u_term = stage_cost(w, &on_obj, &uc, &own);
    Ok((
        r.state,
        r.reward,
        r.done,
        r.info.success,
        r.info.pos_err,
        r.info.yaw_err,
        r.info.cost,
        goal_free,
        [x[0], x[1], x[2]],
        [tip_obj, u_term],
    ))
}

/// A step's info dict.
type Info<'py> = Bound<'py, PyDict>;

struct EnvInner {
    env: Env,
    /// Frames since the reset, kept for `render` when recording.
    frames: Option<Vec<Frame>>,
}

/// One TriFinger environment (the `trifinger` crate's `Env`): reset with a seed (and
/// optionally a goal), step with a 6-vector Δp of the fingertips (m, clipped to
/// ±action_bound). The Gymnasium environment (`lcsrl.envs.TriFingerEnv`) wraps it.
#[pyclass(name = "RawEnv", module = "lcsrl")]
pub struct PyEnv {
    inner: Mutex<EnvInner>,
    task: PyTask,
}

impl PyEnv {
    fn lock(&self) -> std::sync::MutexGuard<'_, EnvInner> {
        // A panic cannot happen while the lock is held (every error is returned), so the
        // lock is never poisoned; recover anyway rather than panic.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl PyEnv {
    /// `record_frames`: keep the frames since the reset for `render` (off: no cost).
    #[new]
    #[pyo3(signature = (task=None, *, record_frames=false))]
    fn new(py: Python<'_>, task: Option<&Bound<'_, PyAny>>, record_frames: bool) -> PyResult<Self> {
        let task = task_or_cube(task)?;
        let env = py.detach(|| Env::new(&task.task)).map_err(task_err)?;
        let frames = record_frames.then(|| vec![Frame::from_env(&env)]);
        Ok(Self {
            inner: Mutex::new(EnvInner { env, frames }),
            task,
        })
    }

    #[getter]
    fn task(&self) -> PyTask {
        self.task.clone()
    }

    /// Starts an episode: the reset noise (and the goal, unless `goal` = (x, y, yaw) is given)
    /// drawn from `seed`, exactly as `lcsrl rollout --seed`. Returns x₀ (9,).
    #[pyo3(signature = (seed, goal=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
        goal: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let goal = goal.map(|g| vector(g, "goal", 3)).transpose()?;
        let mut g = self.lock();
        let x = g.env.reset(seed, goal.as_deref().map(goal_of));
        if g.frames.is_some() {
            let f = Frame::from_env(&g.env);
            g.frames = Some(vec![f]);
        }
        Ok(vec1(py, x.to_vec()))
    }

    /// One control step. Returns `(x_next, reward, done, info)` with `info` holding
    /// `success`, `pos_err`, `yaw_err`, `cost` and, for goal relabelling, `cost_goal_free`
    /// (the cost with the goal terms removed) and `prev_achieved_goal` (object pose of x_t).
    /// Raises `ValueError` for a wrong length or a non-finite action, `RuntimeError` after
    /// the episode's end, `SimulationError` when MuJoCo becomes unstable.
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, bool, Info<'py>)> {
        let (x, reward, done, success, pos_err, yaw_err, cost, goal_free, prev, terms) =
            self.step_tuple_inner(action)?;
        let info = PyDict::new(py);
        info.set_item("cost_tip_obj", terms[0])?;
        info.set_item("cost_u", terms[1])?;
        info.set_item("success", success)?;
        info.set_item("pos_err", pos_err)?;
        info.set_item("yaw_err", yaw_err)?;
        info.set_item("cost", cost)?;
        info.set_item("cost_goal_free", goal_free)?;
        info.set_item("prev_achieved_goal", vec1(py, prev.to_vec()))?;
        Ok((vec1(py, x.to_vec()), reward, done, info))
    }

    /// `step` as a flat tuple (the Gymnasium wrapper's fast path): `(x_next, reward, done,
    /// success, pos_err, yaw_err, cost, cost_goal_free, prev_achieved_goal)`.
    #[allow(clippy::type_complexity)]
    fn step_tuple<'py>(
        &self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        f64,
        bool,
        bool,
        f64,
        f64,
        f64,
        f64,
        Bound<'py, PyArray1<f64>>,
        (f64, f64),
    )> {
        let (x, reward, done, success, pos_err, yaw_err, cost, goal_free, prev, terms) =
            self.step_tuple_inner(action)?;
        Ok((
            vec1(py, x.to_vec()),
            reward,
            done,
            success,
            pos_err,
            yaw_err,
            cost,
            goal_free,
            vec1(py, prev.to_vec()),
            (terms[0], terms[1]),
        ))
    }

    /// x_t (9,): object xy, object yaw (unwrapped), fingertips' xy.
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.lock().env.state().to_vec())
    }
    /// The goal (x, y, yaw).
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.lock().env.goal().to_array().to_vec())
    }
    /// Control steps since the reset.
    #[getter]
    fn t(&self) -> usize {
        self.lock().env.t()
    }
    /// Fingertip centres (3, 3), world xyz (m).
    fn tip_positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let p = self.lock().env.tip_positions();
        vec2(py, p.iter().flatten().copied().collect(), 3, 3)
    }
    /// Object pose: position (3,) and quaternion (w, x, y, z) (4,).
    fn object_pose<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        let (p, q) = self.lock().env.object_pose();
        (vec1(py, p.to_vec()), vec1(py, q.to_vec()))
    }

    /// The current frame, top-down (the picture of `lcsrl rollout`'s GIF: object and its path
    /// since the reset, fingertips, goal outline), as an RGB array (480, 480, 3) of uint8.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let g = self.lock();
        let current = [Frame::from_env(&g.env)];
        let frames: &[Frame] = match &g.frames {
            Some(f) if !f.is_empty() => f,
            _ => &current,
        };
        let goal = g.env.goal();
        let task = &self.task.task;
        let k = frames.len() - 1;
        let buf = py
            .detach(|| frame_rgb(task, &goal, frames, k))
            .map_err(pyo3::exceptions::PyRuntimeError::new_err)?;
        let n = FRAME_SIZE as usize;
        let arr = numpy::ndarray::Array3::from_shape_vec((n, n, 3), buf)
            .expect("frame is size × size × 3");
        Ok(numpy::IntoPyArray::into_pyarray(arr, py))
    }

    /// Writes the current frame (as `render`) to a PNG file.
    fn save_png(&self, py: Python<'_>, path: std::path::PathBuf) -> PyResult<()> {
        let g = self.lock();
        let current = [Frame::from_env(&g.env)];
        let frames: &[Frame] = match &g.frames {
            Some(f) if !f.is_empty() => f,
            _ => &current,
        };
        let goal = g.env.goal();
        let task = &self.task.task;
        py.detach(|| trifinger::render::write_png(&path, task, &goal, frames, frames.len() - 1))
            .map_err(pyo3::exceptions::PyOSError::new_err)
    }

    fn __repr__(&self) -> String {
        format!("RawEnv({:?})", self.task.source)
    }
}

impl PyEnv {
    fn step_tuple_inner(&self, action: &Bound<'_, PyAny>) -> PyResult<StepOut> {
        let u = vector(action, "action", NU)?;
        let mut g = self.lock();
        let out = step_env(&mut g.env, &u).map_err(task_err)?;
        if g.frames.is_some() {
            let f = Frame::from_env(&g.env);
            g.frames.as_mut().expect("recording").push(f);
        }
        Ok(out)
    }
}
