//! `lcsrl bench mpc`: LCS-MPC solve time per solver (median, p90, iterations, failures), the
//! objective reached, closed-loop success, and the VJP time — on learned models along their
//! own closed-loop states (`learn::mpcbench`; by default the models of `fixtures/bench/`,
//! real runs' `model.json`), and on a synthetic TriFinger-like LCS (`learn::synthbench`).

use crate::{errln, outln};
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

#[derive(Args, Debug)]
pub struct MpcArgs {
    /// MPC horizon H.
    #[arg(long, default_value_t = 5, value_parser = crate::opts::count(1, 200))]
    pub horizon: usize,
    /// Episodes (each starts cold from a new state and goal).
    #[arg(long, default_value_t = 10, value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub episodes: usize,
    /// Control steps per episode (warm-started solves).
    #[arg(long, default_value_t = 20, value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub steps: usize,
    /// Relative noise on the TriFinger-like LCS ("learned-like" imperfection).
    #[arg(long, default_value_t = 0.02, value_parser = crate::opts::noise)]
    pub noise: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Skip the IPOPT reference.
    #[arg(long)]
    pub no_ipopt: bool,
    /// Skip the cold-start timings (every problem solved from scratch).
    #[arg(long)]
    pub no_cold: bool,
    /// Write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// A learned model to benchmark on (repeatable; its bounds: the run folder's policy.json,
    /// else the task's ±action_bound) [default: the three models of crates/lcsrl/fixtures/bench].
    #[arg(long, value_name = "FILE")]
    pub model: Vec<PathBuf>,
    /// The task of the --model files (NAME or FILE).
    #[arg(long, default_value = "cube", value_name = "NAME|FILE")]
    pub task: String,
    /// Episodes per learned model whose closed-loop states are re-solved by every solver.
    #[arg(long, default_value_t = 10, value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub loop_episodes: usize,
    /// Goals of the closed-loop success test per learned model and solver (0: skip).
    #[arg(long, default_value_t = 100, value_parser = crate::opts::count(0, crate::opts::MAX_COUNT))]
    pub success_goals: usize,
    /// Timing replays per learned-model row, interleaved across the rows.
    #[arg(long, default_value_t = 3, value_parser = crate::opts::count(1, 100))]
    pub repeat: usize,
    /// Also a native row re-centred at this τ on warm starts (repeatable).
    #[arg(long, value_name = "MU")]
    pub mu_warm: Vec<f64>,
    /// Also a native row converged to this KKT tolerance instead of 1e-9 (repeatable;
    /// `mpc.native.tol`).
    #[arg(long, value_name = "TOL")]
    pub tol: Vec<f64>,
    /// Also a native row with the second-order correction of each Newton step
    /// (`mpc.native.corrector`).
    #[arg(long)]
    pub corrector: bool,
    /// Also native rows whose warm starts try the bounds by a primal-dual active set first,
    /// without and with its backoff after failures (`mpc.native.active_set`,
    /// `active_set_backoff`).
    #[arg(long)]
    pub active_set: bool,
    /// Skip the learned models (only the synthetic LCS).
    #[arg(long)]
    pub no_learned: bool,
    /// Skip the synthetic LCS.
    #[arg(long)]
    pub no_synthetic: bool,
}

/// The default learned models: (name, model.json, bounds).
const FIXTURES: [(&str, &str, &str); 3] = [
    (
        "cube-warmup-seed1",
        include_str!("../../fixtures/bench/cube-warmup-seed1.model.json"),
        include_str!("../../fixtures/bench/cube-warmup-seed1.bounds.json"),
    ),
    (
        "cube-lcsrl-seed1",
        include_str!("../../fixtures/bench/cube-lcsrl-seed1.model.json"),
        include_str!("../../fixtures/bench/cube-lcsrl-seed1.bounds.json"),
    ),
    (
        "cube-lcsrl-weak",
        include_str!("../../fixtures/bench/cube-lcsrl-weak.model.json"),
        include_str!("../../fixtures/bench/cube-lcsrl-weak.bounds.json"),
    ),
];

/// The learned models to run on, checked before any work.
fn learned_models(a: &MpcArgs) -> anyhow::Result<Vec<learn::mpcbench::LoopModel>> {
    use learn::mpcbench::LoopModel;
    if a.model.is_empty() {
        let task = trifinger::Task::builtin("cube")?;
        return FIXTURES
            .iter()
            .map(|(name, model, bounds)| {
                Ok(LoopModel {
                    name: name.to_string(),
                    params: lcs::LcsParams::from_json(model)
                        .with_context(|| format!("fixture {name}"))?,
                    bounds: super::eval::parse_bounds(bounds, &format!("fixture {name}"))?,
                    task: task.clone(),
                })
            })
            .collect();
    }
    let task = super::train::load_task(&a.task)?;
    a.model
        .iter()
        .map(|p| {
            anyhow::ensure!(p.is_file(), "--model {}: no such file", p.display());
            let params = lcs::LcsParams::load(p)?;
            let policy = p.parent().map(|d| d.join("policy.json"));
            let bounds = match policy.filter(|f| f.is_file()) {
                Some(f) => {
                    let text = std::fs::read_to_string(&f)
                        .with_context(|| format!("reading {}", f.display()))?;
                    super::eval::parse_bounds(&text, &format!("bounds file {}", f.display()))?
                }
                None => learn::policy::Bounds::symmetric(trifinger::NU, task.action_bound),
            };
            Ok(LoopModel {
                name: p.display().to_string(),
                params,
                bounds,
                task: task.clone(),
            })
        })
        .collect()
}

/// The solver rows: training's and evaluation's own settings first (they drive the recorded
/// episodes), the native solver as it was before issue 15 (the barrier path re-entered at
/// μ = 0.1), the extra settings asked for, then IPOPT (the objective's reference).
fn loop_solvers(a: &MpcArgs) -> anyhow::Result<(Vec<learn::mpcbench::LoopSolver>, usize)> {
    use learn::config::MpcSettings;
    use learn::mpcbench::LoopSolver;
    let base = MpcSettings::default();
    // A native row: the default options with `f` applied, checked as a configuration's are.
    let native = |label: String, f: &dyn Fn(&mut mpc::NativeOptions)| {
        let mut settings = base.clone();
        f(&mut settings.native);
        settings
            .native
            .validate()
            .map_err(|e| anyhow::anyhow!("{label}: {e}"))?;
        anyhow::Ok(LoopSolver { label, settings })
    };
    let mut out = vec![
        native("native default".into(), &|_| {})?,
        native("native path 0.1".into(), &|o| {
            o.mu_init_warm = 0.1;
            o.warm_entry = mpc::WarmEntry::Path;
        })?,
    ];
    for &mu in &a.mu_warm {
        out.push(native(format!("native τw={mu:e}"), &|o| {
            o.mu_init_warm = mu
        })?);
    }
    for &tol in &a.tol {
        out.push(native(format!("native tol={tol:e}"), &|o| o.tol = tol)?);
    }
    if a.active_set {
        out.push(native("native AS".into(), &|o| o.active_set = true)?);
        out.push(native("native AS+backoff".into(), &|o| {
            o.active_set = true;
            o.active_set_backoff = true;
        })?);
    }
    if a.corrector {
        out.push(native("native corrector".into(), &|o| o.corrector = true)?);
    }
    let mut reference = 0;
    if !a.no_ipopt && learn::synthbench::BenchConfig::default().ipopt {
        reference = out.len();
        out.push(LoopSolver {
            label: "ipopt".into(),
            settings: MpcSettings {
                solver: learn::config::Solver::Ipopt,
                ..base
            },
        });
    }
    Ok((out, reference))
}

#[derive(serde::Serialize)]
struct Output {
    learned: Option<learn::mpcbench::LoopReport>,
    synthetic: Option<learn::synthbench::Report>,
}

pub fn run(a: MpcArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.horizon > 0, "--horizon must be positive");
    if let Some(p) = &a.json {
        crate::files::check_writable_file(p, "--json")?;
    }
    anyhow::ensure!(
        a.episodes > 0 && a.steps > 0,
        "--episodes and --steps must be positive"
    );
    anyhow::ensure!(
        !(a.no_learned && a.no_synthetic),
        "--no-learned and --no-synthetic together leave nothing to measure"
    );
    let mut out = Output {
        learned: None,
        synthetic: None,
    };
    if !a.no_learned {
        let models = learned_models(&a)?;
        let (solvers, reference) = loop_solvers(&a)?;
        let cfg = learn::mpcbench::LoopBenchConfig {
            episodes: a.loop_episodes,
            success_goals: a.success_goals,
            seed: 100,
            solvers,
            reference,
            repeat: a.repeat,
        };
        let r = learn::mpcbench::run(&cfg, &models, |msg| errln!("  {msg}"))
            .context("MPC benchmark on learned models")?;
        print_learned(&r);
        out.learned = Some(r);
    }
    if !a.no_synthetic {
        let cfg = learn::synthbench::BenchConfig {
            horizon: a.horizon,
            episodes: a.episodes,
            steps: a.steps,
            seed: a.seed,
            noise: a.noise,
            ipopt: !a.no_ipopt && learn::synthbench::BenchConfig::default().ipopt,
            cold: !a.no_cold,
        };
        let r = learn::synthbench::run(&cfg).context("MPC benchmark")?;
        print_synthetic(&cfg, &r);
        out.synthetic = Some(r);
    }
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(&out)?;
        lcs::io::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        outln!("wrote {}", path.display());
    }
    Ok(())
}

fn print_learned(r: &learn::mpcbench::LoopReport) {
    outln!(
        "LCS-MPC on learned models, along their closed-loop states ({} episodes each, warm-started \
         as in the loop; success on {} goals, seed {}); times: one thread",
        r.config.episodes, r.config.success_goals, r.config.seed
    );
    outln!(
        "{:<18} {:<15} {:>9} {:>8} {:>6} {:>6} {:>6} {:>6} {:>9} {:>7} {:>7} {:>8}",
        "model",
        "solver",
        "median ms",
        "p90 ms",
        "iters",
        "it p90",
        "fails",
        "restrt",
        "Δf/f med",
        "worse",
        "better",
        "success"
    );
    for row in &r.rows {
        outln!(
            "{:<18} {:<15} {:>9.3} {:>8.3} {:>6.1} {:>6.1} {:>6} {:>6} {:>9.1e} {:>6.1}% {:>6.1}% {:>8}",
            row.model,
            row.solver,
            row.median_ms,
            row.p90_ms,
            row.iterations_median,
            row.iterations_p90,
            row.failures,
            row.restarted,
            row.objective_excess_median,
            100.0 * row.objective_worse_fraction,
            100.0 * row.objective_better_fraction,
            // No success test (--success-goals 0): a dash, not NaN.
            row.success_rate
                .map_or("—".to_string(), |r| format!("{:.1}%", 100.0 * r))
        );
    }
    for v in &r.vjp {
        outln!(
            "VJP wᵀdμ/dΘ on {:<18} median {:.3} ms (p90 {:.3}), {} products, {} failed",
            v.model,
            v.median_ms,
            v.p90_ms,
            v.count,
            v.failures
        );
    }
    outln!(
        "(Δf/f, worse, better: the objective reached against {}'s on the same state; fails: solves \
         that failed (the previous plan's next input acted); restrt: warm starts that failed where a \
         cold restart converged; iterations and counts of the first replay, times of all {})",
        r.config.solvers[r.config.reference].label, r.config.repeat
    );
}

fn print_synthetic(cfg: &learn::synthbench::BenchConfig, r: &learn::synthbench::Report) {
    outln!(
        "LCS-MPC on a synthetic TriFinger-like LCS: H = {}, nx = 9, nu = 6, nλ = 5, {} closed-loop states ({} episodes x {} steps), one thread",
        cfg.horizon,
        cfg.episodes * cfg.steps,
        cfg.episodes,
        cfg.steps
    );
    outln!(
        "{:<12} {:>10} {:>10} {:>12} {:>8} {:>9}",
        "solver",
        "median ms",
        "p90 ms",
        "iterations",
        "solves",
        "failures"
    );
    for (name, s) in &r.solvers {
        outln!(
            "{:<12} {:>10.3} {:>10.3} {:>12.1} {:>8} {:>9}",
            name,
            s.median_ms,
            s.p90_ms,
            s.iterations_median,
            s.solves,
            s.failures
        );
    }
    outln!(
        "VJP wᵀdu₀/d(A..c): median {:.3} ms (p90 {:.3}); full Jacobian: median {:.3} ms",
        r.vjp_median_ms,
        r.vjp_p90_ms,
        r.jacobian_median_ms
    );
    if cfg.ipopt {
        outln!(
            "native vs IPOPT: max |Δu₀| {:.2e}, agree within 1e-6 on {:.1}% of the states",
            r.max_u0_diff,
            100.0 * r.agree_fraction
        );
    }
}
