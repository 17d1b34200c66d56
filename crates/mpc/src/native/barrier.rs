//! The barrier parameter μ and the complementarity target τ = max(ε, μ) (τ = ε for the
//! barrier problem at fixed μ), μ's update by the schedule, and the barrier problem's KKT error
//! and objective f − μ Σ log(slacks).

use nalgebra::DVector;

use super::ipm::Ipm;
use crate::kkt;
use crate::problem::{MpcProblem, MpcSolution, ObjectiveScratch};

/// Barrier-problem error: max of stationarity, constraints (target τ) and μ-complementarity.
pub(super) fn barrier_error(
    p: &MpcProblem,
    pt: &MpcSolution,
    st: &kkt::Stationarity,
    cons: &kkt::Constraints,
    shift: f64,
    mu: f64,
) -> (f64, f64, f64) {
    let amax = |v: &Vec<DVector<f64>>| v.iter().map(|e| e.amax()).fold(0.0, f64::max);
    let dual = amax(&st.u)
        .max(amax(&st.lam))
        .max(amax(&st.s))
        .max(amax(&st.x));
    let mut compl: f64 = 0.0;
    for k in 0..p.horizon {
        for i in 0..p.nu() {
            let u = pt.u[k][i];
            if p.u_lo[i].is_finite() {
                compl = compl.max((pt.z_lo[k][i] * (u - p.u_lo[i]) - mu).abs());
            }
            if p.u_hi[i].is_finite() {
                compl = compl.max((pt.z_hi[k][i] * (p.u_hi[i] - u) - mu).abs());
            }
        }
    }
    (cons.amax_shifted(shift), dual, compl)
}

/// f − μ Σ log(slacks), or +∞ outside the bounds.
pub(super) fn barrier_objective(
    p: &MpcProblem,
    pt: &MpcSolution,
    mu: f64,
    s: &mut ObjectiveScratch,
) -> f64 {
    let mut f = p.objective_with(&pt.x, &pt.u, s);
    for u in &pt.u {
        for i in 0..u.len() {
            for (finite, v) in [
                (p.u_lo[i].is_finite(), u[i] - p.u_lo[i]),
                (p.u_hi[i].is_finite(), p.u_hi[i] - u[i]),
            ] {
                if finite {
                    if v <= 0.0 {
                        return f64::INFINITY;
                    }
                    f -= mu * v.ln();
                }
            }
        }
    }
    f
}

impl Ipm<'_> {
    fn tau_of(&self, mu: f64) -> f64 {
        if self.fixed_tau {
            self.p.eps
        } else {
            self.p.eps.max(mu)
        }
    }

    /// The barrier problem's KKT error at μ (after [`Ipm::residuals`]).
    pub(super) fn barrier_problem_error(&self) -> f64 {
        let shift = self.p.eps - self.tau();
        let (pr, du, co) = barrier_error(
            self.p,
            &self.pt,
            &self.w.st,
            &self.w.cons_eps,
            shift,
            self.mu,
        );
        pr.max(du).max(co)
    }

    pub(super) fn tau(&self) -> f64 {
        self.tau_of(self.mu)
    }

    /// IPOPT's monotone rule: μ ← max(μ_min, min(κ_μ μ, μ^θ)) while the barrier problem is
    /// solved to κ_ε μ. Returns the barrier problem's error at the new μ.
    pub(super) fn update_barrier(&mut self) -> f64 {
        let (p, eps) = (self.p, self.p.eps);
        loop {
            let shift = eps - self.tau_of(self.mu);
            let (pr, du, co) =
                barrier_error(p, &self.pt, &self.w.st, &self.w.cons_eps, shift, self.mu);
            let e = pr.max(du).max(co);
            if e > self.sched.kappa_eps * self.mu || self.mu <= self.mu_min {
                // (the error at the μ kept)
                return e;
            }
            self.mu = self
                .mu_min
                .max((self.sched.kappa_mu * self.mu).min(self.mu.powf(self.sched.theta_mu)));
        }
    }
}
