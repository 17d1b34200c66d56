//! `lcsrl eval`: the LCS-MPC policy of a learned model, or PDDM's MPPI planner through a
//! learned ensemble (`ensemble.safetensors`), on N seeded goals.
//!
//! A model that lies in a run folder (`RUN/model.json`, `RUN/models/iter_NNN.json`,
//! `RUN/ensemble.safetensors`) is evaluated with what its run used: the task, `[mpc]` or
//! `[pddm]` of `RUN/config.toml` and, for the run's latest model, the input bounds of
//! `RUN/policy.json`. A `--task` other than the run's is refused unless `--other-task` says it
//! is meant. The output and the JSON say where each setting came from.

use crate::{errln, outln};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use serde::Serialize;

use lcs::io::write_atomic;
use learn::buffer::Episode;
use learn::config::{MpcSettings, TrainConfig};
use learn::eval::{eval_specs, evaluate_timed, summarise, EvalResult};
use learn::pddm::{collect_mppi, Ensemble, PddmSettings};
use learn::policy::Bounds;
use trifinger::Task;

use super::train::{is_task_file, load_task, run_task, task_label};
use crate::files::{check_outputs, check_writable_file};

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
    /// Plan min(H, steps left) steps ahead (`mpc.shrink_horizon = true`), overriding the
    /// configuration's (LCS models only).
    #[arg(long)]
    pub shrink_horizon: bool,
    /// Write the result, with the settings it was made with, to this JSON file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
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

/// The evaluation's JSON: the result and everything it depends on.
#[derive(Serialize)]
struct EvalRecord<'a> {
    #[serde(flatten)]
    result: &'a EvalResult,
    /// The model file evaluated.
    model: String,
    /// FNV-1a of the model file's bytes (which model this is; `lcsrl experiment` keeps an
    /// evaluation only while its cell's model has this digest).
    model_digest: String,
    /// The run folder the model lies in, if any.
    run: Option<String>,
    /// The configuration whose settings were used, if any.
    config: Option<String>,
    /// The task's name, and the `--task` value or config entry it was loaded from.
    task: String,
    task_source: String,
    /// Where the task came from: "run" (the run's config.toml), "--task".
    task_from: &'static str,
    /// The task the run was trained on (its config.toml), if known.
    trained_on: Option<String>,
    /// The evaluation's task is on purpose not the run's (--other-task).
    other_task: bool,
    goals_seed: u64,
    /// "lcs-mpc" or "mppi".
    planner: &'static str,
    bounds: Option<&'a Bounds>,
    bounds_from: String,
    mpc: Option<&'a MpcSettings>,
    pddm: Option<&'a PddmSettings>,
    /// The planner's (LCS-MPC or MPPI) and the environment's CPU per closed-loop step, ms
    /// (per-thread CPU time, measured in the loop).
    plan_cpu_ms: Option<f64>,
    env_cpu_ms: Option<f64>,
    wall_s: f64,
}

/// The run a model belongs to and the settings taken from it.
struct Provenance {
    run: Option<PathBuf>,
    /// The model is the run's latest (RUN/model.json, not RUN/models/iter_NNN.json).
    latest: bool,
    config_path: Option<PathBuf>,
    cfg: Option<TrainConfig>,
    task: Task,
    task_source: String,
    task_from: &'static str,
    other_task: bool,
}

/// The run folder of a run's config.toml (where its copy of a task file lies).
fn run_dir(config: &Option<PathBuf>) -> PathBuf {
    config
        .as_deref()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default()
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
    let mut outputs: Vec<(&str, &Path)> = Vec::new();
    for (p, option) in [(&args.json, "--json"), (&args.episodes, "--episodes")] {
        if let Some(p) = p {
            check_writable_file(p, option)?;
            outputs.push((option, p));
        }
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
    if args.model.extension().is_some_and(|e| e == "safetensors") {
        anyhow::ensure!(
            !args.shrink_horizon,
            "--shrink-horizon is for LCS models (MPPI plans its own horizon)"
        );
        return run_pddm(&args, &prov);
    }
    let task = &prov.task;
    let params = lcs::LcsParams::load(&args.model)?;
    let (bounds_path, bounds_note) = bounds_file(&args, &prov);
    let bounds = match &bounds_path {
        Some(p) => read_bounds(p)?,
        None => Bounds::symmetric(trifinger::NU, task.action_bound),
    };
    let mut settings = prov.cfg.as_ref().map(|c| c.mpc.clone()).unwrap_or_default();
    if let Some(s) = args.solver {
        settings.solver = s.name().into();
    }
    if let Some(h) = args.horizon {
        settings.horizon = h;
    }
    settings.shrink_horizon |= args.shrink_horizon;
    // A policy file's learned cost weights (`ppo.learn_cost`) replace the configuration's.
    if let Some(p) = &bounds_path {
        if let Some(w) = read_plan_cost(p)? {
            settings.plan_cost = learn::config::PlanCost::from_weights(&w);
        }
    }
    let started = std::time::Instant::now();
    let (r, eps, cpu) = evaluate_timed(
        task,
        &params.to_lcs(),
        &settings,
        &bounds,
        args.seed,
        args.goals,
    )?;
    let wall = started.elapsed().as_secs_f64();
    print_result(&args, &prov, &r);
    outln!("MPC failures  {}", r.mpc_failures);
    outln!(
        "MPC           {} H={}{} ε={:e}{}",
        settings.solver,
        settings.horizon,
        if settings.shrink_horizon {
            " (shrinking to the episode's end)"
        } else {
            ""
        },
        settings.epsilon,
        from(&prov.config_path)
    );
    if !settings.plan_cost.is_empty() {
        let w = settings.plan_cost.apply(&prov.task.cost);
        outln!(
            "planner cost  stage {} {} {} {}, final {} {} {} (tip_obj obj_pos obj_yaw u; \
             [mpc.plan_cost] or a learned policy file's; the reward keeps the task's)",
            w.tip_obj,
            w.obj_pos,
            w.obj_yaw,
            w.u,
            w.final_tip_obj,
            w.final_obj_pos,
            w.final_obj_yaw
        );
    }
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
    write_outputs(&args, &record, &eps)
}

/// " (from FILE)" or nothing.
fn from(p: &Option<PathBuf>) -> String {
    p.as_ref()
        .map(|p| format!(" (from {})", p.display()))
        .unwrap_or_default()
}

/// The run folder a model lies in, and whether the model is the run's latest (RUN/model.json or
/// a byte-for-byte copy beside it, not a file of its `models/`): its folder if that holds
/// config.toml, or the run above `models/` (models/iter_NNN.json).
fn run_folder_of(model: &Path) -> Option<(PathBuf, bool)> {
    let dir = model
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if dir.join("config.toml").is_file() {
        // The latest model is RUN/model.json, or a file beside it with the same bytes (another
        // file there, a copy of an older iteration say, is not what policy.json's bounds are for).
        let latest = model.file_name().is_some_and(|n| n == "model.json")
            || std::fs::read(model).ok() == std::fs::read(dir.join("model.json")).ok();
        return Some((dir.to_path_buf(), latest));
    }
    let up = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    (dir.file_name().is_some_and(|n| n == "models") && up.join("config.toml").is_file())
        .then(|| (up.to_path_buf(), false))
}

/// The run, its configuration and the task to evaluate on; `--task` against the run's is
/// checked here.
fn provenance(args: &EvalArgs) -> Result<Provenance> {
    let (run, latest) = match run_folder_of(&args.model) {
        Some((r, l)) => (Some(r), l),
        None => (None, false),
    };
    let config_path = args
        .config
        .clone()
        .or_else(|| run.as_ref().map(|r| r.join("config.toml")));
    let cfg = match &config_path {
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
    let (task, task_source, task_from, other_task) = match (&cfg, &args.task) {
        (None, None) => bail!(
            "--model {} lies in no run folder (no config.toml beside it or above models/), so \
             its task is not known: name it with --task NAME|FILE (or the run's configuration \
             with --config)",
            args.model.display()
        ),
        (None, Some(t)) => (load_task(t)?, t.clone(), "--task", false),
        (Some(c), None) => {
            let task = run_task(&run_dir(&config_path), &c.task).with_context(|| {
                format!(
                    "the run's task {:?} ({}) cannot be loaded here; name the same task with --task",
                    c.task,
                    shown(&config_path)
                )
            })?;
            (task, c.task.clone(), "run", false)
        }
        (Some(c), Some(t)) => {
            let given = load_task(t)?;
            let same = match run_task(&run_dir(&config_path), &c.task) {
                Ok(trained) => trained == given,
                Err(e) => {
                    // The run's task file is not where it was (a relative path from another
                    // folder, say): only the names can be compared.
                    let same = task_label(&c.task) == task_label(t);
                    if same {
                        errln!(
                            "warning: the run's task {:?} cannot be loaded here ({e:#}); taking --task {t} for it (same name)",
                            c.task
                        );
                    }
                    same
                }
            };
            if !same && !args.other_task {
                bail!(
                    "--task {t} is not the task the model was trained on: {:?} ({}); drop --task \
                     to evaluate on the run's task, or add --other-task to evaluate on another \
                     task on purpose",
                    c.task,
                    shown(&config_path)
                );
            }
            if !same {
                errln!(
                    "WARNING: evaluating on {t}, not on the run's task {:?} (--other-task)",
                    c.task
                );
            }
            (given, t.clone(), "--task", !same)
        }
    };
    Ok(Provenance {
        run,
        latest,
        config_path,
        cfg,
        task,
        task_source,
        task_from,
        other_task,
    })
}

fn shown(p: &Option<PathBuf>) -> String {
    p.as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default()
}

/// The bounds file to use and how the output describes the bounds.
fn bounds_file(args: &EvalArgs, prov: &Provenance) -> (Option<PathBuf>, String) {
    if let Some(b) = &args.bounds {
        return (Some(b.clone()), format!("{} (--bounds)", b.display()));
    }
    let robot = format!(
        "robot ±{} m (the task's action_bound)",
        prov.task.action_bound
    );
    let Some(run) = &prov.run else {
        return (None, robot);
    };
    let policy = run.join("policy.json");
    if prov.latest && policy.is_file() {
        (Some(policy.clone()), policy.display().to_string())
    } else if policy.is_file() {
        (
            None,
            format!(
                "{robot}; the run's {} holds its latest iteration's bounds, not this model's (give them with --bounds)",
                policy.display()
            ),
        )
    } else {
        (None, robot)
    }
}

/// The cost weights a policy file holds beside its bounds (a run's policy.json with
/// `ppo.learn_cost`), if any: finite and non-negative.
pub fn read_plan_cost(p: &Path) -> Result<Option<trifinger::CostWeights>> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("malformed {}", p.display()))?;
    let Some(w) = v.get("plan_cost") else {
        return Ok(None);
    };
    let w: trifinger::CostWeights = serde_json::from_value(w.clone())
        .with_context(|| format!("{}: malformed plan_cost", p.display()))?;
    let cfg = learn::config::PlanCost::from_weights(&w);
    let mut check = TrainConfig::default();
    check.mpc.plan_cost = cfg;
    check
        .validate()
        .with_context(|| format!("{}: plan_cost", p.display()))?;
    Ok(Some(w))
}

/// A bounds file: lo and hi of the task's action size, finite, lo < hi.
fn read_bounds(p: &Path) -> Result<Bounds> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    parse_bounds(&text, &format!("bounds file {}", p.display()))
}

/// The bounds JSON `{"lo": [...], "hi": [...]}` of a text (what `--bounds FILE` holds);
/// `what` names its source in errors.
pub fn parse_bounds(text: &str, what: &str) -> Result<Bounds> {
    let b: Bounds = serde_json::from_str(text).with_context(|| format!("malformed {what}"))?;
    if b.lo.len() != trifinger::NU || b.hi.len() != trifinger::NU {
        bail!("{what}: lo and hi need {} entries each", trifinger::NU);
    }
    if b.lo.iter().chain(&b.hi).any(|v| !v.is_finite())
        || b.lo.iter().zip(&b.hi).any(|(l, h)| l >= h)
    {
        bail!("{what}: lo and hi must be finite numbers with lo < hi (a box of no width leaves the planner nothing to choose)");
    }
    Ok(b)
}

/// The record's common part.
fn record<'a>(
    args: &EvalArgs,
    prov: &Provenance,
    r: &'a EvalResult,
    wall_s: f64,
) -> EvalRecord<'a> {
    EvalRecord {
        result: r,
        model: args.model.display().to_string(),
        model_digest: crate::experiment::final_eval::digest(&args.model).unwrap_or_default(),
        run: prov.run.as_ref().map(|p| p.display().to_string()),
        config: prov.config_path.as_ref().map(|p| p.display().to_string()),
        task: prov.task.name.clone(),
        task_source: prov.task_source.clone(),
        task_from: prov.task_from,
        trained_on: prov.cfg.as_ref().map(|c| c.task.clone()),
        other_task: prov.other_task,
        goals_seed: args.seed,
        planner: "",
        bounds: None,
        bounds_from: String::new(),
        mpc: None,
        pddm: None,
        plan_cpu_ms: None,
        env_cpu_ms: None,
        wall_s,
    }
}

/// Where a closed-loop step's time went (per-thread CPU, measured in the loop).
fn print_cpu(cpu: &learn::collect::StepCpu) {
    if let (Some(p), Some(e)) = (cpu.plan_ms(), cpu.env_ms()) {
        outln!(
            "CPU per step  planner {p:.3} ms, environment {e:.3} ms (planner/environment {:.2}; per-thread CPU over {} steps)",
            p / e,
            cpu.steps
        );
    }
}

fn print_result(args: &EvalArgs, prov: &Provenance, r: &EvalResult) {
    outln!(
        "== lcsrl eval: {} on {} ({} goals, seed {})",
        args.model.display(),
        prov.task.name,
        r.n_goals,
        args.seed
    );
    let whence = match (prov.task_from, prov.other_task) {
        ("run", _) => format!("the run's task, from {}", shown(&prov.config_path)),
        (_, true) => format!(
            "--task; NOT the run's task {:?} (--other-task)",
            prov.cfg.as_ref().map(|c| c.task.as_str()).unwrap_or("?")
        ),
        _ if prov.cfg.is_some() => {
            format!("--task, the run's task ({})", shown(&prov.config_path))
        }
        _ => "--task".to_string(),
    };
    outln!("task          {} ({whence})", prov.task_source);
    outln!(
        "success       {:.1}%  95% CI [{:.1}, {:.1}] (Wilson)",
        100.0 * r.success_rate,
        100.0 * r.ci95[0],
        100.0 * r.ci95[1]
    );
    outln!("mean pos err  {:.4} m", r.mean_pos_err);
    outln!("mean yaw err  {:.4} rad", r.mean_yaw_err);
}

fn write_outputs(args: &EvalArgs, record: &EvalRecord, eps: &[Episode]) -> Result<()> {
    if let Some(j) = &args.json {
        write_atomic(j, serde_json::to_string_pretty(record)?.as_bytes())
            .with_context(|| format!("writing {}", j.display()))?;
    }
    if let Some(p) = &args.episodes {
        let mut text = String::new();
        for e in eps {
            text.push_str(&serde_json::to_string(e)?);
            text.push('\n');
        }
        write_atomic(p, text.as_bytes()).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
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
    settings.validate()?;
    let started = std::time::Instant::now();
    let (eps, mut times, cpu) = collect_mppi(
        task,
        &ensemble,
        &settings,
        &eval_specs(args.seed, args.goals, &task.goal),
    )?;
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
        1e3 * learn::pddm::run::median(&mut times)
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
    write_outputs(args, &record, &eps)
}
