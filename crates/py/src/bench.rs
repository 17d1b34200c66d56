//! The Rust side of `python -m lcsrl.bench`: the same work as the Python side, timed in Rust
//! (each call to the library timed by `Instant`, as `lcsrl bench env` and `lcsrl bench mpc` do).

use std::time::Instant;

use numpy::PyArray1;
use pyo3::prelude::*;
use rayon::prelude::*;
use trifinger::{Env, Goal, NU, NX};

use crate::arrays::{matrix, rows, vec1};
use crate::errors::{mpc_err, task_err, value_err};
use crate::mpc::PyMpc;
use crate::task::task_arg;
use crate::workers::Workers;

/// Milliseconds of each `Env::step` over `actions` (S, 6), one environment, reset with
/// `seed`, `seed + 1`, ... at each episode's start (resets not timed).
#[pyfunction]
pub fn env_steps_ms<'py>(
    py: Python<'py>,
    task: &Bound<'py, PyAny>,
    seed: u64,
    actions: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let task = task_arg(task)?;
    let (us, n, _) = rows(actions, "actions", NU)?;
    let times = py.detach(|| -> Result<Vec<f64>, trifinger::TaskError> {
        let mut env = Env::new(&task.task)?;
        let len = task.task.episode_len;
        let mut out = Vec::with_capacity(n);
        for k in 0..n {
            if k % len == 0 {
                env.reset(seed.wrapping_add((k / len) as u64), None);
            }
            let t0 = Instant::now();
            env.step(&us[NU * k..NU * k + NU])?;
            out.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        Ok(out)
    });
    Ok(vec1(py, times.map_err(task_err)?))
}

/// Seconds of wall time for `num_envs` environments to take `steps` steps each with zero
/// actions on `workers` threads (1: sequential), without Python in between: with `install`
/// false the loop of `RawVecEnv.step` (the caller and `workers − 1` pool threads claiming
/// environments), with `install` true the scheme before it (rayon's `install` of a parallel
/// iterator on a pool of `workers` threads), for comparing the two side by side.
#[pyfunction]
#[pyo3(signature = (task, num_envs, workers, steps, install=false))]
pub fn vec_steps_s(
    py: Python<'_>,
    task: &Bound<'_, PyAny>,
    num_envs: usize,
    workers: usize,
    steps: usize,
    install: bool,
) -> PyResult<f64> {
    if num_envs == 0 || workers == 0 {
        return Err(value_err("num_envs and workers must be at least 1"));
    }
    let task = task_arg(task)?;
    let r = py.detach(|| -> Result<f64, String> {
        let first = Env::new(&task.task).map_err(|e| e.to_string())?;
        let mut envs = vec![first; num_envs];
        for (i, e) in envs.iter_mut().enumerate() {
            e.reset(i as u64, None);
        }
        let ours = Workers::new(workers)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(workers)
            .build()
            .map_err(|e| e.to_string())?;
        let len = task.task.episode_len;
        let t0 = Instant::now();
        for s in 0..steps {
            let step = |e: &mut Env| {
                if s > 0 && s % len == 0 {
                    e.reset(s as u64, None);
                }
                e.step(&[0.0; NU]).map(|_| ()).map_err(|e| e.to_string())
            };
            if install && workers > 1 {
                pool.install(|| envs.par_iter_mut().try_for_each(step))?;
            } else {
                ours.each(&mut envs, |_, e| step(e))
                    .into_iter()
                    .collect::<Result<Vec<()>, String>>()?;
            }
        }
        Ok(t0.elapsed().as_secs_f64())
    });
    r.map_err(value_err)
}

/// Milliseconds of each warm-started MPC solve along `states` (S, 9) for `goals` (S, 3), the
/// warm start forgotten where `resets` (S,) is true: `Mpc.solve` without Python in between.
#[pyfunction]
pub fn mpc_solves_ms<'py>(
    py: Python<'py>,
    mpc: &PyMpc,
    states: &Bound<'py, PyAny>,
    goals: &Bound<'py, PyAny>,
    resets: Vec<bool>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (xs, n, _) = rows(states, "states", NX)?;
    let gs = matrix(goals, "goals", n, 3)?;
    if resets.len() != n {
        return Err(value_err(format!(
            "resets: expected {n} entries, got {}",
            resets.len()
        )));
    }
    let times = mpc.with_policy(|pol| {
        py.detach(|| -> Result<Vec<f64>, mpc::MpcError> {
            let mut out = Vec::with_capacity(n);
            for k in 0..n {
                if resets[k] {
                    pol.reset();
                }
                let g = Goal {
                    pos: [gs[3 * k], gs[3 * k + 1]],
                    yaw: gs[3 * k + 2],
                };
                let t0 = Instant::now();
                let sol = pol.solve(&xs[NX * k..NX * k + NX], &g)?;
                out.push(t0.elapsed().as_secs_f64() * 1e3);
                std::hint::black_box(sol);
            }
            Ok(out)
        })
    });
    Ok(vec1(py, times.map_err(mpc_err)?))
}
