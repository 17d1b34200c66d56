//! `lcsrl.Task`, `lcsrl.TriFingerEnv` (one environment) and `lcsrl.VecTriFingerEnv` (N
//! environments stepped in parallel in Rust, the GIL released): the `trifinger` crate's
//! `Env` as it is, plus what Gymnasium's goal-conditioned interface needs.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use numpy::{PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use trifinger::render::{frame_rgb, Frame, FRAME_SIZE};
use trifinger::{stage_cost, Env, Goal, StepResult, Task, NU, NX};

use crate::arrays::{matrix, vec1, vec2, vector};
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

fn goal_of(v: &[f64]) -> Goal {
    Goal {
        pos: [v[0], v[1]],
        yaw: v[2],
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

/// What one step gives Python: x_{t+1}, reward, done, success, position and yaw errors,
/// the cost, the cost's goal-free part (C with the goal at the object's own pose), and the
/// object pose of x_t (the achieved goal before the step).
type StepOut = (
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
fn step_env(env: &mut Env, u: &[f64]) -> Result<StepOut, trifinger::TaskError> {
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

struct VecInner {
    envs: Vec<Env>,
    /// The seed each environment's current episode started from.
    seeds: Vec<u64>,
    /// Environments whose episode ended at the last step (reset at the next, Gymnasium's
    /// next-step autoreset).
    needs_reset: Vec<bool>,
}

/// The most environments a vector environment holds (more would abort the interpreter on
/// allocation rather than raise).
pub const MAX_ENVS: usize = 4096;

/// N TriFinger environments stepped in parallel in Rust (`workers` threads, the GIL
/// released). Autoreset is Gymnasium's next-step mode: the step after an episode's last one
/// resets that environment (seed: its previous episode's seed + N) and returns x₀ with
/// reward 0.
#[pyclass(name = "RawVecEnv", module = "lcsrl")]
pub struct PyVecEnv {
    inner: Mutex<VecInner>,
    workers: Workers,
    task: PyTask,
}

/// What a vector step returns to Python.
type VecStepOut<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
);

impl PyVecEnv {
    fn lock(&self) -> std::sync::MutexGuard<'_, VecInner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Runs `f` on every environment, on the workers.
    fn each<T: Send>(
        &self,
        envs: &mut [Env],
        f: impl Fn(usize, &mut Env) -> T + Sync + Send,
    ) -> Vec<T> {
        self.workers.each(envs, f)
    }
}

/// The threads a vector environment steps on: the calling thread and `n − 1` pool threads,
/// each claiming the next environment until none is left. (Rayon's `install` from outside the
/// pool left the caller idle while one pool thread woke, split the work and woke another,
/// then woke the caller: three hand-offs per step where this has one each way.)
pub(crate) struct Workers {
    pool: Option<rayon::ThreadPool>,
    pub n: usize,
}

impl Workers {
    pub fn new(n: usize) -> Result<Self, String> {
        let pool = if n > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n - 1)
                    .thread_name(|i| format!("lcsrl-env-{i}"))
                    .build()
                    .map_err(|e| format!("cannot start {n} workers: {e}"))?,
            )
        } else {
            None
        };
        Ok(Self { pool, n })
    }

    /// `f` on every environment; the results in the environments' order.
    pub fn each<T: Send>(
        &self,
        envs: &mut [Env],
        f: impl Fn(usize, &mut Env) -> T + Sync + Send,
    ) -> Vec<T> {
        let Some(pool) = &self.pool else {
            return envs.iter_mut().enumerate().map(|(i, e)| f(i, e)).collect();
        };
        let n = envs.len();
        let slots: Vec<Mutex<(&mut Env, Option<T>)>> =
            envs.iter_mut().map(|e| Mutex::new((e, None))).collect();
        let next = AtomicUsize::new(0);
        let work = || loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                break;
            }
            let mut slot = slots[i].lock().unwrap_or_else(|e| e.into_inner());
            let r = f(i, &mut *slot.0);
            slot.1 = Some(r);
        };
        pool.in_place_scope(|scope| {
            for _ in 1..self.n {
                scope.spawn(|_| work());
            }
            work();
        });
        slots
            .into_iter()
            .map(|m| {
                let (_, r) = m.into_inner().unwrap_or_else(|e| e.into_inner());
                r.expect("every environment claimed once")
            })
            .collect()
    }
}

/// One environment's part of a vector step.
enum Slot {
    Reset([f64; NX]),
    Step(Box<StepOut>),
}

#[pymethods]
impl PyVecEnv {
    #[new]
    #[pyo3(signature = (task=None, num_envs=2, *, workers=None))]
    fn new(
        py: Python<'_>,
        task: Option<&Bound<'_, PyAny>>,
        num_envs: usize,
        workers: Option<usize>,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(value_err("num_envs must be at least 1"));
        }
        if num_envs > MAX_ENVS {
            return Err(value_err(format!(
                "num_envs = {num_envs}: at most {MAX_ENVS} (each environment holds its own MuJoCo data)"
            )));
        }
        let workers = workers.unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
                .min(num_envs)
        });
        if workers == 0 {
            return Err(value_err("workers must be at least 1"));
        }
        if workers > num_envs {
            return Err(value_err(format!(
                "workers = {workers}: at most num_envs ({num_envs}); a worker steps whole environments"
            )));
        }
        let task = task_or_cube(task)?;
        let first = py.detach(|| Env::new(&task.task)).map_err(task_err)?;
        // Clones share the compiled model.
        let envs = vec![first; num_envs];
        let workers = Workers::new(workers).map_err(value_err)?;
        Ok(Self {
            inner: Mutex::new(VecInner {
                seeds: vec![0; num_envs],
                needs_reset: vec![false; num_envs],
                envs,
            }),
            workers,
            task,
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.lock().envs.len()
    }
    #[getter]
    fn workers(&self) -> usize {
        self.workers.n
    }
    #[getter]
    fn task(&self) -> PyTask {
        self.task.clone()
    }

    /// Resets every environment: `seeds` (N,) integers, `goals` (N, 3) or None (sampled from
    /// the seeds). Returns x₀ of each, (N, 9).
    #[pyo3(signature = (seeds, goals=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: Vec<u64>,
        goals: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let mut g = self.lock();
        let n = g.envs.len();
        if seeds.len() != n {
            return Err(value_err(format!(
                "seeds: expected {n} seeds (one per environment), got {}",
                seeds.len()
            )));
        }
        let goals = goals.map(|a| matrix(a, "goals", n, 3)).transpose()?;
        let inner = &mut *g;
        let seeds_ref = &seeds;
        let goals_ref = &goals;
        let xs = py.detach(|| {
            self.each(&mut inner.envs, |i, e| {
                let goal = goals_ref.as_ref().map(|v| goal_of(&v[3 * i..3 * i + 3]));
                e.reset(seeds_ref[i], goal)
            })
        });
        inner.seeds = seeds;
        inner.needs_reset.iter_mut().for_each(|r| *r = false);
        Ok(vec2(py, xs.iter().flatten().copied().collect(), n, NX))
    }

    /// Steps every environment with its row of `actions` (N, 6), in parallel. Returns
    /// `(obs (N, 9), rewards (N,), dones (N,), info)`: `info` holds arrays `success`,
    /// `pos_err`, `yaw_err`, `cost`, `cost_goal_free`, `prev_achieved_goal` (N, 3), `goal`
    /// (N, 3) and `reset` (N,) (true where this step was an autoreset: obs is x₀, reward 0).
    /// An environment's error (e.g. MuJoCo unstable) is raised naming the environment;
    /// the others have stepped.
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<VecStepOut<'py>> {
        let mut g = self.lock();
        let n = g.envs.len();
        let us = matrix(actions, "actions", n, NU)?;
        let inner = &mut *g;
        let needs = inner.needs_reset.clone();
        let seeds = inner.seeds.clone();
        let us_ref = &us;
        let out: Vec<Result<Slot, trifinger::TaskError>> = py.detach(|| {
            self.each(&mut inner.envs, |i, e| {
                if needs[i] {
                    Ok(Slot::Reset(e.reset(seeds[i].wrapping_add(n as u64), None)))
                } else {
                    step_env(e, &us_ref[NU * i..NU * i + NU]).map(|s| Slot::Step(Box::new(s)))
                }
            })
        });
        let mut obs = Vec::with_capacity(n * NX);
        let mut rew = vec![0.0; n];
        let mut done = vec![false; n];
        let mut success = vec![false; n];
        let mut pos_err = vec![0.0; n];
        let mut yaw_err = vec![0.0; n];
        let mut cost = vec![0.0; n];
        let mut goal_free = vec![0.0; n];
        let mut tip_obj = vec![0.0; n];
        let mut u_term = vec![0.0; n];
        let mut prev = Vec::with_capacity(n * 3);
        let mut reset = vec![false; n];
        let mut first_err = None;
        for (i, r) in out.into_iter().enumerate() {
            match r {
                Ok(Slot::Reset(x)) => {
                    inner.seeds[i] = seeds[i].wrapping_add(n as u64);
                    inner.needs_reset[i] = false;
                    reset[i] = true;
                    obs.extend_from_slice(&x);
                    prev.extend_from_slice(&x[..3]);
                }
                Ok(Slot::Step(s)) => {
                    let (x, r, d, su, pe, ye, c, gf, p, terms) = *s;
                    tip_obj[i] = terms[0];
                    u_term[i] = terms[1];
                    obs.extend_from_slice(&x);
                    rew[i] = r;
                    done[i] = d;
                    inner.needs_reset[i] = d;
                    success[i] = su;
                    pos_err[i] = pe;
                    yaw_err[i] = ye;
                    cost[i] = c;
                    goal_free[i] = gf;
                    prev.extend_from_slice(&p);
                }
                Err(e) => {
                    let x = inner.envs[i].state();
                    obs.extend_from_slice(&x);
                    prev.extend_from_slice(&x[..3]);
                    if first_err.is_none() {
                        first_err = Some((i, e));
                    }
                }
            }
        }
        if let Some((i, e)) = first_err {
            let err = task_err(e);
            let msg = format!("environment {i}: {}", err.value(py));
            return Err(PyErr::from_type(err.get_type(py), msg));
        }
        let goals: Vec<f64> = inner
            .envs
            .iter()
            .flat_map(|e| e.goal().to_array())
            .collect();
        let info = PyDict::new(py);
        info.set_item("success", vec1_bool(py, success))?;
        info.set_item("pos_err", vec1(py, pos_err))?;
        info.set_item("yaw_err", vec1(py, yaw_err))?;
        info.set_item("cost", vec1(py, cost))?;
        info.set_item("cost_goal_free", vec1(py, goal_free))?;
        info.set_item("cost_tip_obj", vec1(py, tip_obj))?;
        info.set_item("cost_u", vec1(py, u_term))?;
        info.set_item("prev_achieved_goal", vec2(py, prev, n, 3))?;
        info.set_item("goal", vec2(py, goals, n, 3))?;
        info.set_item("reset", vec1_bool(py, reset))?;
        Ok((
            vec2(py, obs, n, NX),
            vec1(py, rew),
            vec1_bool(py, done),
            info,
        ))
    }

    /// The goals (N, 3).
    fn goals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let g = self.lock();
        let v: Vec<f64> = g.envs.iter().flat_map(|e| e.goal().to_array()).collect();
        vec2(py, v, g.envs.len(), 3)
    }

    /// The states (N, 9).
    fn states<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let g = self.lock();
        let v: Vec<f64> = g.envs.iter().flat_map(|e| e.state()).collect();
        vec2(py, v, g.envs.len(), NX)
    }

    fn __repr__(&self) -> String {
        format!(
            "RawVecEnv({:?}, num_envs={}, workers={})",
            self.task.source,
            self.lock().envs.len(),
            self.workers.n
        )
    }
}

fn vec1_bool(py: Python<'_>, v: Vec<bool>) -> Bound<'_, PyArray1<bool>> {
    numpy::IntoPyArray::into_pyarray(v, py)
}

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
