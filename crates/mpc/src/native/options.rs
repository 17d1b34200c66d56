//! The options of [`NativeSolver`](super::NativeSolver), how a warm start re-enters the barrier
//! path, and the barrier parameter's schedules (IPOPT's monotone rule and a faster one).

use crate::MpcError;

/// Options of [`NativeSolver`]: also the training configuration's `[mpc.native]` section
/// (each option's doc, default and range declared here once, `#[derive(Options)]`).
///
/// [`NativeSolver`]: super::NativeSolver
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, options::Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "mpc.native")]
pub struct NativeOptions {
    /// The convergence test: every KKT residual of the exact NLP (λ∘s = ε) below this.
    #[option(default = 1e-9, range = "[1e-14, 1e-6]")]
    pub tol: f64,
    /// A solve that stalls with every residual below this is reported as acceptable
    /// (`SolveStatus::Acceptable`); at least `tol`.
    #[option(default = 1e-6, range = "(0.0, 1.0]")]
    pub acceptable_tol: f64,
    /// Newton steps at most per solve.
    #[option(default = 100, range = "[1, 100_000]")]
    pub max_iter: usize,
    /// The barrier parameter of a cold start.
    #[option(default = 0.1, range = "(0.0, 1e3]")]
    pub mu_init: f64,
    /// The barrier parameter of a warm start from the previous plan: with `warm_entry =
    /// "recentre"` the τ at which λ∘s is re-centred, with `"path"` the μ at which the barrier
    /// path is re-entered (IPOPT restarts at 0.1).
    #[option(default = 1e-3, range = "(0.0, 1e3]")]
    pub mu_init_warm: f64,
    /// How a warm start re-enters: `"recentre"` (contact variables re-centred at
    /// `mu_init_warm`, bound duals centred, the barrier lowered fast; 7–11 Newton steps) or
    /// `"path"` (the monotone barrier path from `mu_init_warm`; with 0.1 about 20 steps). See
    /// [`WarmEntry`].
    #[option(default = WarmEntry::Recentre)]
    pub warm_entry: WarmEntry,
    /// A second-order (Mehrotra-type) correction of each Newton step: the bilinear terms
    /// Δλ∘Δs of λ∘s = τ and Δz·Δu of the bound complementarity, predicted by the step, are
    /// added to its right-hand side and the system solved again with the same factorisation;
    /// the corrected step is kept when the fraction to the boundary lets it go at least as far
    /// (measured by `lcsrl bench mpc --corrector`).
    #[option(default = false)]
    pub corrector: bool,
    /// Warm starts first try the input bounds by a primal-dual active set (the previous plan's
    /// active set, updated after each Newton step) instead of the barrier, up to
    /// `ACTIVE_SET_STEPS` Newton steps with the set settled by step `ACTIVE_SET_SETTLE`; the
    /// interior point from the same warm start if that does not converge (measured by `lcsrl
    /// bench mpc --active-set`).
    #[option(default = false)]
    pub active_set: bool,
    /// With `active_set`: after the active set fails on n warm starts in a row, the next
    /// 2^n − 1 (at most 2^`ACTIVE_SET_MAX_BACKOFF` − 1) go to the interior point directly,
    /// counted along the closed loop in the solutions (`ActiveSetRecord`; off by default, so
    /// that runs made with the active set before it existed evaluate as they were trained).
    #[option(default = false)]
    pub active_set_backoff: bool,
}

/// The Newton steps a warm start's active-set iteration may take before the interior point
/// takes over, and the step by which its active set must have stopped changing.
pub const ACTIVE_SET_STEPS: usize = 12;
pub const ACTIVE_SET_SETTLE: usize = 8;
/// With `NativeOptions::active_set_backoff`, the most warm starts skipped after failures in a
/// row are 2^this − 1.
pub const ACTIVE_SET_MAX_BACKOFF: u32 = 4;

/// How a warm start (the previous plan, shifted) re-enters the interior-point path.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WarmEntry {
    /// IPOPT's: re-enter at μ = `mu_init_warm` and follow the monotone barrier path down
    /// (μ ← min(κ_μ μ, μ^θ) once the barrier problem is solved to κ_ε μ; κ_ε = 10, κ_μ = 0.2,
    /// θ = 1.5). From μ = 0.1 that is about 20 Newton steps on learned models.
    Path,
    /// Re-centre the contact variables on λ∘s = `mu_init_warm` (the previous contact mode
    /// relaxed, not kept), move each bounded input μ/z inside its bound (z its previous dual:
    /// z·slack ≈ μ instead of a slack of ~0 and a dual of μ/slack), then lower the barrier as
    /// fast as the iterate allows (κ_ε = 1e4, κ_μ = 0.1, θ = 2). On learned models (`lcsrl
    /// bench mpc`) 7–11 Newton steps from `mu_init_warm` = 1e-3, and closed-loop success at
    /// least that of `Path` from 0.1.
    #[default]
    Recentre,
}

/// IPOPT's monotone barrier rule: (κ_ε, κ_μ, θ_μ).
#[derive(Clone, Copy)]
pub(super) struct Schedule {
    pub(super) kappa_eps: f64,
    pub(super) kappa_mu: f64,
    pub(super) theta_mu: f64,
}

pub(super) const MONOTONE: Schedule = Schedule {
    kappa_eps: 10.0,
    kappa_mu: 0.2,
    theta_mu: 1.5,
};
pub(super) const FAST: Schedule = Schedule {
    kappa_eps: 1e4,
    kappa_mu: 0.1,
    theta_mu: 2.0,
};

impl NativeOptions {
    /// Every option in its range and `acceptable_tol` at least `tol` (checked before each
    /// solve).
    pub fn validate(&self) -> Result<(), MpcError> {
        self.check_ranges()
            .map_err(|e| MpcError::Settings(e.to_string()))?;
        if self.acceptable_tol < self.tol {
            return Err(MpcError::Settings(format!(
                "mpc.native.acceptable_tol = {} is below mpc.native.tol = {}",
                self.acceptable_tol, self.tol
            )));
        }
        Ok(())
    }
}
