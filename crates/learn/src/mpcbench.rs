//! The learned-model rows of `lcsrl bench mpc`: what the project's MPC really solves.
//!
//! Per model (a learned `model.json`, its bounds, its task):
//! 1. the closed-loop states: `episodes` evaluation episodes (goals of [`crate::eval::eval_specs`] at
//!    `seed`) driven by the reference settings (training's and evaluation's own MPC);
//! 2. per solver configuration, the same sequence of states re-solved in order, each solve
//!    warm-started from that solver's previous plan shifted (what [`MpcPolicy`] does along an
//!    episode): time, iterations, failures and the objective reached, against the objective
//!    of the first configuration on the same state;
//! 3. the VJP wᵀdμ/dΘ that PPO takes per sample (`mpc::vjp_theta`) at the reference's
//!    solutions;
//! 4. per solver configuration, closed-loop task success on a fixed goal set (that solver
//!    drives the episodes).
//!
//! Times are single-threaded wall times of the calls the project makes (the policy's solve,
//! with its warm start and fallback).

use std::time::Instant;

use lcs::LcsParams;
use serde::Serialize;
use trifinger::{Goal, Task};

use crate::config::MpcSettings;
use crate::eval::evaluate_episodes;
use crate::policy::{Bounds, MpcPolicy};
use crate::stats::percentile;
use crate::LearnError;

/// A learned model to benchmark on.
pub struct LoopModel {
    pub name: String,
    pub params: LcsParams,
    pub bounds: Bounds,
    pub task: Task,
}

/// A solver configuration (a row).
#[derive(Clone, Debug, Serialize)]
pub struct LoopSolver {
    pub label: String,
    pub settings: MpcSettings,
}

/// Settings of the benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct LoopBenchConfig {
    /// Episodes whose states are re-solved (each about `task.steps` states).
    pub episodes: usize,
    /// Goals of the closed-loop success test per solver (0: skip it).
    pub success_goals: usize,
    /// Seed of both goal sets (the timing episodes are the first goals of the success set).
    pub seed: u64,
    /// The configurations; the first one drives the recorded episodes.
    pub solvers: Vec<LoopSolver>,
    /// The row whose objective is the reference of every row's (IPOPT when it runs).
    pub reference: usize,
    /// Timing replays per row (interleaved).
    pub repeat: usize,
}

/// One solver on one model.
#[derive(Clone, Debug, Serialize)]
pub struct LoopRow {
    pub model: String,
    pub solver: String,
    pub median_ms: f64,
    pub p90_ms: f64,
    pub iterations_median: f64,
    pub iterations_p90: f64,
    pub solves: usize,
    /// Solves that failed (the policy acted with the previous plan's next input, counted).
    pub failures: usize,
    /// Solves whose warm start failed and a cold restart converged (the solver's own
    /// fallback chain; IPOPT has none).
    pub restarted: usize,
    /// Median over states of (f − f_ref)/|f_ref|, f the objective reached, f_ref the
    /// reference row's on the same state (0 for the reference itself).
    pub objective_excess_median: f64,
    /// Share of the states where f exceeds f_ref by more than 1e-6 relative.
    pub objective_worse_fraction: f64,
    /// Share where f is below f_ref by more than 1e-6 relative (a better local optimum).
    pub objective_better_fraction: f64,
    /// Closed-loop success on the success goal set (None when skipped).
    pub success_rate: Option<f64>,
    pub success_goals: usize,
    /// MPC failures during the success episodes.
    pub success_mpc_failures: usize,
}

/// The VJP timing on one model.
#[derive(Clone, Debug, Serialize)]
pub struct VjpRow {
    pub model: String,
    pub median_ms: f64,
    pub p90_ms: f64,
    pub count: usize,
    pub failures: usize,
}

/// The benchmark's result.
#[derive(Clone, Debug, Serialize)]
pub struct LoopReport {
    pub rows: Vec<LoopRow>,
    pub vjp: Vec<VjpRow>,
    pub config: LoopBenchConfig,
}

/// An episode's goal and its states x_0 .. x_T.
type GoalStates = (Goal, Vec<Vec<f64>>);

/// The closed-loop states (x_t, goal) of `episodes` evaluation episodes under `settings`.
fn recorded_states(
    m: &LoopModel,
    settings: &MpcSettings,
    seed: u64,
    episodes: usize,
) -> Result<Vec<GoalStates>, LearnError> {
    let (_, eps) = evaluate_episodes(
        &m.task,
        &m.params.to_lcs(),
        settings,
        &m.bounds,
        seed,
        episodes,
    )?;
    Ok(eps
        .into_iter()
        .map(|e| {
            let goal = Goal {
                pos: [e.goal[0], e.goal[1]],
                yaw: e.goal[2],
            };
            // x_0 .. x_{T−1}: the states an action was planned at.
            let n = e.actions.len();
            (goal, e.states.into_iter().take(n).collect())
        })
        .collect())
}

/// One row's replay of the recorded states.
#[derive(Default)]
struct Replay {
    times: Vec<f64>,
    iters: Vec<f64>,
    objs: Vec<f64>,
    failures: usize,
    restarted: usize,
    t_vjp: Vec<f64>,
    vjp_fail: usize,
}

/// Re-solves every recorded state in order with `s`, warm-starting along each episode.
fn replay(
    m: &LoopModel,
    s: &LoopSolver,
    states: &[(Goal, Vec<Vec<f64>>)],
    with_vjp: bool,
) -> Result<Replay, LearnError> {
    let mut pol = MpcPolicy::new(m.params.to_lcs(), &m.task.cost, &s.settings, &m.bounds)?;
    let mut r = Replay::default();
    for (goal, xs) in states {
        pol.reset();
        for x in xs {
            let before = pol.failures();
            let t = Instant::now();
            let (_, sol) = pol.act_with_plan(x, goal);
            r.times.push(t.elapsed().as_secs_f64() * 1e3);
            match sol {
                Some(sol) if pol.failures() == before => {
                    r.iters.push(sol.iterations as f64);
                    r.restarted += (sol.restarts > 0) as usize;
                    r.objs.push(sol.objective);
                    if with_vjp {
                        // PPO's per-sample VJP, with a weight of unit scale on μ.
                        let w = nalgebra::DVector::from_fn(sol.u[0].len(), |i, _| {
                            if i % 2 == 0 {
                                1.0
                            } else {
                                -0.5
                            }
                        });
                        let t = Instant::now();
                        let g = mpc::vjp_theta(pol.problem(), &sol, &m.params, &w);
                        let ms = t.elapsed().as_secs_f64() * 1e3;
                        match g {
                            Ok(_) => r.t_vjp.push(ms),
                            Err(_) => r.vjp_fail += 1,
                        }
                    }
                }
                _ => {
                    r.failures += 1;
                    r.objs.push(f64::NAN);
                }
            }
        }
    }
    Ok(r)
}

/// A row's objectives against the reference row's, where both are finite: the relative
/// excess of each, and the fractions worse and better by more than 1e-6 (NaN when none).
struct ObjectiveComparison {
    excess: Vec<f64>,
    worse: f64,
    better: f64,
}

impl ObjectiveComparison {
    fn of(objs: &[f64], f_ref: &[f64]) -> Self {
        let (mut excess, mut worse, mut better, mut n_cmp) = (vec![], 0usize, 0usize, 0usize);
        for (f, fr) in objs.iter().zip(f_ref) {
            if f.is_finite() && fr.is_finite() {
                let e = (f - fr) / fr.abs().max(1e-12);
                excess.push(e);
                n_cmp += 1;
                if e > 1e-6 {
                    worse += 1;
                } else if e < -1e-6 {
                    better += 1;
                }
            }
        }
        let frac = |k: usize| {
            if n_cmp == 0 {
                f64::NAN
            } else {
                k as f64 / n_cmp as f64
            }
        };
        Self {
            excess,
            worse: frac(worse),
            better: frac(better),
        }
    }
}

/// Runs the benchmark on `models`; `progress` is called after each step. The timing replays
/// are repeated `repeat` times, the rows interleaved, so that a slow spell of the machine
/// falls on every row alike; iterations, failures and objectives are those of the first.
pub fn run(
    cfg: &LoopBenchConfig,
    models: &[LoopModel],
    mut progress: impl FnMut(&str),
) -> Result<LoopReport, LearnError> {
    if cfg.solvers.is_empty() {
        return Err(LearnError::Config("bench: no solver configuration".into()));
    }
    if cfg.episodes == 0 || cfg.repeat == 0 {
        return Err(LearnError::Config(
            "bench: episodes and repeat must be at least 1".into(),
        ));
    }
    if cfg.reference >= cfg.solvers.len() {
        return Err(LearnError::Config(format!(
            "bench: reference row {} of {} rows",
            cfg.reference,
            cfg.solvers.len()
        )));
    }
    let mut rows = Vec::new();
    let mut vjp = Vec::new();
    for m in models {
        let lcs = m.params.to_lcs();
        let states = recorded_states(m, &cfg.solvers[0].settings, cfg.seed, cfg.episodes)?;
        progress(&format!(
            "{}: {} recorded states",
            m.name,
            states.iter().map(|s| s.1.len()).sum::<usize>()
        ));
        let mut reps: Vec<Replay> = Vec::new();
        for rep in 0..cfg.repeat {
            for (si, s) in cfg.solvers.iter().enumerate() {
                let r = replay(m, s, &states, si == 0)?;
                if rep == 0 {
                    reps.push(r);
                } else {
                    reps[si].times.extend(r.times);
                    reps[si].t_vjp.extend(r.t_vjp);
                }
            }
        }
        progress(&format!("{}: timing done", m.name));
        let f_ref = reps[cfg.reference].objs.clone();
        vjp.push(VjpRow {
            model: m.name.clone(),
            median_ms: percentile(&reps[0].t_vjp, 50.0),
            p90_ms: percentile(&reps[0].t_vjp, 90.0),
            count: reps[0].t_vjp.len(),
            failures: reps[0].vjp_fail,
        });
        for (s, r) in cfg.solvers.iter().zip(&reps) {
            let cmp = ObjectiveComparison::of(&r.objs, &f_ref);
            let (success_rate, success_mpc_failures) = if cfg.success_goals > 0 {
                let (res, _) = evaluate_episodes(
                    &m.task,
                    &lcs,
                    &s.settings,
                    &m.bounds,
                    cfg.seed,
                    cfg.success_goals,
                )?;
                (Some(res.success_rate), res.mpc_failures)
            } else {
                (None, 0)
            };
            progress(&format!("{}: {} done", m.name, s.label));
            rows.push(LoopRow {
                model: m.name.clone(),
                solver: s.label.clone(),
                median_ms: percentile(&r.times, 50.0),
                p90_ms: percentile(&r.times, 90.0),
                iterations_median: percentile(&r.iters, 50.0),
                iterations_p90: percentile(&r.iters, 90.0),
                solves: r.objs.len(),
                failures: r.failures,
                restarted: r.restarted,
                objective_excess_median: percentile(&cmp.excess, 50.0),
                objective_worse_fraction: cmp.worse,
                objective_better_fraction: cmp.better,
                success_rate,
                success_goals: cfg.success_goals,
                success_mpc_failures,
            });
        }
    }
    Ok(LoopReport {
        rows,
        vjp,
        config: cfg.clone(),
    })
}
