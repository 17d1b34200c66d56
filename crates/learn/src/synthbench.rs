//! The synthetic row of `lcsrl bench mpc`: solve times along a closed-loop sequence of states.
//!
//! A TriFinger-like LCS ([`mpc::instances::pusher_params`] with the task's cost, [`crate::fixtures::trifinger_problem`]) is both the MPC's model
//! and the plant (each step applies u₀* and the LCS, its LCP solved to λ∘s = 1e-12).
//! `episodes` × `steps` states, random goals (docs/reference.md §6 ranges); within an episode every solve
//! is warm-started from the previous solution shifted, the first one is cold. The native
//! solver drives the loop; IPOPT solves the same problems (warm-started from its own previous
//! solution). With `cold`, every problem is also solved from scratch by each solver
//! ("native_cold", "ipopt_cold"). Timing is single-threaded wall time.

use std::collections::BTreeMap;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use mpc::native::central_lcp;
use mpc::sens::Sensitivity;
use mpc::{MpcError, MpcSolution, MpcSolver, NativeSolver};

use mpc::instances::{pusher_initial_state, pusher_params};

use crate::fixtures::trifinger_problem;
use crate::stats::percentile;

/// Benchmark settings.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchConfig {
    pub horizon: usize,
    pub episodes: usize,
    pub steps: usize,
    pub seed: u64,
    /// Relative noise on the TriFinger-like LCS ("learned-like").
    pub noise: f64,
    /// Also time IPOPT (needs the `ipopt` feature).
    pub ipopt: bool,
    /// Also time cold starts of every problem ("native_cold", "ipopt_cold").
    pub cold: bool,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            horizon: 5,
            episodes: 10,
            steps: 20,
            seed: 0,
            noise: 0.02,
            // Where the build has it (the standalone Python wheel has not).
            ipopt: cfg!(feature = "ipopt"),
            cold: true,
        }
    }
}

/// Timing of one solver.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SolverStats {
    pub median_ms: f64,
    pub p90_ms: f64,
    pub iterations_median: f64,
    pub solves: usize,
    pub failures: usize,
}

/// The benchmark's result (serialised as the JSON report).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub solvers: BTreeMap<String, SolverStats>,
    pub vjp_median_ms: f64,
    pub vjp_p90_ms: f64,
    /// Median time of the full Jacobian du₀*/d(A..c) (nu adjoint solves).
    pub jacobian_median_ms: f64,
    /// max over states of ‖u₀(native) − u₀(ipopt)‖∞ (NaN without IPOPT).
    pub max_u0_diff: f64,
    /// Share of the states where the two agree within 1e-6.
    pub agree_fraction: f64,
    pub config: BenchConfig,
}

fn stats(times: &[f64], iters: &[f64], failures: usize) -> SolverStats {
    SolverStats {
        median_ms: percentile(times, 50.0),
        p90_ms: percentile(times, 90.0),
        iterations_median: percentile(iters, 50.0),
        solves: times.len(),
        failures,
    }
}

fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let out = f();
    (out, t.elapsed().as_secs_f64() * 1e3)
}

/// Runs the benchmark.
/// One solver row of the benchmark: times and iterations of the converged solves, failures.
#[derive(Default)]
struct Row {
    ms: Vec<f64>,
    iterations: Vec<f64>,
    failures: usize,
}

impl Row {
    /// Records one timed solve; the solution when it converged.
    fn record(&mut self, (res, ms): (Result<MpcSolution, MpcError>, f64)) -> Option<MpcSolution> {
        match res {
            Ok(s) => {
                self.ms.push(ms);
                self.iterations.push(s.iterations as f64);
                Some(s)
            }
            Err(_) => {
                self.failures += 1;
                None
            }
        }
    }

    fn stats(&self) -> SolverStats {
        stats(&self.ms, &self.iterations, self.failures)
    }
}

/// IPOPT (with default options) when `wanted`, a stand-in that is never called otherwise;
/// an error in a build without IPOPT.
fn ipopt_solver(wanted: bool) -> Result<Box<dyn mpc::MpcSolver>, MpcError> {
    #[cfg(feature = "ipopt")]
    if wanted {
        return Ok(Box::new(mpc::ipopt::IpoptSolver::default()));
    }
    #[cfg(not(feature = "ipopt"))]
    if wanted {
        return Err(MpcError::Settings(crate::policy::NO_IPOPT.into()));
    }
    Ok(Box::new(NativeSolver::default()))
}

pub fn run(cfg: &BenchConfig) -> Result<Report, MpcError> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let params = pusher_params(cfg.noise, cfg.seed);
    let mut native = NativeSolver::default();
    let mut ipopt = ipopt_solver(cfg.ipopt)?;
    let (mut nat, mut ip, mut nat_cold, mut ip_cold) = (
        Row::default(),
        Row::default(),
        Row::default(),
        Row::default(),
    );
    let (mut t_vjp, mut t_jac) = (vec![], vec![]);
    let mut max_diff: f64 = if cfg.ipopt { 0.0 } else { f64::NAN };
    let mut agree = 0usize;
    for _ in 0..cfg.episodes {
        let goal = [
            rng.random_range(-0.06..=0.06),
            rng.random_range(-0.06..=0.06),
        ];
        let yaw = rng.random_range(-0.5..=0.5);
        let mut x = pusher_initial_state(&mut rng);
        let mut warm_nat: Option<MpcSolution> = None;
        let mut warm_ip: Option<MpcSolution> = None;
        for _ in 0..cfg.steps {
            let p = trifinger_problem(&params, x.clone(), goal, yaw, cfg.horizon);
            let warm = warm_nat.as_ref().map(|w| w.shifted());
            let sol = match nat.record(timed(|| native.solve(&p, warm.as_ref()))) {
                Some(s) => s,
                // fall back to a cold start, then to the last plan, as a caller would
                None => match (native.solve(&p, None), warm_nat.take()) {
                    (Ok(s), _) => s,
                    (Err(_), Some(last)) => last.shifted(),
                    (Err(e), None) => return Err(e),
                },
            };
            let w = nalgebra::DVector::from_element(p.nu(), 1.0);
            let (g, ms) = timed(|| Sensitivity::new(&p, &sol).and_then(|s| s.vjp(&w)));
            if g.is_ok() {
                t_vjp.push(ms);
            }
            let (jac, ms) = timed(|| Sensitivity::new(&p, &sol).and_then(|s| s.jacobian()));
            if jac.is_ok() {
                t_jac.push(ms);
            }
            if cfg.ipopt {
                let warm = warm_ip.as_ref().map(|w| w.shifted());
                match ip.record(timed(|| ipopt.solve(&p, warm.as_ref()))) {
                    Some(s) => {
                        let d = (&s.u[0] - &sol.u[0]).amax();
                        max_diff = max_diff.max(d);
                        if d <= 1e-6 {
                            agree += 1;
                        }
                        warm_ip = Some(s);
                    }
                    None => warm_ip = None,
                }
            }
            if cfg.cold {
                nat_cold.record(timed(|| native.solve(&p, None)));
            }
            if cfg.cold && cfg.ipopt {
                ip_cold.record(timed(|| ipopt.solve(&p, None)));
            }
            // The plant: the same LCS, its LCP solved by a path-following interior point to
            // λ∘s = 1e-12.
            let l = &p.lcs;
            let q = l.lcp_offset(&x, &sol.u[0]);
            let (lam, _) = central_lcp(&l.f, &q, 1e-12);
            x = l.step_with(&x, &sol.u[0], &lam);
            warm_nat = Some(sol);
        }
        let _ = &mut warm_ip;
    }
    let mut solvers = BTreeMap::new();
    solvers.insert("native".to_string(), nat.stats());
    if cfg.ipopt {
        solvers.insert("ipopt".to_string(), ip.stats());
    }
    if cfg.cold {
        solvers.insert("native_cold".to_string(), nat_cold.stats());
        if cfg.ipopt {
            solvers.insert("ipopt_cold".to_string(), ip_cold.stats());
        }
    }
    let n_states = cfg.episodes * cfg.steps;
    Ok(Report {
        solvers,
        vjp_median_ms: percentile(&t_vjp, 50.0),
        vjp_p90_ms: percentile(&t_vjp, 90.0),
        jacobian_median_ms: percentile(&t_jac, 50.0),
        max_u0_diff: max_diff,
        agree_fraction: if cfg.ipopt {
            agree as f64 / n_states as f64
        } else {
            f64::NAN
        },
        config: cfg.clone(),
    })
}
