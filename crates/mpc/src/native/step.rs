//! The Newton step of the barrier problem: its right-hand side (Σ and the barrier gradient),
//! the Riccati factorisation with inertia correction, the solve, and the bound duals' step
//! with the fraction to the boundary.

use nalgebra::DVector;

use super::ipm::Ipm;
use crate::kkt::{FactorError, HessianExtras, KktFactor, Rhs};

/// The largest α in (0, 1] with v + αΔv >= (1 − frac) v (fraction to the boundary).
pub(super) fn ftb(v: &DVector<f64>, dv: &DVector<f64>, frac: f64) -> f64 {
    let mut a: f64 = 1.0;
    for i in 0..v.len() {
        if dv[i] < 0.0 && v[i].is_finite() {
            a = a.min(-frac * v[i] / dv[i]);
        }
    }
    a
}

impl Ipm<'_> {
    /// The Newton QP's data: Σ, the barrier objective's gradient, the constraints at τ.
    pub(super) fn newton_rhs(&mut self) {
        let (p, pt, mu) = (self.p, &self.pt, self.mu);
        let (h, nx, nu) = (p.horizon, p.nx(), p.nu());
        for k in 0..h {
            let (sg, g) = (&mut self.w.sigma[k], &mut self.w.g_u[k]);
            crate::dense::gemv_n(
                nu,
                nu,
                2.0,
                p.cost.r.as_slice(),
                pt.u[k].as_slice(),
                0.0,
                g.as_mut_slice(),
            );
            sg.fill(0.0);
            for i in 0..nu {
                let u = pt.u[k][i];
                if p.u_lo[i].is_finite() {
                    let sl = u - p.u_lo[i];
                    sg[i] += pt.z_lo[k][i] / sl;
                    g[i] -= mu / sl;
                }
                if p.u_hi[i].is_finite() {
                    let sh = p.u_hi[i] - u;
                    sg[i] += pt.z_hi[k][i] / sh;
                    g[i] += mu / sh;
                }
            }
        }
        for k in 1..=h {
            let w = if k == h { &p.cost.q_f } else { &p.cost.q };
            for i in 0..nx {
                self.w.ex[i] = pt.x[k][i] - p.cost.x_ref[i];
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
        self.w
            .cons_eps
            .shift_comp_into(p.eps - self.tau(), &mut self.w.cons);
    }

    /// The Riccati factorisation with inertia correction: δ·I on the u-block until every
    /// Q_uu is positive definite. Returns δ.
    pub(super) fn factorise(&mut self) -> Result<f64, String> {
        let mut delta = 0.0;
        loop {
            let extras = HessianExtras {
                sigma_u: Some(&self.w.sigma),
                delta_u: delta,
                pinned: None,
            };
            let done = match &mut self.w.factor {
                Some(f) => f.refactor(self.p, &self.pt, &extras),
                None => KktFactor::new(self.p, &self.pt, &extras).map(|f| {
                    self.w.factor = Some(f);
                }),
            };
            match done {
                Ok(()) => break,
                Err(FactorError::Inertia(_)) => {
                    delta = if delta == 0.0 {
                        if self.delta_last == 0.0 {
                            1e-4
                        } else {
                            (self.delta_last / 3.0).max(1e-20)
                        }
                    } else if self.delta_last == 0.0 {
                        100.0 * delta
                    } else {
                        8.0 * delta
                    };
                    if delta > 1e40 {
                        return Err("inertia correction failed".into());
                    }
                }
                Err(FactorError::Singular(k)) => {
                    return Err(format!("singular complementarity block at stage {k}"))
                }
            }
        }
        if delta > 0.0 {
            self.delta_last = delta;
        }
        Ok(delta)
    }

    /// The Newton step: the QP with the barrier gradient and the constraints at τ.
    pub(super) fn solve_step(&mut self) {
        let rhs = Rhs {
            g_u: &self.w.g_u,
            g_x: &self.w.g_x,
            g_lam: None,
            g_s: None,
            r_dyn: Some(&self.w.cons.dyn_),
            r_sdef: Some(&self.w.cons.sdef),
            r_comp: Some(&self.w.cons.comp),
        };
        self.w.factor.as_mut().expect("factorised").solve_into(
            self.p,
            &self.pt,
            &rhs,
            &mut self.w.step,
        );
    }

    /// The bound duals' step (z∘slack = μ linearised) and the fraction-to-the-boundary step
    /// sizes (primal, bound duals).
    pub(super) fn fraction_to_boundary(&mut self) -> (f64, f64) {
        let (p, pt, step, mu) = (self.p, &self.pt, &self.w.step, self.mu);
        let (h, nu) = (p.horizon, p.nu());
        let frac = (1.0 - mu).max(0.99);
        let mut a_pr: f64 = 1.0;
        for k in 0..h {
            let du = &step.du[k];
            for i in 0..nu {
                let u = pt.u[k][i];
                self.w.dz_lo[k][i] = 0.0;
                self.w.dz_hi[k][i] = 0.0;
                if p.u_lo[i].is_finite() {
                    let sl = u - p.u_lo[i];
                    self.w.dz_lo[k][i] = (mu - pt.z_lo[k][i] * sl - pt.z_lo[k][i] * du[i]) / sl;
                    // fraction to the boundary on the slack
                    if du[i] < 0.0 {
                        a_pr = a_pr.min(-frac * sl / du[i]);
                    }
                }
                if p.u_hi[i].is_finite() {
                    let sh = p.u_hi[i] - u;
                    self.w.dz_hi[k][i] = (mu - pt.z_hi[k][i] * sh + pt.z_hi[k][i] * du[i]) / sh;
                    if du[i] > 0.0 {
                        a_pr = a_pr.min(frac * sh / du[i]);
                    }
                }
            }
        }
        let mut a_du: f64 = 1.0;
        for k in 0..h {
            a_pr = a_pr.min(ftb(&pt.lam[k], &step.dlam[k], frac)).min(ftb(
                &pt.s[k],
                &step.ds[k],
                frac,
            ));
            a_du = a_du.min(ftb(&pt.z_lo[k], &self.w.dz_lo[k], frac)).min(ftb(
                &pt.z_hi[k],
                &self.w.dz_hi[k],
                frac,
            ));
        }
        (a_pr, a_du)
    }
}
