//! The input bounds by a primal-dual active set instead of the barrier
//! (`NativeOptions::active_set`): from a warm start, Newton steps on the exact NLP
//! (λ∘s = ε) whose bounded inputs are either fixed at a bound (pinned in the Riccati
//! recursion: zero change, their dual from u-stationarity) or free (dual 0). After each step
//! a free input past its bound is fixed there and a fixed input whose dual turned negative is
//! freed (Hintermüller, Ito & Kunisch's primal-dual active set, the semismooth Newton method
//! of min(z, slack) = 0); λ and s keep the fraction to the boundary. Converged when the active
//! set is unchanged by a step and the exact NLP's KKT residuals are below `tol`: the same test
//! as the interior point's, so the solution is a KKT point of the same problem. Where it is
//! not after `max_steps`, the interior point runs from the warm start as before (the steps
//! spent are counted in the solution's iterations).

#![allow(clippy::needless_range_loop)] // index loops over the stages and inputs, as in kkt.rs

use nalgebra::DVector;

use super::ipm::Ipm;
use super::step::ftb;
use crate::kkt::{self, FactorError, HessianExtras, KktFactor, Rhs};
use crate::problem::{KktResiduals, MpcProblem, MpcSolution};

/// Where each bounded input is held: free, or fixed at its lower or upper bound.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Hold {
    Free,
    Lower,
    Upper,
}

/// The active set of a solution: an input is held at a bound whose dual exceeds its slack
/// (`crate::sens::active_bounds`'s rule).
pub(super) fn initial_holds(p: &MpcProblem, sol: &MpcSolution) -> Vec<Vec<Hold>> {
    (0..p.horizon)
        .map(|k| {
            (0..p.nu())
                .map(|i| {
                    let u = sol.u[k][i];
                    if p.u_lo[i].is_finite() && sol.z_lo[k][i] > u - p.u_lo[i] {
                        Hold::Lower
                    } else if p.u_hi[i].is_finite() && sol.z_hi[k][i] > p.u_hi[i] - u {
                        Hold::Upper
                    } else {
                        Hold::Free
                    }
                })
                .collect()
        })
        .collect()
}

impl Ipm<'_> {
    /// The active-set Newton iteration from the current iterate, in `trial` (the iterate is
    /// kept for the interior point if this fails), given up after `max_steps` Newton steps or
    /// once the active set still changes at step `settle_by`. `Ok`: the converged solution,
    /// its residuals and the Newton steps taken; `Err`: the steps spent.
    pub(super) fn active_set_solve(
        &mut self,
        mut holds: Vec<Vec<Hold>>,
        max_steps: usize,
        settle_by: usize,
        tol: f64,
    ) -> Result<(MpcSolution, KktResiduals, usize), usize> {
        let p = self.p;
        let (h, nu) = (p.horizon, p.nu());
        self.w.trial.copy_from(&self.pt);
        let mut pinned = vec![vec![false; nu]; h];
        hold_inputs(p, &holds, &mut self.w.trial);
        let mut changed = true;
        for step in 0..=max_steps {
            if changed {
                // (an unchanged set moved no input: `update_holds` left them current)
                self.bound_duals(&holds);
            } else {
                let res = kkt::residuals_from(p, &self.w.trial, &self.w.st, &self.w.cons_eps);
                if res.max() <= tol {
                    return Ok((self.w.trial.clone(), res, step));
                }
            }
            if step == max_steps || (changed && step >= settle_by) || !finite(&self.w.trial) {
                return Err(step);
            }
            for k in 0..h {
                for i in 0..nu {
                    pinned[k][i] = holds[k][i] != Hold::Free;
                }
            }
            self.active_set_rhs();
            if self.factorise_pinned(&pinned).is_err() {
                return Err(step + 1);
            }
            let rhs = Rhs {
                g_u: &self.w.g_u,
                g_x: &self.w.g_x,
                g_lam: None,
                g_s: None,
                r_dyn: Some(&self.w.cons_eps.dyn_),
                r_sdef: Some(&self.w.cons_eps.sdef),
                r_comp: Some(&self.w.cons_eps.comp),
            };
            let factor = self.w.factor.as_mut().expect("factorised");
            factor.solve_into(p, &self.w.trial, &rhs, &mut self.w.step);
            let mut alpha: f64 = 1.0;
            for k in 0..h {
                alpha = alpha
                    .min(ftb(&self.w.trial.lam[k], &self.w.step.dlam[k], 0.99))
                    .min(ftb(&self.w.trial.s[k], &self.w.step.ds[k], 0.99));
            }
            self.newton_update(alpha);
            changed = self.update_holds(&mut holds);
            if log::log_enabled!(log::Level::Trace) {
                let r = kkt::residuals_from(p, &self.w.trial, &self.w.st, &self.w.cons_eps);
                let held = holds.iter().flatten().filter(|h| **h != Hold::Free).count();
                log::trace!(
                    "as {step:3} alpha {alpha:.2e} changed {changed} held {held} pr {:.2e} du {:.2e}",
                    r.primal,
                    r.dual
                );
            }
            hold_inputs(p, &holds, &mut self.w.trial);
        }
        Err(max_steps)
    }

    /// The duals of the held bounds from u-stationarity (2Ru + Bᵀν + Eᵀη − z_lo + z_hi = 0),
    /// 0 on the free ones; leaves the stationarity (held components 0) in `st` and the
    /// constraints at ε in `cons_eps`.
    fn bound_duals(&mut self, holds: &[Vec<Hold>]) {
        let (p, t) = (self.p, &mut self.w.trial);
        for k in 0..p.horizon {
            t.z_lo[k].fill(0.0);
            t.z_hi[k].fill(0.0);
        }
        kkt::stationarity_into(p, t, &mut self.w.st);
        for k in 0..p.horizon {
            for i in 0..p.nu() {
                let r = self.w.st.u[k][i];
                match holds[k][i] {
                    Hold::Free => {}
                    Hold::Lower => {
                        t.z_lo[k][i] = r;
                        self.w.st.u[k][i] = 0.0;
                    }
                    Hold::Upper => {
                        t.z_hi[k][i] = -r;
                        self.w.st.u[k][i] = 0.0;
                    }
                }
            }
        }
        kkt::constraints_into(p, t, p.eps, &mut self.w.cons_eps);
    }

    /// The Newton QP's gradient without the barrier: 2Ru and 2Q(x − x_ref).
    fn active_set_rhs(&mut self) {
        let (p, t) = (self.p, &self.w.trial);
        let (nx, nu) = (p.nx(), p.nu());
        for k in 0..p.horizon {
            crate::dense::gemv_n(
                nu,
                nu,
                2.0,
                p.cost.r.as_slice(),
                t.u[k].as_slice(),
                0.0,
                self.w.g_u[k].as_mut_slice(),
            );
        }
        for k in 1..=p.horizon {
            let w = if k == p.horizon {
                &p.cost.q_f
            } else {
                &p.cost.q
            };
            for i in 0..nx {
                self.w.ex[i] = t.x[k][i] - p.cost.x_ref[i];
            }
            crate::dense::gemv_n(
                nx,
                nx,
                2.0,
                w.as_slice(),
                &self.w.ex,
                0.0,
                self.w.g_x[k - 1].as_mut_slice(),
            );
        }
    }

    /// The Riccati factorisation at `trial` with the held inputs pinned and no barrier, with
    /// the interior point's inertia correction (δ·I on the u-block).
    fn factorise_pinned(&mut self, pinned: &[Vec<bool>]) -> Result<f64, ()> {
        let mut delta = 0.0;
        loop {
            let extras = HessianExtras {
                sigma_u: None,
                delta_u: delta,
                pinned: Some(pinned),
            };
            let done = match &mut self.w.factor {
                Some(f) => f.refactor(self.p, &self.w.trial, &extras),
                None => KktFactor::new(self.p, &self.w.trial, &extras).map(|f| {
                    self.w.factor = Some(f);
                }),
            };
            match done {
                Ok(()) => return Ok(delta),
                Err(FactorError::Inertia(_)) => {
                    delta = if delta == 0.0 { 1e-4 } else { 8.0 * delta };
                    if delta > 1e10 {
                        return Err(());
                    }
                }
                Err(FactorError::Singular(_)) => return Err(()),
            }
        }
    }

    /// trial += α (Δu, Δx, Δλ, Δs); the equality multipliers α of the way to the QP's.
    fn newton_update(&mut self, a: f64) {
        let (t, st) = (&mut self.w.trial, &self.w.step);
        let lin = |v: &mut DVector<f64>, d: &DVector<f64>| {
            for (x, dx) in v.iter_mut().zip(d.iter()) {
                *x += a * dx;
            }
        };
        let toward = |v: &mut DVector<f64>, y: &DVector<f64>| {
            for (x, yv) in v.iter_mut().zip(y.iter()) {
                *x += a * (yv - *x);
            }
        };
        for k in 0..t.u.len() {
            lin(&mut t.u[k], &st.du[k]);
            lin(&mut t.lam[k], &st.dlam[k]);
            lin(&mut t.s[k], &st.ds[k]);
            lin(&mut t.x[k + 1], &st.dx[k]);
            toward(&mut t.nu[k], &st.nu[k]);
            toward(&mut t.eta[k], &st.eta[k]);
            toward(&mut t.zeta[k], &st.zeta[k]);
        }
    }

    /// Fixes the free inputs the step took past a bound, frees the held ones whose dual is
    /// negative; whether the set changed.
    fn update_holds(&mut self, holds: &mut [Vec<Hold>]) -> bool {
        let p = self.p;
        self.bound_duals(holds);
        let mut changed = false;
        for k in 0..p.horizon {
            for i in 0..p.nu() {
                let (u, t) = (self.w.trial.u[k][i], &self.w.trial);
                let next = match holds[k][i] {
                    Hold::Free if p.u_lo[i].is_finite() && u < p.u_lo[i] => Hold::Lower,
                    Hold::Free if p.u_hi[i].is_finite() && u > p.u_hi[i] => Hold::Upper,
                    Hold::Lower if t.z_lo[k][i] < 0.0 => Hold::Free,
                    Hold::Upper if t.z_hi[k][i] < 0.0 => Hold::Free,
                    same => same,
                };
                changed |= next != holds[k][i];
                holds[k][i] = next;
            }
        }
        changed
    }
}

/// Puts each held input on its bound.
fn hold_inputs(p: &MpcProblem, holds: &[Vec<Hold>], t: &mut MpcSolution) {
    for k in 0..p.horizon {
        for i in 0..p.nu() {
            match holds[k][i] {
                Hold::Free => {}
                Hold::Lower => t.u[k][i] = p.u_lo[i],
                Hold::Upper => t.u[k][i] = p.u_hi[i],
            }
        }
    }
}

fn finite(t: &MpcSolution) -> bool {
    [&t.u, &t.x, &t.lam, &t.s, &t.nu, &t.eta, &t.zeta]
        .iter()
        .all(|g| g.iter().all(|e| e.iter().all(|v| v.is_finite())))
}
