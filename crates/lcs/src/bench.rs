//! The core of `lcsrl bench lcs`: throughput of the violation loss plus its gradient.

use std::time::Instant;

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::violation::{violation_loss_and_grad, VioConfig};
use crate::{Dataset, LcsDims, LcsError, LcsParams};

/// What to measure.
#[derive(Clone, Debug)]
pub struct ThroughputConfig {
    pub dims: LcsDims,
    /// Transitions per loss + gradient evaluation.
    pub batch: usize,
    /// rayon threads (1 = one core).
    pub threads: usize,
    /// Timed repetitions (after `warmup` untimed ones).
    pub reps: usize,
    pub warmup: usize,
    pub seed: u64,
}

impl Default for ThroughputConfig {
    fn default() -> Self {
        Self {
            dims: LcsDims {
                nx: 9,
                nu: 6,
                nl: 5,
            },
            batch: 3600,
            threads: 1,
            reps: 30,
            warmup: 3,
            seed: 0,
        }
    }
}

/// One measured case.
#[derive(Clone, Debug, Serialize)]
pub struct ThroughputRow {
    /// Which model the loss is evaluated at.
    pub model: String,
    pub transitions_per_s: f64,
    pub us_per_transition: f64,
    /// Median and fastest wall time of one batch evaluation, ms.
    pub batch_ms_median: f64,
    pub batch_ms_min: f64,
    /// Mean violation loss of the batch (a sanity value).
    pub loss: f64,
}

/// The measurement: `transitions_per_s` is the first row's (a model far from the data's
/// system, whose inner QPs have mixed active sets).
#[derive(Clone, Debug, Serialize)]
pub struct ThroughputReport {
    pub nx: usize,
    pub nu: usize,
    pub nl: usize,
    pub batch: usize,
    pub threads: usize,
    pub reps: usize,
    pub transitions_per_s: f64,
    pub rows: Vec<ThroughputRow>,
    /// Median wall time of one training epoch over the batch (minibatches of 100, Adam, the
    /// first row's model), ms.
    pub epoch_ms: f64,
}

/// Times `violation_loss_and_grad` on `cfg.batch` transitions of a random LCS (nλ = dims.nl)
/// at two models: another random LCS (entries ±0.3) and the baseline's initialisation (±0.001).
pub fn violation_throughput(cfg: &ThroughputConfig) -> Result<ThroughputReport, LcsError> {
    let dims = cfg.dims;
    if cfg.batch == 0 || cfg.reps == 0 || cfg.threads == 0 {
        return Err(LcsError::Config(
            "batch, reps and threads must be positive".into(),
        ));
    }
    let truth = LcsParams::random(dims, 0.1, false, 0.5, cfg.seed).to_lcs();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed + 1);
    let mut data = Dataset::empty(dims.nx, dims.nu);
    for _ in 0..cfg.batch {
        let x = DVector::from_fn(dims.nx, |_, _| rng.random_range(-1.0..1.0));
        let u = DVector::from_fn(dims.nu, |_, _| rng.random_range(-1.0..1.0));
        let (xn, _) = truth.predict(&x, &u)?;
        data.push(x.as_slice(), u.as_slice(), xn.as_slice())?;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| LcsError::Config(format!("rayon pool: {e}")))?;
    let vio = VioConfig::default();
    let models = [
        ("random LCS (±0.3)", models_first(dims, cfg.seed)),
        (
            "initial (±0.001)",
            LcsParams::random(dims, 0.1, false, 0.001, cfg.seed + 3),
        ),
    ];
    let mut rows = vec![];
    for (name, params) in models {
        let (times, loss) = pool.install(|| -> Result<(Vec<f64>, f64), LcsError> {
            let mut loss = 0.0;
            for _ in 0..cfg.warmup {
                loss = violation_loss_and_grad(&params, &data, &vio)?.0;
            }
            let mut times = Vec::with_capacity(cfg.reps);
            for _ in 0..cfg.reps {
                let t0 = Instant::now();
                let (l, g) = violation_loss_and_grad(&params, &data, &vio)?;
                times.push(t0.elapsed().as_secs_f64());
                loss = l;
                std::hint::black_box(g);
            }
            Ok((times, loss))
        })?;
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        let median = median_of_sorted(&sorted);
        rows.push(ThroughputRow {
            model: name.into(),
            transitions_per_s: cfg.batch as f64 / median,
            us_per_transition: median / cfg.batch as f64 * 1e6,
            batch_ms_median: median * 1e3,
            batch_ms_min: sorted[0] * 1e3,
            loss,
        });
    }
    let start = models_first(dims, cfg.seed);
    let epoch_ms = pool.install(|| -> Result<f64, LcsError> {
        let mut times = vec![];
        for rep in 0..cfg.warmup + cfg.reps.min(10) {
            let mut p = start.clone();
            let t0 = Instant::now();
            crate::train(&mut p, &data, 1, &vio, rep as u64)?;
            if rep >= cfg.warmup {
                times.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        times.sort_by(f64::total_cmp);
        Ok(median_of_sorted(&times))
    })?;
    Ok(ThroughputReport {
        epoch_ms,
        nx: dims.nx,
        nu: dims.nu,
        nl: dims.nl,
        batch: cfg.batch,
        threads: cfg.threads,
        reps: cfg.reps,
        transitions_per_s: rows[0].transitions_per_s,
        rows,
    })
}

fn models_first(dims: LcsDims, seed: u64) -> LcsParams {
    LcsParams::random(dims, 0.1, false, 0.3, seed + 2)
}

/// The median of a sorted, non-empty sample (the mean of the two middles for an even count).
fn median_of_sorted(v: &[f64]) -> f64 {
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn throughput_report_is_consistent() {
        let cfg = ThroughputConfig {
            batch: 200,
            reps: 2,
            warmup: 1,
            ..Default::default()
        };
        let r = violation_throughput(&cfg).unwrap();
        assert_eq!(r.rows.len(), 2);
        assert!(r.transitions_per_s > 0.0 && r.transitions_per_s.is_finite());
        assert!(r.rows.iter().all(|w| w.loss > 0.0));
        let bad = ThroughputConfig {
            batch: 0,
            ..Default::default()
        };
        assert!(violation_throughput(&bad).is_err());
    }
}
