//! `lcsrl bench lcs`: transitions per second of the violation loss (eq. 2) plus its gradient,
//! on one core by default (nx = 9, nu = 6, nλ = 5, batch 3600).

use crate::outln;
use std::path::PathBuf;

use clap::Args;

#[derive(Args, Debug)]
pub struct LcsArgs {
    /// Transitions per loss + gradient evaluation.
    #[arg(long, default_value_t = 3600, value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub batch: usize,
    /// Size of the complementarity variable λ.
    #[arg(long, default_value_t = 5, value_parser = crate::opts::count(1, 100))]
    pub nl: usize,
    /// rayon threads (1 = one core).
    #[arg(long, default_value_t = 1, value_parser = crate::opts::count(1, 1024))]
    pub threads: usize,
    /// Timed repetitions.
    #[arg(long, default_value_t = 30, value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub reps: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

pub fn run(a: LcsArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.nl > 0, "--nl must be positive");
    if let Some(p) = &a.json {
        crate::files::check_writable_file(p, "--json")?;
    }
    let cfg = lcs::bench::ThroughputConfig {
        dims: lcs::LcsDims {
            nx: 9,
            nu: 6,
            nl: a.nl,
        },
        batch: a.batch,
        threads: a.threads,
        reps: a.reps,
        warmup: 3,
        seed: a.seed,
    };
    let r = lcs::bench::violation_throughput(&cfg)?;
    outln!(
        "violation loss + gradient: nx = {}, nu = {}, nλ = {}, batch {}, {} thread(s), {} reps",
        r.nx,
        r.nu,
        r.nl,
        r.batch,
        r.threads,
        r.reps
    );
    outln!(
        "{:<20} {:>16} {:>12} {:>12} {:>12}",
        "model",
        "transitions/s",
        "µs/trans.",
        "median ms",
        "min ms"
    );
    for w in &r.rows {
        outln!(
            "{:<20} {:>16.0} {:>12.3} {:>12.3} {:>12.3}",
            w.model,
            w.transitions_per_s,
            w.us_per_transition,
            w.batch_ms_median,
            w.batch_ms_min
        );
    }
    outln!(
        "one training epoch over the {} transitions (minibatches of 100, Adam): {:.2} ms",
        r.batch,
        r.epoch_ms
    );
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(&r)?;
        lcs::io::write_atomic(path, text.as_bytes())
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
        outln!("wrote {}", path.display());
    }
    Ok(())
}
