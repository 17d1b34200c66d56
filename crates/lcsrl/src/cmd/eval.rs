//! `lcsrl eval`: the LCS-MPC policy of a learned model on N seeded goals.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use lcs::io::write_atomic;
use learn::config::{MpcSettings, TrainConfig};
use learn::eval::evaluate_episodes;
use learn::policy::Bounds;

use super::train::load_task;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A learned LCS (model.json of a run).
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
    /// MPC solver (`native` or `ipopt`), overriding the configuration's.
    #[arg(long)]
    pub solver: Option<String>,
    /// MPC horizon H, overriding the configuration's.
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
    let params = lcs::LcsParams::load(&args.model)?;
    let bounds_path = args.bounds.clone().or_else(|| {
        let p = args.model.with_file_name("policy.json");
        p.is_file().then_some(p)
    });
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
    let config_path = args.config.clone().or_else(|| {
        let p = args.model.with_file_name("config.toml");
        p.is_file().then_some(p)
    });
    let mut settings = match &config_path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            TrainConfig::from_toml_str(&text)
                .with_context(|| format!("run configuration {}", p.display()))?
                .mpc
        }
        None => MpcSettings::default(),
    };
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
    if let Some(j) = &args.json {
        write_atomic(j, serde_json::to_string_pretty(&r)?.as_bytes())?;
    }
    if let Some(p) = &args.episodes {
        let mut text = String::new();
        for e in &eps {
            text.push_str(&serde_json::to_string(e)?);
            text.push('\n');
        }
        write_atomic(p, text.as_bytes())?;
    }
    Ok(())
}
