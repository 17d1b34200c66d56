//! What `lcsrl eval` prints and writes: the summary, the JSON record (--json) and the
//! episodes (--episodes).

use crate::outln;
use std::path::PathBuf;

use anyhow::{Context, Result};
use serde::Serialize;

use lcs::io::write_atomic;
use learn::buffer::Episode;
use learn::config::MpcSettings;
use learn::eval::EvalResult;
use learn::pddm::PddmSettings;
use learn::policy::Bounds;

use super::provenance::{shown, Provenance};
use super::EvalArgs;

/// The evaluation's JSON: the result and everything it depends on.
#[derive(Serialize)]
pub(super) struct EvalRecord<'a> {
    #[serde(flatten)]
    pub(super) result: &'a EvalResult,
    /// The model file evaluated.
    pub(super) model: String,
    /// FNV-1a of the model file's bytes (which model this is; `lcsrl experiment` keeps an
    /// evaluation only while its cell's model has this digest).
    pub(super) model_digest: String,
    /// The run folder the model lies in, if any.
    pub(super) run: Option<String>,
    /// The configuration whose settings were used, if any.
    pub(super) config: Option<String>,
    /// The task's name, and the `--task` value or config entry it was loaded from.
    pub(super) task: String,
    pub(super) task_source: String,
    /// Where the task came from: "run" (the run's config.toml), "--task".
    pub(super) task_from: &'static str,
    /// The task the run was trained on (its config.toml), if known.
    pub(super) trained_on: Option<String>,
    /// The evaluation's task is on purpose not the run's (--other-task).
    pub(super) other_task: bool,
    pub(super) goals_seed: u64,
    /// "lcs-mpc" or "mppi".
    pub(super) planner: &'static str,
    pub(super) bounds: Option<&'a Bounds>,
    pub(super) bounds_from: String,
    pub(super) mpc: Option<&'a MpcSettings>,
    pub(super) pddm: Option<&'a PddmSettings>,
    /// The planner's (LCS-MPC or MPPI) and the environment's CPU per closed-loop step, ms
    /// (per-thread CPU time, measured in the loop).
    pub(super) plan_cpu_ms: Option<f64>,
    pub(super) env_cpu_ms: Option<f64>,
    pub(super) wall_s: f64,
}

/// " (from FILE)" or nothing.
pub(super) fn from(p: &Option<PathBuf>) -> String {
    p.as_ref()
        .map(|p| format!(" (from {})", p.display()))
        .unwrap_or_default()
}

/// The record's common part.
pub(super) fn record<'a>(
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
pub(super) fn print_cpu(cpu: &learn::collect::StepCpu) {
    if let (Some(p), Some(e)) = (cpu.plan_ms(), cpu.env_ms()) {
        outln!(
            "CPU per step  planner {p:.3} ms, environment {e:.3} ms (planner/environment {:.2}; per-thread CPU over {} steps)",
            p / e,
            cpu.steps
        );
    }
}

pub(super) fn print_result(args: &EvalArgs, prov: &Provenance, r: &EvalResult) {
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

pub(super) fn write_outputs(args: &EvalArgs, record: &EvalRecord, eps: &[Episode]) -> Result<()> {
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

/// The MPC's settings and the planner's cost, where it is not the task's.
pub(super) fn print_mpc(settings: &MpcSettings, prov: &Provenance) {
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
}
