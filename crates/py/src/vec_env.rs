//! `lcsrl.VecTriFingerEnv`: N environments stepped in parallel in Rust (on `Workers`, the
//! GIL released), with Gymnasium's next-step autoreset or the same-step one (Stable-Baselines3's
//! convention, `autoreset="same-step"`).

use std::sync::Mutex;

use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use trifinger::{Env, NU, NX};

use crate::arrays::{matrix, vec1, vec2};
use crate::env::{goal_of, step_env, StepOut};
use crate::errors::{task_err, value_err};
use crate::task::{task_or_cube, PyTask};
use crate::workers::Workers;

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
    /// Same-step autoreset: an episode's last step resets its environment at once (obs is
    /// the next x₀; the last state is `info["final_obs"]`).
    same_step: bool,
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

/// One environment's part of a vector step.
enum Slot {
    Reset([f64; NX]),
    /// A step, and with same-step autoreset the next episode's x₀ and goal after a last step.
    Step(Box<StepOut>, Option<([f64; NX], [f64; 3])>),
}

#[pymethods]
impl PyVecEnv {
    #[new]
    #[pyo3(signature = (task=None, num_envs=2, *, workers=None, autoreset="next-step"))]
    fn new(
        py: Python<'_>,
        task: Option<&Bound<'_, PyAny>>,
        num_envs: usize,
        workers: Option<usize>,
        autoreset: &str,
    ) -> PyResult<Self> {
        let same_step = match autoreset {
            "next-step" => false,
            "same-step" => true,
            other => {
                return Err(value_err(format!(
                    "autoreset = {other:?}: \"next-step\" (Gymnasium's default) or \"same-step\" (Stable-Baselines3's)"
                )))
            }
        };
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
            same_step,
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
    /// `"next-step"` or `"same-step"`.
    #[getter]
    fn autoreset(&self) -> &'static str {
        if self.same_step {
            "same-step"
        } else {
            "next-step"
        }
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
        let same_step = self.same_step;
        let seeds = inner.seeds.clone();
        let us_ref = &us;
        let out: Vec<Result<Slot, trifinger::TaskError>> = py.detach(|| {
            self.each(&mut inner.envs, |i, e| {
                if needs[i] {
                    Ok(Slot::Reset(e.reset(seeds[i].wrapping_add(n as u64), None)))
                } else {
                    step_env(e, &us_ref[NU * i..NU * i + NU]).map(|s| {
                        // Same-step autoreset: the next episode starts now (the goal of the
                        // one that ended read first).
                        let next = (same_step && s.2).then(|| {
                            let goal = e.goal().to_array();
                            (e.reset(seeds[i].wrapping_add(n as u64), None), goal)
                        });
                        Slot::Step(Box::new(s), next)
                    })
                }
            })
        });
        let mut o = StepArrays::new(n);
        let mut first_err = None;
        for (i, r) in out.into_iter().enumerate() {
            match r {
                Ok(Slot::Reset(x)) => {
                    inner.seeds[i] = seeds[i].wrapping_add(n as u64);
                    inner.needs_reset[i] = false;
                    o.reset[i] = true;
                    o.obs.extend_from_slice(&x);
                    o.prev.extend_from_slice(&x[..3]);
                }
                Ok(Slot::Step(s, next)) => {
                    let done = s.2;
                    if next.is_some() {
                        inner.seeds[i] = seeds[i].wrapping_add(n as u64);
                    }
                    inner.needs_reset[i] = done && !same_step;
                    o.record(i, *s, next);
                }
                Err(e) => {
                    let x = inner.envs[i].state();
                    o.obs.extend_from_slice(&x);
                    o.prev.extend_from_slice(&x[..3]);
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
        o.into_py(py, goals, self.same_step)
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
            "RawVecEnv({:?}, num_envs={}, workers={}, autoreset={:?})",
            self.task.source,
            self.lock().envs.len(),
            self.workers.n,
            self.autoreset()
        )
    }
}

fn vec1_bool(py: Python<'_>, v: Vec<bool>) -> Bound<'_, PyArray1<bool>> {
    numpy::IntoPyArray::into_pyarray(v, py)
}

/// One `step`'s output arrays, filled environment by environment.
struct StepArrays {
    n: usize,
    obs: Vec<f64>,
    rew: Vec<f64>,
    done: Vec<bool>,
    success: Vec<bool>,
    pos_err: Vec<f64>,
    yaw_err: Vec<f64>,
    cost: Vec<f64>,
    goal_free: Vec<f64>,
    tip_obj: Vec<f64>,
    u_term: Vec<f64>,
    prev: Vec<f64>,
    reset: Vec<bool>,
    /// Same-step autoreset: the last state and goal of each episode that ended (NaN
    /// elsewhere).
    final_obs: Vec<f64>,
    final_goal: Vec<f64>,
}

impl StepArrays {
    fn new(n: usize) -> Self {
        Self {
            n,
            obs: Vec::with_capacity(n * NX),
            rew: vec![0.0; n],
            done: vec![false; n],
            success: vec![false; n],
            pos_err: vec![0.0; n],
            yaw_err: vec![0.0; n],
            cost: vec![0.0; n],
            goal_free: vec![0.0; n],
            tip_obj: vec![0.0; n],
            u_term: vec![0.0; n],
            prev: Vec::with_capacity(n * 3),
            reset: vec![false; n],
            final_obs: vec![f64::NAN; n * NX],
            final_goal: vec![f64::NAN; n * 3],
        }
    }

    /// Environment `i`'s step; `next` the first state of the episode a same-step autoreset
    /// began, and the goal of the one that ended.
    fn record(&mut self, i: usize, s: StepOut, next: Option<([f64; NX], [f64; 3])>) {
        let (x, r, d, su, pe, ye, c, gf, p, terms) = s;
        self.tip_obj[i] = terms[0];
        self.u_term[i] = terms[1];
        match next {
            Some((x0, goal)) => {
                self.final_obs[NX * i..NX * i + NX].copy_from_slice(&x);
                self.final_goal[3 * i..3 * i + 3].copy_from_slice(&goal);
                self.obs.extend_from_slice(&x0);
            }
            None => self.obs.extend_from_slice(&x),
        }
        self.rew[i] = r;
        self.done[i] = d;
        self.success[i] = su;
        self.pos_err[i] = pe;
        self.yaw_err[i] = ye;
        self.cost[i] = c;
        self.goal_free[i] = gf;
        self.prev.extend_from_slice(&p);
    }

    /// `(obs (N, 9), rewards (N,), dones (N,), info)`.
    fn into_py<'py>(
        self,
        py: Python<'py>,
        goals: Vec<f64>,
        same_step: bool,
    ) -> PyResult<VecStepOut<'py>> {
        let n = self.n;
        let info = PyDict::new(py);
        info.set_item("success", vec1_bool(py, self.success))?;
        info.set_item("pos_err", vec1(py, self.pos_err))?;
        info.set_item("yaw_err", vec1(py, self.yaw_err))?;
        info.set_item("cost", vec1(py, self.cost))?;
        info.set_item("cost_goal_free", vec1(py, self.goal_free))?;
        info.set_item("cost_tip_obj", vec1(py, self.tip_obj))?;
        info.set_item("cost_u", vec1(py, self.u_term))?;
        info.set_item("prev_achieved_goal", vec2(py, self.prev, n, 3))?;
        info.set_item("goal", vec2(py, goals, n, 3))?;
        info.set_item("reset", vec1_bool(py, self.reset))?;
        if same_step {
            info.set_item("final_obs", vec2(py, self.final_obs, n, NX))?;
            info.set_item("final_goal", vec2(py, self.final_goal, n, 3))?;
        }
        Ok((
            vec2(py, self.obs, n, NX),
            vec1(py, self.rew),
            vec1_bool(py, self.done),
            info,
        ))
    }
}
