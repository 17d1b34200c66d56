//! Mehrotra's second-order correction of a Newton step (`NativeOptions::corrector`) and its
//! buffers.

use nalgebra::DVector;

use super::ipm::Ipm;
use super::step::ftb;
use super::workspace::zero_blocks;
use crate::kkt;
use crate::problem::MpcProblem;

/// What [`Ipm::correct_step`] keeps: the predictor step while the corrected one is tried, its
/// Δλ∘Δs, and the second-order bound terms Δz·Δslack / slack (below, above).
pub(super) struct Corrector {
    step_pred: kkt::Step,
    comp: Vec<DVector<f64>>,
    lo: Vec<DVector<f64>>,
    hi: Vec<DVector<f64>>,
}

impl Corrector {
    pub(super) fn new(p: &MpcProblem) -> Self {
        let (h, nu) = (p.horizon, p.nu());
        Self {
            step_pred: kkt::Step::zeros(p),
            comp: vec![DVector::zeros(p.nl()); h],
            lo: vec![DVector::zeros(nu); h],
            hi: vec![DVector::zeros(nu); h],
        }
    }

    pub(super) fn fill_zero(&mut self) {
        self.step_pred.fill_zero();
        for v in [&mut self.comp, &mut self.lo, &mut self.hi] {
            zero_blocks(v);
        }
    }
}

impl Ipm<'_> {
    /// Mehrotra's second-order correction of the step just solved (`NativeOptions::corrector`):
    /// the right-hand side gains the predicted bilinear terms, Δλ∘Δs on λ∘s = τ and
    /// Δz·Δslack on each bound's z·slack = μ (through the barrier gradient of u), and the
    /// system is solved again with the same factorisation. Keeps the corrected step if its
    /// primal fraction to the boundary is at least the predictor's, else the predictor.
    pub(super) fn correct_step(&mut self, a_pr: f64, a_du: f64) -> (f64, f64) {
        let (p, h, nu, nl) = (self.p, self.p.horizon, self.p.nu(), self.p.nl());
        let mut c = self
            .w
            .corr
            .take()
            .expect("corrector buffers (NativeOptions::corrector)");
        for k in 0..h {
            for i in 0..nl {
                c.comp[k][i] = self.w.step.dlam[k][i] * self.w.step.ds[k][i];
                self.w.cons.comp[k][i] += c.comp[k][i];
            }
            for i in 0..nu {
                let (u, du) = (self.pt.u[k][i], self.w.step.du[k][i]);
                // (z + Δz)(slack + Δslack) = μ with the predictor's Δz·Δslack moved to the
                // right: Δz gains −Δz·Δslack/slack (Δslack = Δu below, −Δu above)
                c.lo[k][i] = if p.u_lo[i].is_finite() {
                    self.w.dz_lo[k][i] * du / (u - p.u_lo[i])
                } else {
                    0.0
                };
                c.hi[k][i] = if p.u_hi[i].is_finite() {
                    -self.w.dz_hi[k][i] * du / (p.u_hi[i] - u)
                } else {
                    0.0
                };
                // stationarity in u holds −z_lo + z_hi
                self.w.g_u[k][i] += c.lo[k][i] - c.hi[k][i];
            }
        }
        std::mem::swap(&mut self.w.step, &mut c.step_pred);
        self.solve_step();
        for k in 0..h {
            for i in 0..nl {
                self.w.cons.comp[k][i] -= c.comp[k][i];
            }
            for i in 0..nu {
                self.w.g_u[k][i] -= c.lo[k][i] - c.hi[k][i];
            }
        }
        let (c_pr, _) = self.fraction_to_boundary();
        let frac = (1.0 - self.mu).max(0.99);
        let mut c_du: f64 = 1.0;
        for k in 0..h {
            for i in 0..nu {
                self.w.dz_lo[k][i] -= c.lo[k][i];
                self.w.dz_hi[k][i] -= c.hi[k][i];
            }
            c_du = c_du
                .min(ftb(&self.pt.z_lo[k], &self.w.dz_lo[k], frac))
                .min(ftb(&self.pt.z_hi[k], &self.w.dz_hi[k], frac));
        }
        let out = if c_pr >= a_pr {
            (c_pr, c_du)
        } else {
            std::mem::swap(&mut self.w.step, &mut c.step_pred);
            self.fraction_to_boundary();
            (a_pr, a_du)
        };
        self.w.corr = Some(c);
        out
    }
}
