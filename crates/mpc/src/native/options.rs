//! The options of [`NativeSolver`](super::NativeSolver), how a warm start re-enters the barrier
//! path, and the barrier parameter's schedules (IPOPT's monotone rule and a faster one).

use crate::MpcError;

/// Options of [`NativeSolver`].
///
/// [`NativeSolver`]: super::NativeSolver
#[derive(Clone, Debug)]
pub struct NativeOptions {
    /// Converged when every KKT residual of the exact NLP is below this.
    pub tol: f64,
    /// Reported as [`SolveStatus::Acceptable`] if the solve stalls below this.
    ///
    /// [`SolveStatus::Acceptable`]: crate::SolveStatus::Acceptable
    pub acceptable_tol: f64,
    pub max_iter: usize,
    /// Initial barrier parameter for cold starts.
    pub mu_init: f64,
    /// Initial barrier parameter for warm starts (with [`WarmEntry::Recentre`]: the target
    /// τ at which λ∘s is re-centred).
    pub mu_init_warm: f64,
    /// How a warm start re-enters the barrier path.
    pub warm_entry: WarmEntry,
    /// A second-order (Mehrotra-type) correction of each Newton step: the bilinear terms
    /// Δλ∘Δs of λ∘s = τ and Δz·Δu of the bound complementarity, predicted by the step, are
    /// added to its right-hand side and the system solved again with the same factorisation;
    /// the corrected step is kept when the fraction to the boundary lets it go at least as far.
    pub corrector: bool,
    /// Warm starts first try the input bounds by a primal-dual active set (the previous
    /// plan's active set, updated after each Newton step) instead of the barrier, up to
    /// [`ACTIVE_SET_STEPS`] Newton steps with the set settled by step [`ACTIVE_SET_SETTLE`];
    /// the interior point from the same warm start if that does not converge
    /// (`native::active_set`).
    pub active_set: bool,
    /// With `active_set`: after the active set fails on n warm starts in a row, the next
    /// 2^n − 1 (at most 2^[`ACTIVE_SET_MAX_BACKOFF`] − 1) go to the interior point directly,
    /// counted along the closed loop in the solutions ([`ActiveSetRecord`]).
    ///
    /// [`ActiveSetRecord`]: crate::ActiveSetRecord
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

impl Default for NativeOptions {
    fn default() -> Self {
        Self {
            tol: 1e-9,
            acceptable_tol: 1e-6,
            max_iter: 100,
            mu_init: 0.1,
            mu_init_warm: 1e-7,
            warm_entry: WarmEntry::default(),
            corrector: false,
            active_set: false,
            active_set_backoff: false,
        }
    }
}

impl NativeOptions {
    /// Every option in its range (checked before each solve).
    pub fn validate(&self) -> Result<(), MpcError> {
        let pos = |name: &str, v: f64, hi: f64| {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(MpcError::Settings(format!(
                    "{name} = {v}: must be in (0, {hi}]"
                )))
            }
        };
        pos("tol", self.tol, 1.0)?;
        pos("acceptable_tol", self.acceptable_tol, 1.0)?;
        pos("mu_init", self.mu_init, 1e3)?;
        pos("mu_init_warm", self.mu_init_warm, 1e3)?;
        if self.acceptable_tol < self.tol {
            return Err(MpcError::Settings(format!(
                "acceptable_tol = {} is below tol = {}",
                self.acceptable_tol, self.tol
            )));
        }
        if self.max_iter == 0 || self.max_iter > 100_000 {
            return Err(MpcError::Settings(format!(
                "max_iter = {}: must be in [1, 100000]",
                self.max_iter
            )));
        }
        Ok(())
    }
}
