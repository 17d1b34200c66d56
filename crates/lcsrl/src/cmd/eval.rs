//! `lcsrl eval`: the LCS-MPC policy of a learned model, or PDDM's MPPI planner through a
//! learned ensemble (`ensemble.safetensors`), on N seeded goals.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use lcs::io::write_atomic;
use learn::buffer::Episode;
use learn::config::{MpcSettings, TrainConfig};
use learn::eval::{eval_specs, evaluate_episodes, summarise, EvalResult};
use learn::pddm::{collect_mppi, Ensemble};
use learn::policy::Bounds;

use super::train::load_task;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A learned LCS (model.json of a run), or a PDDM run's ensemble.safetensors (planned
    /// through with filtered MPPI, the `[pddm]` settings of the run's configuration).
    #[arg(long)]
    pub model: PathBuf,
    /// Task: a built-in name or a task TOML file.
    #[arg(long, default_value = "cube")]
    pub task: String,
    /// Number of goals.
    #[arg(long, default_value_t = 1000)]
    pub goals: usize,
    /// Seed of the goal set.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// MPC input bounds (JSON {lo, hi}); default: policy.json beside the model if present,
    /// else the robot's bounds.
    #[arg(long)]
    pub bounds: Option<PathBuf>,
    /// The run's configuration, whose `[mpc]` section (horizon, ε, solver, warm start) the
    /// policy uses; default: config.toml beside the model if present, else the defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// MPC solver (`native` or `ipopt`), overriding the configuration's (LCS models only).
    #[arg(long)]
    pub solver: Option<String>,
    /// MPC horizon H, overriding the configuration's (for an ensemble: MPPI's horizon).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Write the result here as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write every episode (goal, states, actions, success, errors) here, one JSON per line.
    #[arg(long)]
    pub episodes: Option<PathBuf>,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let task = load_task(&args.task)?;
    if args.model.extension().is_some_and(|e| e == "safetensors") {
        return run_pddm(&args, &task);
    }
    let params = lcs::LcsParams::load(&args.model)?;
    let bounds_path = given_or_beside_model(&args.bounds, &args.model, "policy.json");
    let bounds = match &bounds_path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let b: Bounds = serde_json::from_str(&text)
                .with_context(|| format!("malformed bounds file {}", p.display()))?;
            if b.lo.len() != trifinger::NU || b.hi.len() != trifinger::NU {
                anyhow::bail!(
                    "bounds file {}: lo and hi need {} entries each",
                    p.display(),
                    trifinger::NU
                );
            }
            b
        }
        None => Bounds::symmetric(trifinger::NU, task.action_bound),
    };
    let (config_path, cfg) = run_config(&args)?;
    let mut settings = cfg.map(|c| c.mpc).unwrap_or_else(MpcSettings::default);
    if let Some(s) = &args.solver {
        settings.solver = s.clone();
    }
    if let Some(h) = args.horizon {
        anyhow::ensure!(h >= 1, "--horizon must be at least 1");
        settings.horizon = h;
    }
    let started = std::time::Instant::now();
    let (r, eps) = evaluate_episodes(
        &task,
        &params.to_lcs(),
        &settings,
        &bounds,
        args.seed,
        args.goals,
    )?;
    let wall = started.elapsed().as_secs_f64();
    print_result(&args, &task, &r);
    println!("MPC failures  {}", r.mpc_failures);
    println!(
        "MPC           {} H={} ε={:e}{}",
        settings.solver,
        settings.horizon,
        settings.epsilon,
        config_path
            .map(|p| format!(" (from {})", p.display()))
            .unwrap_or_default()
    );
    println!(
        "bounds        {}",
        bounds_path
            .map(|p| p.display().to_string())
            .unwrap_or("robot ±action_bound".into())
    );
    println!("wall          {wall:.1} s");
    write_outputs(&args, &r, &eps)
}

/// The file given on the command line, else the run folder's `name` beside the model if it exists.
fn given_or_beside_model(given: &Option<PathBuf>, model: &Path, name: &str) -> Option<PathBuf> {
    given.clone().or_else(|| {
        let p = model.with_file_name(name);
        p.is_file().then_some(p)
    })
}

/// The run's configuration: `--config`, else config.toml beside the model, else none.
fn run_config(args: &EvalArgs) -> Result<(Option<PathBuf>, Option<TrainConfig>)> {
    let path = given_or_beside_model(&args.config, &args.model, "config.toml");
    let cfg = match &path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(
                TrainConfig::from_toml_str(&text)
                    .with_context(|| format!("run configuration {}", p.display()))?,
            )
        }
        None => None,
    };
    Ok((path, cfg))
}

fn print_result(args: &EvalArgs, task: &trifinger::Task, r: &EvalResult) {
    println!(
        "== lcsrl eval: {} on {} ({} goals, seed {})",
        args.model.display(),
        task.name,
        r.n_goals,
        args.seed
    );
    println!(
        "success       {:.1}%  95% CI [{:.1}, {:.1}] (Wilson)",
        100.0 * r.success_rate,
        100.0 * r.ci95[0],
        100.0 * r.ci95[1]
    );
    println!("mean pos err  {:.4} m", r.mean_pos_err);
    println!("mean yaw err  {:.4} rad", r.mean_yaw_err);
}

fn write_outputs(args: &EvalArgs, r: &EvalResult, eps: &[Episode]) -> Result<()> {
    if let Some(j) = &args.json {
        write_atomic(j, serde_json::to_string_pretty(r)?.as_bytes())?;
    }
    if let Some(p) = &args.episodes {
        let mut text = String::new();
        for e in eps {
            text.push_str(&serde_json::to_string(e)?);
            text.push('\n');
        }
        write_atomic(p, text.as_bytes())?;
    }
    Ok(())
}

/// PDDM: filtered MPPI through the ensemble (the run's `[pddm]` settings) on the goal set.
fn run_pddm(args: &EvalArgs, task: &trifinger::Task) -> Result<()> {
    anyhow::ensure!(
        args.solver.is_none() && args.bounds.is_none(),
        "--solver and --bounds apply to LCS models, not to an ensemble ({})",
        args.model.display()
    );
    let ensemble = Ensemble::load_safetensors(&args.model)?;
    anyhow::ensure!(
        ensemble.nx == trifinger::NX && ensemble.nu == trifinger::NU,
        "{}: an ensemble for nx = {}, nu = {}; the task has nx = {}, nu = {}",
        args.model.display(),
        ensemble.nx,
        ensemble.nu,
        trifinger::NX,
        trifinger::NU
    );
    let (config_path, cfg) = run_config(args)?;
    let mut settings = cfg.map(|c| c.pddm).unwrap_or_default();
    if let Some(h) = args.horizon {
        anyhow::ensure!(h >= 1, "--horizon must be at least 1");
        settings.horizon = h;
    }
    settings.validate()?;
    let started = std::time::Instant::now();
    let (eps, mut times) = collect_mppi(
        task,
        &ensemble,
        &settings,
        &eval_specs(args.seed, args.goals),
    )?;
    let r = summarise(&eps);
    let wall = started.elapsed().as_secs_f64();
    print_result(args, task, &r);
    println!("MPPI          {} degenerate weightings", r.mpc_failures);
    println!(
        "planner       MPPI H={} N={} σ={} β={} κ={}, K={} members{}",
        settings.horizon,
        settings.samples,
        settings.sigma,
        settings.beta,
        settings.kappa,
        ensemble.members.len(),
        config_path
            .map(|p| format!(" (from {})", p.display()))
            .unwrap_or_default()
    );
    println!(
        "planning      {:.1} ms median per step",
        1e3 * learn::pddm::run::median(&mut times)
    );
    println!("wall          {wall:.1} s");
    write_outputs(args, &r, &eps)
}
