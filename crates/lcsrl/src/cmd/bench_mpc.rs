//! `lcsrl bench mpc`: LCS-MPC solve time per solver (median, p90, iterations) and the VJP
//! time, along a closed-loop sequence of states with warm starts (H = 5, nx = 9, nu = 6,
//! nλ = 5, a TriFinger-like LCS).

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
    let cfg = mpc::bench::BenchConfig {
        horizon: a.horizon,
        episodes: a.episodes,
        steps: a.steps,
        seed: a.seed,
        noise: a.noise,
        ipopt: !a.no_ipopt && mpc::bench::BenchConfig::default().ipopt,
        cold: !a.no_cold,
    };
    let r = mpc::bench::run(&cfg).context("MPC benchmark")?;
    println!(
        "LCS-MPC: H = {}, nx = 9, nu = 6, nλ = 5, {} closed-loop states ({} episodes x {} steps), one thread",
        cfg.horizon,
        cfg.episodes * cfg.steps,
        cfg.episodes,
        cfg.steps
    );
    println!(
        "{:<12} {:>10} {:>10} {:>12} {:>8} {:>9}",
        "solver", "median ms", "p90 ms", "iterations", "solves", "failures"
    );
    for (name, s) in &r.solvers {
        println!(
            "{:<12} {:>10.3} {:>10.3} {:>12.1} {:>8} {:>9}",
            name, s.median_ms, s.p90_ms, s.iterations_median, s.solves, s.failures
        );
    }
    println!(
        "VJP wᵀdu₀/d(A..c): median {:.3} ms (p90 {:.3}); full Jacobian: median {:.3} ms",
        r.vjp_median_ms, r.vjp_p90_ms, r.jacobian_median_ms
    );
    if cfg.ipopt {
        println!(
            "native vs IPOPT: max |Δu₀| {:.2e}, agree within 1e-6 on {:.1}% of the states",
            r.max_u0_diff,
            100.0 * r.agree_fraction
        );
    }
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(&r)?;
        lcs::io::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
