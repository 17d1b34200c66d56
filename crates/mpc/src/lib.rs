//! LCS-MPC (paper eq. 3, docs/reference.md §3): the direct transcription of model-predictive control with a
//! learned linear complementarity system, two solvers for it, and exact sensitivities of the
//! first action with respect to the LCS parameters (docs/reference.md §4).
//!
//! The NLP, per stage k = 0..H−1, over z_k = (u_k, λ_k, s_k, x_{k+1}) with x_0 given:
//!
//! ```text
//! min  Σ_k (x_k − x_ref)ᵀQ(x_k − x_ref) + u_kᵀ R u_k  +  (x_H − x_ref)ᵀ Q_f (x_H − x_ref)
//! s.t. x_{k+1} = A x_k + B u_k + C λ_k + d            (multiplier ν_k)
//!      s_k     = D x_k + E u_k + F λ_k + c            (multiplier η_k)
//!      λ_k ∘ s_k = ε·1,  λ_k, s_k >= 0                (multiplier ζ_k)
//!      u_lo <= u_k <= u_hi                            (multipliers z_lo, z_hi >= 0)
//! ```
//!
//! with the Lagrangian
//! L = f + Σ νᵀ(A x + B u + C λ + d − x') + Σ ηᵀ(D x + E u + F λ + c − s) + Σ ζᵀ(λ∘s − ε)
//!       − Σ z_loᵀ(u − u_lo) − Σ z_hiᵀ(u_hi − u).
//!
//! Solvers implement [`MpcSolver`]: [`native::NativeSolver`] (a primal-dual interior point
//! whose Newton systems are solved stage by stage by a Riccati recursion) and, with the
//! `ipopt` feature (default), [`ipopt::IpoptSolver`] (the reference). [`sens`] gives
//! wᵀ du₀*/dΘ and du₀*/dΘ by the implicit-function theorem. [`Planner`] runs a solver
//! step after step (warm starts, counted fallback to the previous plan) and [`Fallback`]
//! chains two solvers (native, then IPOPT).
//!
//! The `ipopt` feature is on by default: scripts/setup.sh installs Debian's
//! coinor-libipopt-dev, and pkgconfig/ipopt.pc makes `ipopt-sys` link its shared library.
//! `--no-default-features` builds everything else without it.

// Every `unsafe` block (the IPOPT wrapper's) says why it is sound; CI denies warnings.
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod dense;
pub mod instances;
#[cfg(feature = "ipopt")]
pub mod ipopt;
pub mod kkt;
pub mod native;
pub mod planner;
pub mod problem;
pub mod sens;

pub use native::{NativeOptions, NativeSolver, WarmEntry, ACTIVE_SET_MAX_BACKOFF};
pub use planner::{Fallback, Plan, PlanSource, Planner};
pub use problem::{
    ActiveSetRecord, KktResiduals, MpcProblem, MpcSolution, QuadCost, SolveStatus, DEFAULT_EPS,
};
pub use sens::{
    jacobian, jacobian_theta, vjp, vjp_theta, vjp_theta_barrier, vjp_theta_bounds, vjp_theta_x0,
};

/// A solver of the LCS-MPC problem.
pub trait MpcSolver: Send {
    /// A short name ("native", "ipopt").
    fn name(&self) -> &'static str;
    /// Solves `p`, optionally warm-started from `warm` (typically the previous solution's
    /// [`MpcSolution::shifted`]). A solve that does not converge is an error.
    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&MpcSolution>,
    ) -> Result<MpcSolution, MpcError>;
}

impl<S: MpcSolver + ?Sized> MpcSolver for Box<S> {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&MpcSolution>,
    ) -> Result<MpcSolution, MpcError> {
        (**self).solve(p, warm)
    }
}

/// Errors of this crate; each names the problem.
#[derive(Debug, thiserror::Error)]
pub enum MpcError {
    #[error("invalid LCS: {0}")]
    Lcs(#[from] lcs::LcsError),
    #[error("invalid MPC problem: {0}")]
    Problem(String),
    #[error("warm start does not fit the problem: {0}")]
    WarmStart(String),
    #[error("{solver} did not converge after {iterations} iterations: {reason} (primal residual {primal:.2e}, dual residual {dual:.2e})")]
    NotConverged {
        solver: &'static str,
        iterations: usize,
        reason: String,
        primal: f64,
        dual: f64,
    },
    #[error("sensitivity undefined: {0}")]
    Sensitivity(String),
    #[error("invalid solver settings: {0}")]
    Settings(String),
}
