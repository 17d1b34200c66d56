//! A primal-dual interior-point solver written for the LCS-MPC's stage structure.
//!
//! Newton steps on the KKT conditions of the barrier problem
//! min f − μ Σ log(u − u_lo) − μ Σ log(u_hi − u) s.t. dynamics, s-definition, λ∘s = τ,
//! each solved stage by stage by the Riccati recursion of [`crate::kkt`] (O(H)), with
//! - a homotopy τ = max(ε, μ) on the relaxed complementarity (cold starts; warm starts re-enter at τ = max(ε, `mu_init_warm`)),
//!   μ decreased as in IPOPT's monotone strategy (μ ← min(κ μ, μ^1.5) once the barrier
//!   problem is solved to 10 μ);
//! - inertia correction: δ·I added to the u-block until every Riccati Q_uu is positive
//!   definite (W positive definite on the null space of J);
//! - fraction-to-the-boundary on λ, s, the input slacks and the bound duals;
//! - an Armijo backtracking line search on the ℓ1 merit f_μ + ρ‖c‖₁.
//!
//! Converged iterates satisfy the exact NLP's KKT conditions (λ∘s = ε) to `tol`.
//!
//! One file per part of the algorithm: [`NativeOptions`] and the barrier schedules
//! (`options`), the starting points (`start`), the run and its iterations (`ipm`), the barrier
//! parameter and error (`barrier`), the Newton step (`step`) and its second-order correction
//! (`corrector`), the line search (`line_search`), the buffers kept between runs
//! (`workspace`) and the warm starts' active-set iteration (`active_set`).

mod active_set;
mod barrier;
mod corrector;
mod ipm;
mod line_search;
mod options;
mod start;
mod step;
mod workspace;

pub use options::{
    NativeOptions, WarmEntry, ACTIVE_SET_MAX_BACKOFF, ACTIVE_SET_SETTLE, ACTIVE_SET_STEPS,
};
// (IPOPT's cold start and the Riccati solve's test start from the native one)
#[cfg(any(feature = "ipopt", test))]
pub(crate) use start::cold_start;
pub use start::{central_lcp, central_lcp_from};

use crate::problem::{MpcProblem, MpcSolution};
use crate::{MpcError, MpcSolver};
use ipm::run_ipm;
use workspace::WorkCache;

/// The structure-exploiting interior-point solver.
#[derive(Clone, Debug, Default)]
pub struct NativeSolver {
    pub opts: NativeOptions,
    /// The buffers of the last interior-point run, for the next one (see [`Workspace`]).
    ///
    /// [`Workspace`]: workspace::Workspace
    work: WorkCache,
}

impl NativeSolver {
    pub fn new(opts: NativeOptions) -> Self {
        Self {
            opts,
            work: WorkCache::default(),
        }
    }
}

impl NativeSolver {
    /// The solution of the barrier problem at a fixed μ_s > 0,
    /// min f − μ_s Σ log(slacks of u's bounds) s.t. the LCS-MPC's constraints with λ∘s = ε,
    /// by Newton steps from `from`, a converged solution of the same problem (its bounded
    /// inputs moved μ_s/z inside first). Strictly inside its bounds, this solution — and its
    /// first input — is a smooth function of Θ where the exact one is pinned at active bounds;
    /// [`crate::sens::Sensitivity::barrier`] differentiates it.
    pub fn solve_barrier(
        &mut self,
        p: &MpcProblem,
        from: &MpcSolution,
        mu_s: f64,
    ) -> Result<MpcSolution, MpcError> {
        self.opts.validate()?;
        p.validate()?;
        from.check_fits(p)?;
        if !(mu_s.is_finite() && mu_s > 0.0 && mu_s <= 1.0) {
            return Err(MpcError::Settings(format!(
                "barrier parameter μ_s = {mu_s}: must be in (0, 1]"
            )));
        }
        let o = NativeOptions {
            warm_entry: WarmEntry::Recentre,
            ..self.opts.clone()
        };
        run_ipm(p, Some(from), mu_s, &o, Some(mu_s), &mut self.work.0).map_err(|(_, e)| e)
    }
}

impl MpcSolver for NativeSolver {
    fn name(&self) -> &'static str {
        "native"
    }

    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&MpcSolution>,
    ) -> Result<MpcSolution, MpcError> {
        self.opts.validate()?;
        p.validate()?;
        if let Some(w) = warm {
            w.check_fits(p)?;
        }
        // A warm start first; if it fails, cold starts from a few initial barrier parameters
        // (interior points on nonconvex problems can jam; another path usually does not).
        let mut starts: Vec<(Option<&MpcSolution>, f64)> = Vec::new();
        if warm.is_some() {
            starts.push((warm, self.opts.mu_init_warm));
        }
        for mu in [self.opts.mu_init, 1e-3, 1.0, 1e-2, 0.3] {
            starts.push((None, mu));
        }
        let mut spent = 0;
        let mut last_err = None;
        for (start, (w, mu0)) in starts.into_iter().enumerate() {
            match run_ipm(p, w, mu0, &self.opts, None, &mut self.work.0) {
                Ok(mut sol) => {
                    sol.iterations += spent;
                    sol.restarts = start;
                    return Ok(sol);
                }
                Err((it, e)) => {
                    spent += it;
                    last_err = Some(e);
                }
            }
        }
        Err(match last_err.expect("at least one start") {
            MpcError::NotConverged {
                solver,
                reason,
                primal,
                dual,
                ..
            } => MpcError::NotConverged {
                solver,
                iterations: spent,
                reason: format!("{reason} (after all restarts)"),
                primal,
                dual,
            },
            e => e,
        })
    }
}
