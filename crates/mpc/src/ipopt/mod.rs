//! The reference solver: IPOPT (Debian's coinor-libipopt-dev) through a thin safe wrapper over
//! `ipopt-sys`'s C interface, with exact sparse Jacobians and the exact Hessian of the
//! Lagrangian.
//!
//! Variables, stage by stage: [u_k, λ_k, s_k, x_{k+1}]; constraints: [dynamics (nx),
//! s-definition (nλ), complementarity λ∘s (nλ, both bounds ε)]; bounds u_lo <= u <= u_hi,
//! λ, s >= 0. Debian's MUMPS is not thread-safe, so every solve holds one global lock.
//!
//! # Safety
//!
//! Every `unsafe` block rests on the C interface's contract (ipopt-sys's `cnlp/src/c_api.h`
//! and `nlp.cpp`): the user-data pointer passed to `cnlp_solve` is handed unchanged to every
//! callback, and only during that call; each callback's array arguments point to IPOPT-owned
//! arrays of exactly the length its size arguments give (`n` variables, `m` constraints,
//! `nele` non-zeros), for the duration of the callback; and a solve's result points into
//! arrays the problem handle owns (lengths n and m once the problem's sizes were queried),
//! valid until the handle is freed. Callbacks never unwind into C: a panic there aborts.
//!
//! The wrapper's parts: the NLP's index layout (`layout`), IPOPT's callbacks (`callbacks`)
//! and the problem handle with its options and solve (`handle`).

mod callbacks;
mod handle;
mod layout;

use std::sync::Mutex;

use ipopt_sys as sys;

use crate::native::cold_start;
use crate::problem::{MpcProblem, MpcSolution, SolveStatus};
use crate::{kkt, MpcError, MpcSolver};
use callbacks::Ctx;
use handle::{status_name, Handle};
use layout::Layout;

/// Serialises IPOPT solves process-wide (MUMPS is not thread-safe).
static IPOPT_LOCK: Mutex<()> = Mutex::new(());

/// Options of [`IpoptSolver`].
#[derive(Clone, Debug)]
pub struct IpoptOptions {
    /// IPOPT's `tol` (scaled KKT error).
    pub tol: f64,
    pub max_iter: i32,
    /// IPOPT's `mu_init` for cold starts (its default: 0.1).
    pub mu_init: f64,
    /// With a warm start: IPOPT's `warm_start_init_point` with primal and dual values, and
    /// this initial barrier parameter.
    pub warm_mu_init: f64,
}

impl Default for IpoptOptions {
    fn default() -> Self {
        Self {
            tol: 1e-10,
            max_iter: 3000,
            mu_init: 0.1,
            warm_mu_init: 1e-6,
        }
    }
}

/// IPOPT as an [`MpcSolver`].
#[derive(Clone, Debug, Default)]
pub struct IpoptSolver {
    pub opts: IpoptOptions,
}

impl IpoptSolver {
    pub fn new(opts: IpoptOptions) -> Self {
        Self { opts }
    }
}

impl IpoptSolver {
    /// The starting point: the warm start with x_0 of `p`, or a cold start.
    fn initial_point(p: &MpcProblem, warm: Option<&MpcSolution>) -> Result<MpcSolution, MpcError> {
        Ok(match warm {
            Some(w) => {
                w.check_fits(p)?;
                let mut w = w.clone();
                w.x[0] = p.x0.clone();
                w
            }
            None => cold_start(p, p.eps.max(0.1), 0.1),
        })
    }
}

/// The solve's outcome from IPOPT's return status: the solution (marked acceptable when
/// IPOPT only reached its acceptable level) or a not-converged error with its residuals.
fn outcome(
    mut sol: MpcSolution,
    status: sys::CNLP_ApplicationReturnStatus,
) -> Result<MpcSolution, MpcError> {
    match status {
        sys::CNLP_ApplicationReturnStatus_CNLP_SOLVE_SUCCEEDED => Ok(sol),
        sys::CNLP_ApplicationReturnStatus_CNLP_SOLVED_TO_ACCEPTABLE_LEVEL => {
            sol.status = SolveStatus::Acceptable;
            Ok(sol)
        }
        st => Err(MpcError::NotConverged {
            solver: "ipopt",
            iterations: sol.iterations,
            reason: status_name(st).into(),
            primal: sol.residuals.primal,
            dual: sol.residuals.dual,
        }),
    }
}

impl MpcSolver for IpoptSolver {
    fn name(&self) -> &'static str {
        "ipopt"
    }

    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&MpcSolution>,
    ) -> Result<MpcSolution, MpcError> {
        p.validate()?;
        let init = Self::initial_point(p, warm)?;
        let mut ctx = Ctx {
            p,
            lay: Layout::of(p),
            init,
            warm: warm.is_some(),
            iterations: 0,
        };
        let guard = IPOPT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let handle = Handle::create()?;
        handle.configure(&self.opts, ctx.warm)?;
        let raw = handle.run(&mut ctx)?;
        drop(handle);
        drop(guard);
        let mut sol = ctx.lay.solution(p, &raw, ctx.iterations);
        sol.residuals = kkt::kkt_residuals(p, &sol);
        sol.objective = p.objective(&sol.x, &sol.u);
        outcome(sol, raw.status)
    }
}
