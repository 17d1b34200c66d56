//! The KKT conditions of the NLP at a primal-dual point: stationarity ∇_z L, the constraint
//! values (dynamics, s-definition, λ∘s − τ), and the exact NLP's residuals from them.

use nalgebra::DVector;

use crate::dense::{gemv_n, gemv_t};
use crate::problem::{KktResiduals, MpcProblem, MpcSolution};

/// Stationarity residuals ∇_z L per block, at a primal-dual point.
pub(crate) struct Stationarity {
    pub u: Vec<DVector<f64>>,
    pub lam: Vec<DVector<f64>>,
    pub s: Vec<DVector<f64>>,
    /// x_1..x_H at index 0..H−1.
    pub x: Vec<DVector<f64>>,
}

/// Constraint values per block: dynamics, s-definition, complementarity λ∘s − τ.
#[derive(Clone)]
pub(crate) struct Constraints {
    pub dyn_: Vec<DVector<f64>>,
    pub sdef: Vec<DVector<f64>>,
    pub comp: Vec<DVector<f64>>,
}

impl Constraints {
    pub fn zeros(p: &MpcProblem) -> Self {
        let (h, nx, nl) = (p.horizon, p.nx(), p.nl());
        Self {
            dyn_: vec![DVector::zeros(nx); h],
            sdef: vec![DVector::zeros(nl); h],
            comp: vec![DVector::zeros(nl); h],
        }
    }
    /// Every value 0 (the state of [`Constraints::zeros`]).
    pub fn fill_zero(&mut self) {
        for v in [&mut self.dyn_, &mut self.sdef, &mut self.comp] {
            v.iter_mut().for_each(|b| b.fill(0.0));
        }
    }

    /// The same constraints with the complementarity target lowered by `d` (λ∘s − (τ − d)),
    /// into a buffer of the same sizes.
    pub fn shift_comp_into(&self, d: f64, out: &mut Constraints) {
        for k in 0..self.dyn_.len() {
            out.dyn_[k].copy_from(&self.dyn_[k]);
            out.sdef[k].copy_from(&self.sdef[k]);
            for (o, c) in out.comp[k].iter_mut().zip(self.comp[k].iter()) {
                *o = c + d;
            }
        }
    }
    pub fn norm1(&self) -> f64 {
        let n = |v: &Vec<DVector<f64>>| v.iter().map(|e| e.lp_norm(1)).sum::<f64>();
        n(&self.dyn_) + n(&self.sdef) + n(&self.comp)
    }
    pub fn amax(&self) -> f64 {
        self.amax_shifted(0.0)
    }
    /// The max-norm of the constraints shifted as by [`Constraints::shift_comp_into`].
    pub fn amax_shifted(&self, d: f64) -> f64 {
        let n = |v: &Vec<DVector<f64>>| v.iter().map(|e| e.amax()).fold(0.0, f64::max);
        let c = self
            .comp
            .iter()
            .flat_map(|e| e.iter())
            .map(|c| (c + d).abs())
            .fold(0.0, f64::max);
        n(&self.dyn_).max(n(&self.sdef)).max(c)
    }
}

/// ∇_z L at `pt` (with the bound duals z_lo, z_hi).
pub(crate) fn stationarity(p: &MpcProblem, pt: &MpcSolution) -> Stationarity {
    let (h, nx, nu, nl) = (p.horizon, p.nx(), p.nu(), p.nl());
    let mut out = Stationarity {
        u: vec![DVector::zeros(nu); h],
        lam: vec![DVector::zeros(nl); h],
        s: vec![DVector::zeros(nl); h],
        x: vec![DVector::zeros(nx); h],
    };
    stationarity_into(p, pt, &mut out);
    out
}

/// [`stationarity`] into a buffer of the problem's sizes.
pub(crate) fn stationarity_into(p: &MpcProblem, pt: &MpcSolution, out: &mut Stationarity) {
    let l = &p.lcs;
    let c = &p.cost;
    let (h, nx, nu, nl) = (p.horizon, p.nx(), p.nu(), p.nl());
    for k in 0..h {
        let (nu_k, eta, zeta) = (&pt.nu[k], &pt.eta[k], &pt.zeta[k]);
        // 2R u + Bᵀν + Eᵀη − z_lo + z_hi
        let su = out.u[k].as_mut_slice();
        gemv_n(nu, nu, 2.0, c.r.as_slice(), pt.u[k].as_slice(), 0.0, su);
        gemv_t(nx, nu, 1.0, l.b.as_slice(), nu_k.as_slice(), 1.0, su);
        gemv_t(nl, nu, 1.0, l.e.as_slice(), eta.as_slice(), 1.0, su);
        for i in 0..nu {
            su[i] += pt.z_hi[k][i] - pt.z_lo[k][i];
        }
        // Cᵀν + Fᵀη + ζ∘s
        let sl = out.lam[k].as_mut_slice();
        gemv_t(nx, nl, 1.0, l.c.as_slice(), nu_k.as_slice(), 0.0, sl);
        gemv_t(nl, nl, 1.0, l.f.as_slice(), eta.as_slice(), 1.0, sl);
        for i in 0..nl {
            sl[i] += zeta[i] * pt.s[k][i];
            out.s[k][i] = zeta[i] * pt.lam[k][i] - eta[i];
        }
    }
    for k in 1..=h {
        let w = if k == h { &c.q_f } else { &c.q };
        let r = out.x[k - 1].as_mut_slice();
        for i in 0..nx {
            r[i] = pt.x[k][i] - c.x_ref[i];
        }
        // (x − x_ref copied aside: on the stack for the LCS's sizes, no allocation)
        let mut stack = [0.0; 32];
        let mut heap = Vec::new();
        let e: &mut [f64] = if nx <= stack.len() {
            &mut stack[..nx]
        } else {
            heap.resize(nx, 0.0);
            &mut heap
        };
        e.copy_from_slice(r);
        gemv_n(nx, nx, 2.0, w.as_slice(), e, 0.0, r);
        if k < h {
            gemv_t(nx, nx, 1.0, l.a.as_slice(), pt.nu[k].as_slice(), 1.0, r);
            gemv_t(nl, nx, 1.0, l.dd.as_slice(), pt.eta[k].as_slice(), 1.0, r);
        }
        for i in 0..nx {
            r[i] -= pt.nu[k - 1][i];
        }
    }
}

/// Constraint values at `pt`, with complementarity target λ∘s = τ.
pub(crate) fn constraints(p: &MpcProblem, pt: &MpcSolution, tau: f64) -> Constraints {
    let mut out = Constraints::zeros(p);
    constraints_into(p, pt, tau, &mut out);
    out
}

/// [`constraints`] into a buffer of the problem's sizes.
pub(crate) fn constraints_into(p: &MpcProblem, pt: &MpcSolution, tau: f64, out: &mut Constraints) {
    let l = &p.lcs;
    let (nx, nu, nl) = (p.nx(), p.nu(), p.nl());
    for k in 0..p.horizon {
        let (x, u, lam) = (pt.x[k].as_slice(), pt.u[k].as_slice(), pt.lam[k].as_slice());
        // A x + B u + C λ + d − x⁺
        let dy = out.dyn_[k].as_mut_slice();
        for i in 0..nx {
            dy[i] = l.d[i] - pt.x[k + 1][i];
        }
        gemv_n(nx, nx, 1.0, l.a.as_slice(), x, 1.0, dy);
        gemv_n(nx, nu, 1.0, l.b.as_slice(), u, 1.0, dy);
        gemv_n(nx, nl, 1.0, l.c.as_slice(), lam, 1.0, dy);
        // D x + E u + F λ + c − s
        let sd = out.sdef[k].as_mut_slice();
        for i in 0..nl {
            sd[i] = l.lcp_c[i] - pt.s[k][i];
        }
        gemv_n(nl, nx, 1.0, l.dd.as_slice(), x, 1.0, sd);
        gemv_n(nl, nu, 1.0, l.e.as_slice(), u, 1.0, sd);
        gemv_n(nl, nl, 1.0, l.f.as_slice(), lam, 1.0, sd);
        for i in 0..nl {
            out.comp[k][i] = lam[i] * pt.s[k][i] - tau;
        }
    }
}

/// [`constraints_into`] at target ε for a point whose dynamics and s-definition residuals
/// `known` already holds (they do not depend on the target): the same numbers, bit for bit.
pub(crate) fn constraints_from_trial(
    p: &MpcProblem,
    pt: &MpcSolution,
    known: &Constraints,
    out: &mut Constraints,
) {
    for k in 0..p.horizon {
        out.dyn_[k].copy_from(&known.dyn_[k]);
        out.sdef[k].copy_from(&known.sdef[k]);
        for i in 0..p.nl() {
            out.comp[k][i] = pt.lam[k][i] * pt.s[k][i] - p.eps;
        }
    }
}

/// The exact NLP's KKT residuals (λ∘s = ε, no barrier) at a primal-dual point.
pub fn kkt_residuals(p: &MpcProblem, pt: &MpcSolution) -> KktResiduals {
    let finite = |v: &Vec<DVector<f64>>| v.iter().all(|e| e.iter().all(|x| x.is_finite()));
    let groups = [
        &pt.u, &pt.x, &pt.lam, &pt.s, &pt.nu, &pt.eta, &pt.zeta, &pt.z_lo, &pt.z_hi,
    ];
    if !groups.iter().all(|g| finite(g)) {
        // f64::max ignores NaN: a non-finite point must never look converged.
        return KktResiduals {
            primal: f64::INFINITY,
            dual: f64::INFINITY,
            complementarity: f64::INFINITY,
        };
    }
    let st = stationarity(p, pt);
    let cons = constraints(p, pt, p.eps);
    residuals_from(p, pt, &st, &cons)
}

/// [`kkt_residuals`] from already computed stationarity and constraints (target ε).
pub(crate) fn residuals_from(
    p: &MpcProblem,
    pt: &MpcSolution,
    st: &Stationarity,
    cons: &Constraints,
) -> KktResiduals {
    let amax = |v: &Vec<DVector<f64>>| v.iter().map(|e| e.amax()).fold(0.0, f64::max);
    let neg = |v: &Vec<DVector<f64>>| {
        v.iter()
            .flat_map(|e| e.iter())
            .map(|&x| (-x).max(0.0))
            .fold(0.0, f64::max)
    };
    let mut primal = cons.amax().max(neg(&pt.lam)).max(neg(&pt.s));
    let mut compl: f64 = 0.0;
    for k in 0..p.horizon {
        for i in 0..p.nu() {
            let u = pt.u[k][i];
            if p.u_lo[i].is_finite() {
                primal = primal.max(p.u_lo[i] - u);
                compl = compl.max((pt.z_lo[k][i] * (u - p.u_lo[i])).abs());
            }
            if p.u_hi[i].is_finite() {
                primal = primal.max(u - p.u_hi[i]);
                compl = compl.max((pt.z_hi[k][i] * (p.u_hi[i] - u)).abs());
            }
        }
    }
    let dual = amax(&st.u)
        .max(amax(&st.lam))
        .max(amax(&st.s))
        .max(amax(&st.x))
        .max(neg(&pt.z_lo))
        .max(neg(&pt.z_hi));
    KktResiduals {
        primal,
        dual,
        complementarity: compl,
    }
}
