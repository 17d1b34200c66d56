//! The NLP's KKT conditions and the stage-wise (Riccati) solution of its linearised KKT system.
//!
//! A Newton step, and the adjoint solve of the sensitivities, are both the equality QP
//!
//! ```text
//! min ½ ΔzᵀWΔz + gᵀΔz   s.t.   J Δz + r = 0        (multipliers y⁺: WΔz + g + Jᵀy⁺ = 0)
//! ```
//!
//! with W = ∇²L (2Q on x, 2R + Σ on u, ζ on the λ–s cross terms) and J the constraint
//! Jacobian. Per stage, the linearised s-definition and complementarity constraints give Δλ
//! and Δs as affine functions of (Δx_k, Δu_k):
//!
//! ```text
//! M Δλ = −diag(λ)(D Δx + E Δu) − (λ∘r_s + r_c),   M = diag(s) + diag(λ) F
//! Δs   = D Δx + E Δu + F Δλ + r_s
//! ```
//!
//! which leaves a linear-quadratic regulator in (Δx, Δu) with dynamics
//! Δx' = (A + C K_x) Δx + (B + C K_u) Δu + ā, solved by a Riccati recursion in O(H). Its
//! factorisation (the backward pass over the matrices) is a block LDLᵀ of the reduced Hessian:
//! a failed Cholesky of some Q_uu means W is not positive definite on the null space of J.
//!
//! The KKT conditions' residuals are in `residuals`, the factorisation (`KktFactor`) in
//! `factor`, the solve for a right-hand side (`Rhs` to `Step`) in `solve`.

#![allow(clippy::needless_range_loop)] // index loops over the stage blocks read like the equations

mod factor;
mod residuals;
mod solve;

pub(crate) use factor::{FactorError, HessianExtras, KktFactor};
pub use residuals::kkt_residuals;
pub(crate) use residuals::{
    constraints_from_trial, constraints_into, residuals_from, stationarity, stationarity_into,
    Constraints, Stationarity,
};
pub(crate) use solve::{Rhs, Step};
