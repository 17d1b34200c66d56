//! `lcsrl eval`: the LCS-MPC policy of a learned model, or PDDM's MPPI planner through a
//! learned ensemble (`ensemble.safetensors`), on N seeded goals.
//!
//! A model that lies in a run folder (`RUN/model.json`, `RUN/models/iter_NNN.json`,
//! `RUN/ensemble.safetensors`) is evaluated with what its run used: the task, `[mpc]` or
//! `[pddm]` of `RUN/config.toml` and, for the run's latest model, the input bounds of
//! `RUN/policy.json`. A `--task` other than the run's is refused unless `--other-task` says it
//! is meant. The output and the JSON say where each setting came from.
//!
//! With `--json FILE` the goals run in chunks journaled to FILE.partial, so that the same
//! command resumes a killed evaluation with the same result (`journal`).
//!
//! The command here; the run and settings a model comes with in `provenance`, the bounds and
//! policy files in `bounds`, the printed summary and the JSON record in `output`.

use crate::outln;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use learn::config::MpcSettings;
use learn::eval::{episodes_timed, eval_specs, summarise};
use learn::pddm::{collect_mppi, Ensemble};
use learn::policy::Bounds;

use super::train::is_task_file;
use crate::files::{check_outputs, check_writable_file};

mod bounds;
mod journal;
mod output;
mod provenance;

use bounds::read_bounds;
pub use bounds::{parse_bounds, read_plan_cost};
pub use journal::{path_for as journal_path_for, CHUNK_GOALS};
use output::{from, print_cpu, print_mpc, print_result, record, write_outputs, EvalRecord};
use provenance::{bounds_file, provenance, Provenance};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A learned LCS (a run's model.json or models/iter_NNN.json, or any model JSON file), or
    /// a PDDM run's ensemble.safetensors (planned through with filtered MPPI, the `[pddm]`
    /// settings of the run's configuration).
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Task: a built-in name (`lcsrl task list`) or a task TOML file. Default: the task of
    /// the run the model lies in (its config.toml); a model outside a run folder needs it.
    /// A task other than the run's is refused (see --other-task).
    #[arg(long, value_name = "NAME|FILE")]
    pub task: Option<String>,
    /// Evaluate on --task although the model's run was trained on another task (on purpose,
    /// e.g. a transfer test); said in the output and the JSON.
    #[arg(long, requires = "task")]
    pub other_task: bool,
    /// Number of goals.
    #[arg(long, default_value_t = 1000, value_name = "N", value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub goals: usize,
    /// Seed of the goal set (a run evaluates during training on the goals of its config's
    /// eval.seed).
    #[arg(long, default_value_t = 0, value_name = "SEED")]
    pub seed: u64,
    /// MPC input bounds: a JSON file {"lo": [6 numbers], "hi": [6 numbers]} (m per step),
    /// such as a run's policy.json. Default: the run's policy.json for its latest model
    /// (model.json), else the robot's ±action_bound of the task.
    #[arg(long, value_name = "FILE")]
    pub bounds: Option<PathBuf>,
    /// The run's configuration (a config.toml): its task, and its `[mpc]` section (horizon,
    /// ε, solver, warm start) or for an ensemble its `[pddm]` section. Default: the
    /// config.toml of the run folder the model lies in (beside it, or above models/), else
    /// the defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// MPC solver, overriding the configuration's (LCS models only).
    #[arg(long, value_enum)]
    pub solver: Option<SolverArg>,
    /// MPC horizon H, overriding the configuration's (for an ensemble: MPPI's horizon).
    #[arg(long, value_name = "H", value_parser = crate::opts::count(1, 200))]
    pub horizon: Option<usize>,
    /// MPPI's samples N for an ensemble, overriding the run's `pddm.samples` (PDDM only; the
    /// planning-time front, issue 42).
    #[arg(long, value_name = "N", value_parser = crate::opts::count(1, 1_000_000))]
    pub samples: Option<usize>,
    /// Plan min(H, steps left) steps ahead (`mpc.shrink_horizon = true`), overriding the
    /// configuration's (LCS models only).
    #[arg(long)]
    pub shrink_horizon: bool,
    /// Write the result, with the settings it was made with, to this JSON file. The goals run
    /// in chunks of --chunk-goals, each journaled to FILE.partial once done: the same command,
    /// run again after a kill, evaluates only the goals not yet there, with the same result.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Goals per journaled chunk of a --json evaluation (how much a kill can cost).
    #[arg(long, default_value_t = journal::CHUNK_GOALS, value_name = "N", value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub chunk_goals: usize,
    /// Write every episode (goal, states, actions, success, errors) to this file, one JSON
    /// per line.
    #[arg(long, value_name = "FILE")]
    pub episodes: Option<PathBuf>,
    /// Print nothing (the result is in the --json record).
    #[arg(long)]
    pub quiet: bool,
}

/// `--solver`: the values of `[mpc] solver`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SolverArg {
    /// The native interior-point solver.
    Native,
    /// IPOPT (the reference).
    Ipopt,
}

impl SolverArg {
    fn name(self) -> &'static str {
        match self {
            SolverArg::Native => "native",
            SolverArg::Ipopt => "ipopt",
        }
    }
}

pub fn run(args: EvalArgs) -> Result<()> {
    if args.quiet {
        let mut args = args;
        args.quiet = false;
        return crate::out::quietly(|| run(args));
    }
    anyhow::ensure!(args.goals >= 1, "--goals must be at least 1");
    if let Some(h) = args.horizon {
        anyhow::ensure!(h >= 1, "--horizon must be at least 1");
    }
    anyhow::ensure!(
        args.model.is_file(),
        "--model {}: no such file",
        args.model.display()
    );
    let prov = provenance(&args)?;
    check_files(&args)?;
    if args.model.extension().is_some_and(|e| e == "safetensors") {
        anyhow::ensure!(
            !args.shrink_horizon,
            "--shrink-horizon is for LCS models (MPPI plans its own horizon)"
        );
        return run_pddm(&args, &prov);
    }
    anyhow::ensure!(
        args.samples.is_none(),
        "--samples is MPPI's, for an ensemble (a .safetensors file), not an LCS model"
    );
    let task = &prov.task;
    let params = lcs::LcsParams::load(&args.model)?;
    let (bounds_path, bounds_note) = bounds_file(&args, &prov);
    let bounds = match &bounds_path {
        Some(p) => read_bounds(p)?,
        None => Bounds::symmetric(trifinger::NU, task.action_bound),
    };
    let settings = mpc_settings(&args, &prov, bounds_path.as_deref())?;
    let started = std::time::Instant::now();
    let lcs = params.to_lcs();
    let key = journal_key(&args, &prov, "lcs-mpc", &settings, Some(&bounds))?;
    let done = journal::evaluate_in_chunks(
        journal_path(&args).as_deref(),
        &key,
        &eval_specs(args.seed, args.goals, &task.goal),
        args.chunk_goals,
        |specs| {
            let (eps, cpu) = episodes_timed(task, &lcs, &settings, &bounds, specs)?;
            Ok((eps, Vec::new(), cpu))
        },
    )?;
    let (eps, cpu) = (done.episodes, done.cpu);
    let r = summarise(&eps);
    let wall = started.elapsed().as_secs_f64();
    print_result(&args, &prov, &r);
    outln!("MPC failures  {}", r.mpc_failures);
    print_mpc(&settings, &prov);
    outln!("bounds        {bounds_note}");
    print_cpu(&cpu);
    outln!("wall          {wall:.1} s");
    let record = EvalRecord {
        planner: "lcs-mpc",
        plan_cpu_ms: cpu.plan_ms(),
        env_cpu_ms: cpu.env_ms(),
        bounds: Some(&bounds),
        bounds_from: bounds_note,
        mpc: Some(&settings),
        pddm: None,
        ..record(&args, &prov, &r, wall)
    };
    write_outputs(&args, &record, &eps)?;
    remove_journal(&args)
}

/// The journal of a --json evaluation (FILE.partial).
fn journal_path(args: &EvalArgs) -> Option<PathBuf> {
    args.json.as_deref().map(journal::path_for)
}

/// What a journal's episodes depend on: another model, task, goal set, planner, settings or
/// bounds starts a journal afresh.
fn journal_key(
    args: &EvalArgs,
    prov: &Provenance,
    planner: &str,
    settings: &impl serde::Serialize,
    bounds: Option<&Bounds>,
) -> Result<serde_json::Value> {
    Ok(serde_json::json!({
        "model_digest": crate::experiment::final_eval::digest(&args.model)?,
        "task": &prov.task,
        "goals_seed": args.seed,
        "n_goals": args.goals,
        "planner": planner,
        "settings": settings,
        "bounds": bounds,
    }))
}

/// The record written, its journal goes.
fn remove_journal(args: &EvalArgs) -> Result<()> {
    match journal_path(args).map(|p| (std::fs::remove_file(&p), p)) {
        Some((Err(e), p)) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(e).with_context(|| format!("removing {}", p.display()))
        }
        _ => Ok(()),
    }
}

/// The output files writable, and none of them one of the inputs.
fn check_files(args: &EvalArgs) -> Result<()> {
    let mut outputs: Vec<(&str, &Path)> = Vec::new();
    for (p, option) in [(&args.json, "--json"), (&args.episodes, "--episodes")] {
        if let Some(p) = p {
            check_writable_file(p, option)?;
            outputs.push((option, p));
        }
    }
    // The journal (FILE.partial) neither an input nor another output: it is removed at the end.
    let journal = journal_path(args);
    if let Some(j) = &journal {
        outputs.push(("--json's journal", j));
    }
    let mut inputs: Vec<(&str, &Path)> = vec![("--model", &args.model)];
    for (p, option) in [(&args.bounds, "--bounds"), (&args.config, "--config")] {
        if let Some(p) = p {
            inputs.push((option, p));
        }
    }
    if let Some(t) = args.task.as_deref().filter(|t| is_task_file(t)) {
        inputs.push(("--task", Path::new(t)));
    }
    check_outputs(&outputs, &inputs)?;
    Ok(())
}

/// The MPC settings: the configuration's, with the options' overrides and a policy file's
/// learned cost weights.
fn mpc_settings(
    args: &EvalArgs,
    prov: &Provenance,
    bounds_path: Option<&Path>,
) -> Result<MpcSettings> {
    let mut settings = prov.cfg.as_ref().map(|c| c.mpc.clone()).unwrap_or_default();
    if let Some(s) = args.solver {
        settings.solver = s.name().parse().map_err(anyhow::Error::msg)?;
    }
    if let Some(h) = args.horizon {
        settings.horizon = h;
    }
    settings.shrink_horizon |= args.shrink_horizon;
    // A policy file's learned cost weights (`ppo.learn_cost`) replace the configuration's.
    if let Some(p) = bounds_path {
        if let Some(w) = read_plan_cost(p)? {
            settings.plan_cost = learn::config::PlanCost::from_weights(&w);
        }
    }
    // The overrides within the configuration's own ranges (docs/options.md).
    settings.check_ranges()?;
    Ok(settings)
}

/// PDDM: filtered MPPI through the ensemble (the run's `[pddm]` settings) on the goal set.
fn run_pddm(args: &EvalArgs, prov: &Provenance) -> Result<()> {
    anyhow::ensure!(
        args.solver.is_none() && args.bounds.is_none(),
        "--solver and --bounds apply to LCS models, not to an ensemble ({})",
        args.model.display()
    );
    let task = &prov.task;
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
    let mut settings = prov
        .cfg
        .as_ref()
        .map(|c| c.pddm.clone())
        .unwrap_or_default();
    if let Some(h) = args.horizon {
        settings.horizon = h;
    }
    if let Some(n) = args.samples {
        settings.samples = n;
    }
    settings.validate()?;
    let started = std::time::Instant::now();
    let key = journal_key(args, prov, "mppi", &settings, None)?;
    let done = journal::evaluate_in_chunks(
        journal_path(args).as_deref(),
        &key,
        &eval_specs(args.seed, args.goals, &task.goal),
        args.chunk_goals,
        |specs| Ok(collect_mppi(task, &ensemble, &settings, specs)?),
    )?;
    let (eps, mut times, cpu) = (done.episodes, done.plan_wall_s, done.cpu);
    let r = summarise(&eps);
    let wall = started.elapsed().as_secs_f64();
    print_result(args, prov, &r);
    outln!("MPPI          {} degenerate weightings", r.mpc_failures);
    outln!(
        "planner       MPPI H={} N={} σ={} β={} κ={}, K={} members{}",
        settings.horizon,
        settings.samples,
        settings.sigma,
        settings.beta,
        settings.kappa,
        ensemble.members.len(),
        from(&prov.config_path)
    );
    outln!(
        "planning      {:.1} ms median per step",
        1e3 * learn::stats::median(&mut times)
    );
    print_cpu(&cpu);
    outln!("wall          {wall:.1} s");
    let record = EvalRecord {
        planner: "mppi",
        plan_cpu_ms: cpu.plan_ms(),
        env_cpu_ms: cpu.env_ms(),
        bounds_from: format!("±{} m (the task's action_bound)", task.action_bound),
        pddm: Some(&settings),
        ..record(args, prov, &r, wall)
    };
    write_outputs(args, &record, &eps)?;
    remove_journal(args)
}
