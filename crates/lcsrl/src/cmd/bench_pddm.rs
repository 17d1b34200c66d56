//! `lcsrl bench pddm`: PDDM's two costs (docs/reference.md §8), single thread: the fit of the ensemble
//! on all data (one iteration's training, candle) at given amounts of random-rollout data,
//! and one filtered-MPPI planning step (N samples × H steps × K members, batched) with the
//! candle and the plain-Rust forward pass, closed loop on the task.
//!
//! Wall times on a shared machine include waiting for the CPU, so the process's CPU time
//! (`/proc/self/stat`, 10 ms ticks; run with `RAYON_NUM_THREADS=1` so it is one thread's)
//! is reported beside them: per fit, and per planning step as the mean over all steps.

use crate::outln;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use learn::collect::{collect, Behaviour, EpisodeSpec};
use learn::pddm::run::{run_mppi_episode, samples_of};
use learn::pddm::{Ensemble, Forward, PddmSettings};
use learn::stats::median;
use trifinger::Env;

use super::train::load_task;
use learn::stats::percentile;

#[derive(Args, Debug)]
pub struct PddmArgs {
    /// Task: a built-in name (`lcsrl task list`) or a task TOML file.
    #[arg(long, default_value = "cube", value_name = "NAME|FILE")]
    pub task: String,
    /// Amounts of data (minutes, comma-separated) at which one fit is timed.
    #[arg(long, default_value = "1,6", value_delimiter = ',', value_parser = crate::opts::minutes)]
    pub minutes: Vec<f64>,
    /// Planning steps timed per backend (whole episodes).
    #[arg(long, default_value_t = 40, value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub plan_steps: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Serialize)]
struct FitTime {
    minutes_of_data: f64,
    transitions: usize,
    epochs: usize,
    fit_s: f64,
    fit_cpu_s: f64,
    final_loss: f64,
}

#[derive(Serialize)]
struct PlanTime {
    forward: String,
    steps: usize,
    median_ms: f64,
    p90_ms: f64,
    /// CPU time per step (mean over the steps, environment steps excluded).
    cpu_mean_ms: f64,
}

/// CPU seconds (user + system) of this process so far; NaN where /proc is unavailable.
fn process_cpu_s() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name: state is field 3, utime 14, stime 15.
    let rest = match stat.rfind(')') {
        Some(i) => &stat[i + 2..],
        None => return f64::NAN,
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
    match (tick(11), tick(12)) {
        (Some(u), Some(s)) => (u + s) / 100.0,
        _ => f64::NAN,
    }
}

#[derive(Serialize)]
struct PddmBench {
    task: String,
    ensemble: usize,
    hidden: Vec<usize>,
    samples: usize,
    horizon: usize,
    /// RAYON_NUM_THREADS as set (candle's matmul threads follow it).
    rayon_num_threads: String,
    fit: Vec<FitTime>,
    plan: Vec<PlanTime>,
}

pub fn run(a: PddmArgs) -> anyhow::Result<()> {
    anyhow::ensure!(!a.minutes.is_empty(), "--minutes: give at least one amount");
    anyhow::ensure!(a.plan_steps > 0, "--plan-steps must be at least 1");
    let task = load_task(&a.task)?;
    if let Some(p) = &a.json {
        crate::files::check_writable_file(p, "--json")?;
    }
    let s = PddmSettings::default();
    let (fits, ens) = time_fits(&a, &task, &s)?;
    let plans = time_plans(&a, &task, &s, &ens)?;
    let out = PddmBench {
        task: task.name.clone(),
        ensemble: s.ensemble,
        hidden: s.hidden.clone(),
        samples: s.samples,
        horizon: s.horizon,
        rayon_num_threads: std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
        fit: fits,
        plan: plans,
    };
    print_bench(&out, &s);
    if let Some(path) = &a.json {
        lcs::io::write_atomic(path, serde_json::to_string_pretty(&out)?.as_bytes())?;
        outln!("wrote {}", path.display());
    }
    Ok(())
}

/// One fit of a fresh ensemble per amount of data, on random rollouts; the last fit's
/// ensemble (the one planned through).
fn time_fits(
    a: &PddmArgs,
    task: &trifinger::Task,
    s: &PddmSettings,
) -> anyhow::Result<(Vec<FitTime>, Ensemble)> {
    let mut fits = Vec::new();
    let mut ens = Ensemble::new(trifinger::NX, trifinger::NU, &s.hidden, s.ensemble, a.seed);
    let max_min = a.minutes.iter().cloned().fold(0.0, f64::max);
    let clock = learn::clock::TaskClock::of(task);
    let episodes_of = |minutes: f64| clock.steps(minutes).div_ceil(task.episode_len);
    let n_eps = episodes_of(max_min);
    let specs: Vec<EpisodeSpec> = (0..n_eps)
        .map(|k| EpisodeSpec {
            seed: a.seed * 1_000_003 + k as u64,
            goal: None,
            noise_seed: None,
        })
        .collect();
    let eps = collect(task, Behaviour::Random, &specs)?;
    for &m in &a.minutes {
        anyhow::ensure!(m > 0.0, "--minutes: amounts must be positive (got {m})");
        let n_ep = episodes_of(m);
        let samples = samples_of(&eps[..n_ep]);
        let mut e = Ensemble::new(trifinger::NX, trifinger::NU, &s.hidden, s.ensemble, a.seed);
        let (t0, c0) = (Instant::now(), process_cpu_s());
        let loss = e.fit(&samples, s.fit(), a.seed)?;
        fits.push(FitTime {
            minutes_of_data: m,
            transitions: samples.len(),
            epochs: s.epochs,
            fit_s: t0.elapsed().as_secs_f64(),
            fit_cpu_s: process_cpu_s() - c0,
            final_loss: loss,
        });
        ens = e;
    }
    Ok((fits, ens))
}

/// `plan_steps` closed-loop planning steps per forward pass (candle, plain Rust).
fn time_plans(
    a: &PddmArgs,
    task: &trifinger::Task,
    s: &PddmSettings,
    ens: &Ensemble,
) -> anyhow::Result<Vec<PlanTime>> {
    let mut env = Env::new(task)?;
    let mut plans = Vec::new();
    for (forward, name) in [(Forward::Candle, "candle"), (Forward::Rust, "rust")] {
        let ps = PddmSettings {
            forward,
            ..s.clone()
        };
        let mut times = Vec::new();
        let mut k = 0;
        let mut cpu = 0.0;
        while times.len() < a.plan_steps {
            let c0 = process_cpu_s();
            let spec = EpisodeSpec {
                seed: a.seed + 77 + k,
                goal: None,
                noise_seed: None,
            };
            let (ep, t) = run_mppi_episode(&mut env, ens, &ps, spec)?;
            // The episode's CPU time less its environment steps' (timed apart below).
            cpu += process_cpu_s() - c0;
            let c1 = process_cpu_s();
            env.reset(spec.seed, spec.goal);
            for u in &ep.actions {
                env.step(u)?;
            }
            cpu -= process_cpu_s() - c1;
            times.extend(t.plan_wall_s);
            k += 1;
        }
        let n_steps = times.len();
        times.truncate(a.plan_steps);
        let mut sorted = times.clone();
        let med = median(&mut sorted);
        plans.push(PlanTime {
            forward: name.into(),
            steps: times.len(),
            median_ms: 1e3 * med,
            p90_ms: 1e3 * percentile(&sorted, 90.0),
            cpu_mean_ms: 1e3 * cpu / n_steps as f64,
        });
    }
    Ok(plans)
}

/// The results as tables.
fn print_bench(out: &PddmBench, s: &PddmSettings) {
    outln!(
        "== lcsrl bench pddm: {} ({} × MLP {:?}, N = {}, H = {}, RAYON_NUM_THREADS {})",
        out.task,
        out.ensemble,
        out.hidden,
        out.samples,
        out.horizon,
        out.rayon_num_threads
    );
    outln!("fit (one iteration, {} epochs, candle):", s.epochs);
    outln!("  minutes  transitions  fit s  fit CPU s  loss");
    for f in &out.fit {
        outln!(
            "  {:7.1}  {:11}  {:5.2}  {:9.2}  {:.4}",
            f.minutes_of_data,
            f.transitions,
            f.fit_s,
            f.fit_cpu_s,
            f.final_loss
        );
    }
    outln!("planning step (closed loop):");
    outln!("  forward  steps  median ms  p90 ms  CPU ms (mean)");
    for p in &out.plan {
        outln!(
            "  {:7}  {:5}  {:9.1}  {:6.1}  {:13.1}",
            p.forward,
            p.steps,
            p.median_ms,
            p.p90_ms,
            p.cpu_mean_ms
        );
    }
}
