//! The line search along a Newton step: Armijo backtracking on the ℓ1 merit f_μ + ρ‖c‖₁ (the
//! penalty ρ raised for a descent direction first), the trial points along the step, and the
//! acceptance of the last one as the next iterate.

use nalgebra::DVector;

use super::barrier::{barrier_error, barrier_objective};
use super::ipm::Ipm;
use crate::kkt;
use crate::problem::{MpcProblem, MpcSolution};

const KAPPA_SIGMA: f64 = 1e10;
const ARMIJO: f64 = 1e-4;

impl Ipm<'_> {
    /// Armijo backtracking on the ℓ1 merit f_μ + ρ‖c‖₁ from α = `a_pr`, the penalty raised
    /// for a descent direction first (Nocedal & Wright 18.36). Leaves the accepted point in
    /// `trial` and returns its α.
    pub(super) fn line_search(&mut self, delta: f64, a_pr: f64, a_du: f64, e_mu: f64) -> f64 {
        let (p, mu, tau) = (self.p, self.mu, self.tau());
        let c1 = self.w.cons.norm1();
        let (gtd, dwd) = self.step_terms(delta);
        if c1 > 1e-14 {
            let need = (gtd + 0.5 * dwd.max(0.0)) / (0.9 * c1);
            if self.rho < need {
                self.rho = need + 1.0;
            }
        }
        let rho = self.rho;
        let dphi = gtd - rho * c1;
        let f0 = match self.f_pt {
            Some((m, f)) if m == mu => f,
            _ => barrier_objective(p, &self.pt, mu, &mut self.w.obj),
        };
        let phi0 = f0 + rho * c1;
        let mut alpha = a_pr;
        loop {
            let phi = self.trial_merit(alpha, a_du, tau, rho);
            // Armijo, with room for the merit's own rounding error near the solution.
            let roundoff = 10.0 * f64::EPSILON * phi0.abs().max(1.0);
            if phi <= phi0 + ARMIJO * alpha * dphi + roundoff {
                break;
            }
            // Near feasibility the merit's changes drown in rounding (ρ‖c‖₁ of round-off
            // residuals); then a full step that reduces the barrier problem's KKT error is
            // accepted instead.
            if alpha == a_pr && self.w.cons.amax() <= 1e-9 && self.trial_reduces_error(e_mu) {
                break;
            }
            alpha *= 0.5;
            if alpha < 1e-12 {
                // The merit cannot be decreased; accept the shortest step (as a last resort,
                // the outer loop's residual test decides convergence).
                break;
            }
        }
        alpha
    }

    /// The line search's model of the step Δ: the barrier gradient's gᵀΔ and the curvature
    /// ΔᵀWΔ (W with the inertia correction `delta` on the u-block).
    fn step_terms(&mut self, delta: f64) -> (f64, f64) {
        let p = self.p;
        let (h, nx, nu) = (p.horizon, p.nx(), p.nu());
        let (pt, step) = (&self.pt, &self.w.step);
        let mut gtd = 0.0;
        let mut dwd = 0.0;
        for k in 0..h {
            let (du, dx) = (&step.du[k], &step.dx[k]);
            gtd += self.w.g_u[k].dot(du) + self.w.g_x[k].dot(dx);
            // ΔuᵀW_uΔu = Δuᵀ(2R + Σ + δ)Δu, ΔxᵀW_xΔx = 2ΔxᵀQΔx, the λ–s cross terms 2Δλᵀ Z Δs
            crate::dense::gemv_n(
                nu,
                nu,
                2.0,
                p.cost.r.as_slice(),
                du.as_slice(),
                0.0,
                &mut self.w.wu,
            );
            let wx = if k + 1 == h { &p.cost.q_f } else { &p.cost.q };
            crate::dense::gemv_n(
                nx,
                nx,
                2.0,
                wx.as_slice(),
                dx.as_slice(),
                0.0,
                &mut self.w.ex,
            );
            for i in 0..nu {
                dwd += du[i] * (self.w.wu[i] + (self.w.sigma[k][i] + delta) * du[i]);
            }
            for i in 0..nx {
                dwd += dx[i] * self.w.ex[i];
            }
            for i in 0..p.nl() {
                dwd += 2.0 * step.dlam[k][i] * pt.zeta[k][i] * step.ds[k][i];
            }
        }
        (gtd, dwd)
    }

    /// The trial point α (`a_du` on the bound duals) along the step into `trial`, its
    /// constraints at τ and its barrier objective kept; its merit at penalty ρ.
    fn trial_merit(&mut self, alpha: f64, a_du: f64, tau: f64, rho: f64) -> f64 {
        let (p, mu) = (self.p, self.mu);
        let dir = Direction {
            step: &self.w.step,
            dz_lo: &self.w.dz_lo,
            dz_hi: &self.w.dz_hi,
        };
        take_step(p, &self.pt, &dir, alpha, a_du, &mut self.w.trial);
        kkt::constraints_into(p, &self.w.trial, tau, &mut self.w.cons_trial);
        self.cons_of_pt = true;
        let f_trial = barrier_objective(p, &self.w.trial, mu, &mut self.w.obj);
        // (the trial point last evaluated becomes the iterate, whichever way this ends)
        self.f_pt = Some((mu, f_trial));
        f_trial + rho * self.w.cons_trial.norm1()
    }

    /// The line search's test near feasibility: whether the trial point's barrier-problem KKT
    /// error is at most 0.9 `e_mu` (the iterate's).
    fn trial_reduces_error(&mut self, e_mu: f64) -> bool {
        let (p, mu) = (self.p, self.mu);
        kkt::stationarity_into(p, &self.w.trial, &mut self.w.st_trial);
        let (pr_t, du_t, co_t) = barrier_error(
            p,
            &self.w.trial,
            &self.w.st_trial,
            &self.w.cons_trial,
            0.0,
            mu,
        );
        pr_t.max(du_t).max(co_t) <= 0.9 * e_mu
    }

    /// Makes the trial point the iterate, its bound duals kept near the central path
    /// (IPOPT's κ_Σ safeguard); an error once the steps have collapsed three times running.
    pub(super) fn accept(&mut self, alpha: f64) -> Result<(), String> {
        let (p, mu) = (self.p, self.mu);
        let trial = &mut self.w.trial;
        for k in 0..p.horizon {
            for i in 0..p.nu() {
                let u = trial.u[k][i];
                if p.u_lo[i].is_finite() {
                    let c = mu / (u - p.u_lo[i]);
                    trial.z_lo[k][i] = trial.z_lo[k][i].clamp(c / KAPPA_SIGMA, c * KAPPA_SIGMA);
                }
                if p.u_hi[i].is_finite() {
                    let c = mu / (p.u_hi[i] - u);
                    trial.z_hi[k][i] = trial.z_hi[k][i].clamp(c / KAPPA_SIGMA, c * KAPPA_SIGMA);
                }
            }
        }
        self.stalled = if alpha < 1e-8 { self.stalled + 1 } else { 0 };
        if self.stalled >= 3 {
            return Err("step sizes collapsed (jamming)".into());
        }
        std::mem::swap(&mut self.pt, &mut self.w.trial);
        Ok(())
    }
}

/// A Newton direction: the QP's step and the bound duals' step.
struct Direction<'a> {
    step: &'a kkt::Step,
    dz_lo: &'a [DVector<f64>],
    dz_hi: &'a [DVector<f64>],
}

/// trial = pt + (α on the primal and the equality multipliers, α_z on the bound duals) × step.
fn take_step(
    p: &MpcProblem,
    pt: &MpcSolution,
    dir: &Direction,
    a: f64,
    a_du: f64,
    t: &mut MpcSolution,
) {
    let (st, dz_lo, dz_hi) = (dir.step, dir.dz_lo, dir.dz_hi);
    // (over the vectors' slices: nalgebra's own iterators do not vectorise)
    let lin = |out: &mut DVector<f64>, base: &DVector<f64>, d: &DVector<f64>, a: f64| {
        let (out, base, d) = (out.as_mut_slice(), base.as_slice(), d.as_slice());
        for ((o, b), d) in out.iter_mut().zip(base).zip(d) {
            *o = b + a * d;
        }
    };
    // Multipliers move towards the QP's: y + α (y⁺ − y).
    let toward = |out: &mut DVector<f64>, base: &DVector<f64>, y: &DVector<f64>, a: f64| {
        let (out, base, y) = (out.as_mut_slice(), base.as_slice(), y.as_slice());
        for ((o, b), y) in out.iter_mut().zip(base).zip(y) {
            *o = b + a * (y - b);
        }
    };
    t.x[0].copy_from(&pt.x[0]);
    for k in 0..pt.u.len() {
        lin(&mut t.u[k], &pt.u[k], &st.du[k], a);
        // Fraction to the boundary keeps u inside its bounds in exact arithmetic; in floating
        // point a slack of 1e-20 rounds to zero. Keep a margin of a few ulps.
        for i in 0..t.u[k].len() {
            let (lo, hi) = (p.u_lo[i], p.u_hi[i]);
            if lo.is_finite() {
                t.u[k][i] = t.u[k][i].max(lo + 1e-15 * lo.abs().max(1.0));
            }
            if hi.is_finite() {
                t.u[k][i] = t.u[k][i].min(hi - 1e-15 * hi.abs().max(1.0));
            }
        }
        lin(&mut t.lam[k], &pt.lam[k], &st.dlam[k], a);
        lin(&mut t.s[k], &pt.s[k], &st.ds[k], a);
        lin(&mut t.x[k + 1], &pt.x[k + 1], &st.dx[k], a);
        toward(&mut t.nu[k], &pt.nu[k], &st.nu[k], a);
        toward(&mut t.eta[k], &pt.eta[k], &st.eta[k], a);
        toward(&mut t.zeta[k], &pt.zeta[k], &st.zeta[k], a);
        lin(&mut t.z_lo[k], &pt.z_lo[k], &dz_lo[k], a_du);
        lin(&mut t.z_hi[k], &pt.z_hi[k], &dz_hi[k], a_du);
    }
}
