//! Training and evaluation from Python: the command line's own `lcsrl train` and `lcsrl eval`
//! (`lcsrl::cmd::train::run_with`, `lcsrl::cmd::eval::run`), so the configuration, the run
//! folder, the progress bar and the printed summary are the CLI's.

use std::path::PathBuf;

use clap::ValueEnum;
use lcsrl::cmd::eval::{EvalArgs, SolverArg};
use lcsrl::cmd::train::{MethodArg, TrainArgs};
use pyo3::prelude::*;

use crate::errors::{anyhow_err, value_err};

/// Runs `lcsrl train` in `out` (same arguments as the CLI's options). `on_iteration`, if
/// given, is called after each saved iteration with that iteration's metrics as a JSON
/// string (a `metrics.jsonl` line); an exception it raises (also Ctrl-C, checked there)
/// stops the run, which `resume=True` continues.
#[pyfunction]
#[pyo3(signature = (out, *, task=None, method=None, seed=None, config=None, resume=false, init_model=None, quiet=false, on_iteration=None))]
#[allow(clippy::too_many_arguments)]
pub fn train(
    py: Python<'_>,
    out: PathBuf,
    task: Option<String>,
    method: Option<String>,
    seed: Option<u64>,
    config: Option<PathBuf>,
    resume: bool,
    init_model: Option<PathBuf>,
    quiet: bool,
    on_iteration: Option<Py<PyAny>>,
) -> PyResult<()> {
    let method = method
        .map(|m| {
            MethodArg::from_str(&m, false).map_err(|_| {
                value_err(format!(
                    "unknown method {m:?} (known: vio, lcs-rl, ppo, pddm)"
                ))
            })
        })
        .transpose()?;
    if resume && init_model.is_some() {
        return Err(value_err("init_model cannot be used with resume"));
    }
    let args = TrainArgs {
        task,
        method,
        seed,
        out,
        config,
        resume,
        init_model,
        quiet,
    };
    // The exception raised by the callback (or a pending signal), re-raised as it was.
    let mut raised: Option<PyErr> = None;
    let result = py.detach(|| {
        lcsrl::cmd::train::run_with(args, |m| {
            Python::attach(|py| -> Result<(), PyErr> {
                py.check_signals()?;
                if let Some(cb) = &on_iteration {
                    let line = serde_json::to_string(m).expect("metrics serialise");
                    cb.call1(py, (line,))?;
                }
                Ok(())
            })
            .map_err(|e| {
                let msg = e.to_string();
                raised = Some(e);
                anyhow::anyhow!("stopped from Python: {msg}")
            })
        })
    });
    match (result, raised) {
        (Ok(()), _) => Ok(()),
        (Err(_), Some(e)) => Err(e),
        (Err(e), None) => Err(anyhow_err(e)),
    }
}

/// Runs `lcsrl eval` (same arguments as the CLI's options) and returns its JSON record (the
/// text of `--json`, written to `json` when given).
#[pyfunction]
#[pyo3(signature = (model, *, task=None, other_task=false, goals=1000, seed=0, bounds=None, config=None, solver=None, horizon=None, samples=None, shrink_horizon=false, json=None, episodes=None, verbose=false))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    py: Python<'_>,
    model: PathBuf,
    task: Option<String>,
    other_task: bool,
    goals: usize,
    seed: u64,
    bounds: Option<PathBuf>,
    config: Option<PathBuf>,
    solver: Option<String>,
    horizon: Option<usize>,
    samples: Option<usize>,
    shrink_horizon: bool,
    json: Option<PathBuf>,
    episodes: Option<PathBuf>,
    verbose: bool,
) -> PyResult<String> {
    if goals == 0 {
        return Err(value_err("goals must be at least 1"));
    }
    if other_task && task.is_none() {
        return Err(value_err("other_task=True needs task"));
    }
    let solver = solver
        .map(|s| {
            SolverArg::from_str(&s, false)
                .map_err(|_| value_err(format!("unknown solver {s:?} (known: native, ipopt)")))
        })
        .transpose()?;
    // Without a `json` path the record goes through a temporary file of this process.
    let (path, temporary) = match json {
        Some(p) => (p, false),
        None => {
            let n = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0);
            (
                std::env::temp_dir().join(format!("lcsrl-eval-{}-{n}.json", std::process::id())),
                true,
            )
        }
    };
    let args = EvalArgs {
        model,
        task,
        other_task,
        goals,
        seed,
        bounds,
        config,
        solver,
        horizon,
        // MPPI's candidates for a PDDM ensemble.
        samples,
        // Or a configuration with `mpc.shrink_horizon = true` (`config=`).
        shrink_horizon,
        json: Some(path.clone()),
        // Journaled beside the record (resumable by the same call after a kill).
        chunk_goals: lcsrl::cmd::eval::CHUNK_GOALS,
        episodes,
        // The CLI's summary only when asked: the record is the return value.
        quiet: !verbose,
    };
    let result = py.detach(|| lcsrl::cmd::eval::run(args));
    let text = result.and_then(|()| {
        std::fs::read_to_string(&path)
            .map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))
    });
    if temporary {
        let _ = std::fs::remove_file(&path);
        let _ = std::fs::remove_file(lcsrl::cmd::eval::journal_path_for(&path));
    }
    text.map_err(|e| {
        // The exception's class from the error, its message in this function's words.
        let err = anyhow_err(e);
        let msg = keyword_names(&err.value(py).to_string());
        PyErr::from_type(err.get_type(py), msg)
    })
}

/// The CLI's option names in an error of `lcsrl eval` as this function's keywords
/// (`--model` → `model`, `--other-task` → `other_task`).
fn keyword_names(msg: &str) -> String {
    let mut out = msg.to_string();
    for (flag, kw) in [
        ("--other-task", "other_task"),
        ("--shrink-horizon", "shrink_horizon"),
        ("--model", "model"),
        ("--task", "task"),
        ("--goals", "goals"),
        ("--seed", "seed"),
        ("--bounds", "bounds"),
        ("--config", "config"),
        ("--solver", "solver"),
        ("--horizon", "horizon"),
        ("--samples", "samples"),
        ("--json", "json_path"),
        ("--episodes", "episodes"),
    ] {
        out = out.replace(flag, kw);
    }
    out
}

/// `lcsrl eval`'s goal set: `n` (episode seed, goal [x, y, yaw]) pairs of `task`'s goal range
/// for `seed` (the CLI's `--seed`, 100 for the paper's evaluation), so that a policy of
/// another library is evaluated on the same episodes as `lcsrl eval --goals n --seed seed`
/// (`TriFingerEnv.reset(seed=s, options={"goal": g})`).
#[pyfunction]
#[pyo3(signature = (task=None, n=1000, seed=100))]
pub fn evaluation_set(
    task: Option<&Bound<'_, PyAny>>,
    n: usize,
    seed: u64,
) -> PyResult<Vec<(u64, [f64; 3])>> {
    if n == 0 || n > learn::config::MAX_COUNT {
        return Err(value_err(format!(
            "n = {n}: must be in [1, {}]",
            learn::config::MAX_COUNT
        )));
    }
    let task = crate::task::task_or_cube(task)?;
    Ok(learn::eval::eval_specs(seed, n, &task.task.goal)
        .into_iter()
        .map(|s| (s.seed, s.goal.expect("an evaluation goal").to_array()))
        .collect())
}
