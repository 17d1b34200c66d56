//! Sensitivities of the first action u₀* by the implicit-function theorem (docs/reference.md §4).
//!
//! At a solution, the KKT system F(z, y; Θ) = [∇_z L; c] = 0 with active input bounds fixed
//! gives dz/dΘ = −K⁻¹ ∂F/∂Θ, K = [[W, Jᵀ], [J, 0]] (symmetric). For a weight w on u₀:
//! solve K v = [w on u₀; 0] once (the Riccati solve of [`crate::kkt`] with gradient −w), then
//! wᵀ du₀*/dΘ = −vᵀ ∂F/∂Θ. Every constraint is bilinear in (z, Θ), so with the adjoint
//! v = (v_u, v_λ, v_s, v_x; v_ν, v_η, v_ζ) the contraction is, summed over stages k,
//!
//! ```text
//! ∂/∂A = ν_k v_{x_k}ᵀ + v_{ν_k} x_kᵀ   ∂/∂B = ν_k v_{u_k}ᵀ + v_{ν_k} u_kᵀ   ∂/∂C = ν_k v_{λ_k}ᵀ + v_{ν_k} λ_kᵀ
//! ∂/∂D = η_k v_{x_k}ᵀ + v_{η_k} x_kᵀ   ∂/∂E = η_k v_{u_k}ᵀ + v_{η_k} u_kᵀ   ∂/∂F = η_k v_{λ_k}ᵀ + v_{η_k} λ_kᵀ
//! ∂/∂d = v_{ν_k}                       ∂/∂c = v_{η_k}                         (v_{x_0} = 0)
//! ```
//!
//! Active bounds (dual larger than slack) pin their components of u: zero sensitivity to Θ.
//! A pinned u_{k,i} = b_i is a constraint whose right-hand side is the bound b_i itself; its
//! multiplier in the adjoint system is the residual of u_{k,i}'s stationarity row,
//!
//! ```text
//! wᵀ du₀*/db_i = Σ_{k pinned at b_i} ( w_i [k = 0] − 2 (R v_{u_k})_i − (Bᵀ v_{ν_k})_i − (Eᵀ v_{η_k})_i )
//! ```
//!
//! (the bounds are shared by every stage), which [`VjpParts::u_lo`] and [`VjpParts::u_hi`] hold.

use lcs::{LcsGrad, LcsParams};
use nalgebra::{DMatrix, DVector};

use crate::kkt::{FactorError, HessianExtras, KktFactor, Rhs, Step};
use crate::problem::{MpcProblem, MpcSolution};
use crate::MpcError;

/// wᵀ du₀* differentiated with respect to each input of the problem ([`Sensitivity::vjp_parts`]).
#[derive(Clone, Debug, PartialEq)]
pub struct VjpParts {
    /// With respect to the assembled LCS (A, B, C, d, D, E, F, c).
    pub lcs: LcsGrad,
    /// With respect to the initial state x₀.
    pub x0: DVector<f64>,
    /// With respect to the cost's reference state x_ref.
    pub x_ref: DVector<f64>,
    /// With respect to the input bounds u_lo and u_hi (one vector each, shared by every
    /// stage): nonzero only on components that some stage's solution holds on that bound.
    pub u_lo: DVector<f64>,
    /// See `u_lo`.
    pub u_hi: DVector<f64>,
    /// With respect to the cost's Q, R and Q_f, along symmetric perturbations: for symmetric
    /// δQ, wᵀ du₀* moves by ⟨`q`, δQ⟩ (Frobenius); `q` is symmetric. Q enters the
    /// stationarity of x_k (1 ≤ k < H) as 2Q(x_k − x_ref), R that of u_k as 2R u_k, Q_f that of
    /// x_H, so `q` = −Σ_k sym(2 v_{x_k} (x_k − x_ref)ᵀ), `r` = −Σ_k sym(2 v_{u_k} u_kᵀ),
    /// `q_f` = −sym(2 v_{x_H} (x_H − x_ref)ᵀ).
    pub q: DMatrix<f64>,
    /// See `q`.
    pub r: DMatrix<f64>,
    /// See `q`.
    pub q_f: DMatrix<f64>,
}

/// The factorised KKT matrix at a solution, for any number of vector-Jacobian products.
pub struct Sensitivity<'a> {
    p: &'a MpcProblem,
    sol: &'a MpcSolution,
    factor: KktFactor,
}

/// Which input components sit on a bound (the bound's dual exceeds its slack).
pub fn active_bounds(p: &MpcProblem, sol: &MpcSolution) -> Vec<Vec<bool>> {
    (0..p.horizon)
        .map(|k| {
            (0..p.nu())
                .map(|i| {
                    let u = sol.u[k][i];
                    let lo = p.u_lo[i].is_finite() && sol.z_lo[k][i] > u - p.u_lo[i];
                    let hi = p.u_hi[i].is_finite() && sol.z_hi[k][i] > p.u_hi[i] - u;
                    lo || hi
                })
                .collect()
        })
        .collect()
}

impl<'a> Sensitivity<'a> {
    /// Factorises K at `sol` (from either solver).
    pub fn new(p: &'a MpcProblem, sol: &'a MpcSolution) -> Result<Self, MpcError> {
        p.validate()?;
        sol.check_fits(p)
            .map_err(|e| MpcError::Sensitivity(format!("solution does not fit: {e}")))?;
        let pinned = active_bounds(p, sol);
        let extras = HessianExtras {
            sigma_u: None,
            delta_u: 0.0,
            pinned: Some(&pinned),
        };
        Self::factorised(p, sol, &extras, "the reduced Hessian")
    }

    /// Factorises K at a solution of the barrier problem ([`crate::NativeSolver::solve_barrier`]):
    /// the bounds enter through the barrier's Hessian Σ = z_lo/(u − u_lo) + z_hi/(u_hi − u)
    /// on the u-block instead of pinning the active components, so every component of u₀
    /// has a sensitivity.
    pub fn barrier(p: &'a MpcProblem, sol: &'a MpcSolution) -> Result<Self, MpcError> {
        p.validate()?;
        sol.check_fits(p)
            .map_err(|e| MpcError::Sensitivity(format!("solution does not fit: {e}")))?;
        let mut sigma = Vec::with_capacity(p.horizon);
        for k in 0..p.horizon {
            let mut sg = DVector::zeros(p.nu());
            for i in 0..p.nu() {
                let u = sol.u[k][i];
                for (finite, slack, z) in [
                    (p.u_lo[i].is_finite(), u - p.u_lo[i], sol.z_lo[k][i]),
                    (p.u_hi[i].is_finite(), p.u_hi[i] - u, sol.z_hi[k][i]),
                ] {
                    if finite {
                        if slack.is_nan() || slack <= 0.0 {
                            return Err(MpcError::Sensitivity(format!(
                                "u[{k}][{i}] is not strictly inside its bounds: not a barrier solution"
                            )));
                        }
                        sg[i] += z / slack;
                    }
                }
            }
            sigma.push(sg);
        }
        let extras = HessianExtras {
            sigma_u: Some(&sigma),
            delta_u: 0.0,
            pinned: None,
        };
        Self::factorised(p, sol, &extras, "the barrier problem's reduced Hessian")
    }

    /// K factorised with `extras`; its failures named (`hessian`: which reduced Hessian).
    fn factorised(
        p: &'a MpcProblem,
        sol: &'a MpcSolution,
        extras: &HessianExtras,
        hessian: &str,
    ) -> Result<Self, MpcError> {
        let factor = KktFactor::new(p, sol, extras).map_err(|e| match e {
            FactorError::Inertia(k) => MpcError::Sensitivity(format!(
                "{hessian} is not positive definite (stage {k}): no strict local minimum"
            )),
            FactorError::Singular(k) => {
                MpcError::Sensitivity(format!("singular complementarity block at stage {k}"))
            }
        })?;
        Ok(Self { p, sol, factor })
    }

    /// wᵀ du₀*/d(A, B, C, d, D, E, F, c).
    pub fn vjp(&self, w: &DVector<f64>) -> Result<LcsGrad, MpcError> {
        Ok(self.vjp_with_x0(w)?.0)
    }

    /// wᵀ du₀*/d(A, B, C, d, D, E, F, c) and wᵀ du₀*/dx₀ from one adjoint solve. x₀ enters
    /// only stage 0's constraints, A x₀ (dynamics) and D x₀ (s-definition), so
    /// wᵀ du₀*/dx₀ = −(Aᵀ v_{ν₀} + Dᵀ v_{η₀}).
    pub fn vjp_with_x0(&self, w: &DVector<f64>) -> Result<(LcsGrad, DVector<f64>), MpcError> {
        // The plain VJP (PPO's default gradient) skips the cost matrices' parts.
        let p = self.parts(w, false)?;
        Ok((p.lcs, p.x0))
    }

    /// wᵀ du₀* differentiated with respect to Θ's matrices, x₀ and the cost's x_ref, from one
    /// adjoint solve. x_ref enters the stationarity of x_k (k >= 1) as −2 Q_k x_ref (Q_H =
    /// Q_f), so wᵀ du₀*/dx_ref = 2 Σ_k Q_k v_{x_k}.
    pub fn vjp_parts(&self, w: &DVector<f64>) -> Result<VjpParts, MpcError> {
        self.parts(w, true)
    }

    /// [`Sensitivity::vjp_parts`]; without `with_cost` the cost matrices' parts are left
    /// empty (0 × 0).
    fn parts(&self, w: &DVector<f64>, with_cost: bool) -> Result<VjpParts, MpcError> {
        let p = self.p;
        let (h, nx, nu) = (p.horizon, p.nx(), p.nu());
        if w.len() != nu {
            return Err(MpcError::Sensitivity(format!(
                "w has length {}, expected nu = {nu}",
                w.len()
            )));
        }
        if w.iter().any(|v| !v.is_finite()) {
            return Err(MpcError::Sensitivity("w is not finite".into()));
        }
        let v = self.adjoint(w);
        let out = self.lcs_part(&v);
        let g_x0 = -(p.lcs.a.transpose() * &v.nu[0] + p.lcs.dd.transpose() * &v.eta[0]);
        let mut g_ref = DVector::zeros(nx);
        for k in 1..=h {
            let q = if k == h { &p.cost.q_f } else { &p.cost.q };
            g_ref += 2.0 * (q * &v.dx[k - 1]);
        }
        let (g_q, g_r, g_qf) = self.cost_parts(&v, with_cost);
        let (g_lo, g_hi) = self.bound_parts(w, &v);
        Ok(VjpParts {
            lcs: out,
            x0: g_x0,
            x_ref: g_ref,
            u_lo: g_lo,
            u_hi: g_hi,
            q: g_q,
            r: g_r,
            q_f: g_qf,
        })
    }

    /// The adjoint v: the KKT system solved with gradient −w on u₀ (module docs).
    fn adjoint(&self, w: &DVector<f64>) -> Step {
        let (p, sol) = (self.p, self.sol);
        let (h, nx, nu) = (p.horizon, p.nx(), p.nu());
        let mut g_u = vec![DVector::zeros(nu); h];
        g_u[0] = -w;
        let g_x = vec![DVector::zeros(nx); h];
        let rhs = Rhs {
            g_u: &g_u,
            g_x: &g_x,
            g_lam: None,
            g_s: None,
            r_dyn: None,
            r_sdef: None,
            r_comp: None,
        };
        self.factor.solve(p, sol, &rhs)
    }

    /// −vᵀ ∂F/∂(A, B, C, d, D, E, F, c) (module docs).
    fn lcs_part(&self, v: &Step) -> LcsGrad {
        let (p, sol) = (self.p, self.sol);
        let h = p.horizon;
        let mut g = LcsGrad::zeros(p.lcs.dims());
        for k in 0..h {
            let (nu_k, eta_k) = (&sol.nu[k], &sol.eta[k]);
            let (vnu, veta) = (&v.nu[k], &v.eta[k]);
            let (x, u, lam) = (&sol.x[k], &sol.u[k], &sol.lam[k]);
            let (vu, vl) = (&v.du[k], &v.dlam[k]);
            g.a.ger(1.0, vnu, x, 1.0);
            g.b.ger(1.0, nu_k, vu, 1.0);
            g.b.ger(1.0, vnu, u, 1.0);
            g.c.ger(1.0, nu_k, vl, 1.0);
            g.c.ger(1.0, vnu, lam, 1.0);
            g.d += vnu;
            g.dd.ger(1.0, veta, x, 1.0);
            g.e.ger(1.0, eta_k, vu, 1.0);
            g.e.ger(1.0, veta, u, 1.0);
            g.f.ger(1.0, eta_k, vl, 1.0);
            g.f.ger(1.0, veta, lam, 1.0);
            g.lcp_c += veta;
            if k > 0 {
                let vx = &v.dx[k - 1];
                g.a.ger(1.0, nu_k, vx, 1.0);
                g.dd.ger(1.0, eta_k, vx, 1.0);
            }
        }
        let mut out = LcsGrad::zeros(p.lcs.dims());
        out.axpy(-1.0, &g);
        out
    }

    /// The parts of Q, R and Q_f ([`VjpParts::q`]); 0 × 0 without `with_cost`.
    fn cost_parts(&self, v: &Step, with_cost: bool) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let (p, sol) = (self.p, self.sol);
        let (h, nx, nu) = (p.horizon, p.nx(), p.nu());
        // The cost's weight matrices: −2 Σ v (x − x_ref)ᵀ per term, symmetrised (field docs).
        let (nq, nr) = if with_cost { (nx, nu) } else { (0, 0) };
        let (mut g_q, mut g_qf) = (DMatrix::zeros(nq, nq), DMatrix::zeros(nq, nq));
        let mut g_r = DMatrix::zeros(nr, nr);
        if with_cost {
            for k in 1..=h {
                let e = &sol.x[k] - &p.cost.x_ref;
                let g = if k == h { &mut g_qf } else { &mut g_q };
                g.ger(-1.0, &v.dx[k - 1], &e, 1.0);
                g.ger(-1.0, &e, &v.dx[k - 1], 1.0);
            }
            for k in 0..h {
                g_r.ger(-1.0, &v.du[k], &sol.u[k], 1.0);
                g_r.ger(-1.0, &sol.u[k], &v.du[k], 1.0);
            }
        }
        (g_q, g_r, g_qf)
    }

    /// The parts of the input bounds u_lo, u_hi: the pins' multipliers (module docs).
    fn bound_parts(&self, w: &DVector<f64>, v: &Step) -> (DVector<f64>, DVector<f64>) {
        let (p, sol) = (self.p, self.sol);
        let nu = p.nu();
        let (mut g_lo, mut g_hi) = (DVector::zeros(nu), DVector::zeros(nu));
        let pinned = active_bounds(p, sol);
        for (k, pin) in pinned.iter().enumerate() {
            if !pin.iter().any(|&b| b) {
                continue;
            }
            // The pin's multiplier: u_{k,i}'s stationarity row's residual (module docs).
            let row = 2.0 * (&p.cost.r * &v.du[k])
                + p.lcs.b.transpose() * &v.nu[k]
                + p.lcs.e.transpose() * &v.eta[k];
            for i in 0..nu {
                if !pin[i] {
                    continue;
                }
                let m = if k == 0 { w[i] } else { 0.0 } - row[i];
                if p.u_hi[i] - sol.u[k][i] < sol.u[k][i] - p.u_lo[i] {
                    g_hi[i] += m;
                } else {
                    g_lo[i] += m;
                }
            }
        }
        (g_lo, g_hi)
    }

    /// du₀*/d(A, B, C, d, D, E, F, c): one [`LcsGrad`] per component of u₀.
    pub fn jacobian(&self) -> Result<Vec<LcsGrad>, MpcError> {
        let nu = self.p.nu();
        (0..nu)
            .map(|i| {
                let mut w = DVector::zeros(nu);
                w[i] = 1.0;
                self.vjp(&w)
            })
            .collect()
    }
}

/// wᵀ du₀*/d(A, B, C, d, D, E, F, c) at a solution.
pub fn vjp(p: &MpcProblem, sol: &MpcSolution, w: &DVector<f64>) -> Result<LcsGrad, MpcError> {
    Sensitivity::new(p, sol)?.vjp(w)
}

/// wᵀ du₀*/dΘ (Θ of `params`, whose assembled LCS must be `p.lcs`), through F(G, H).
pub fn vjp_theta(
    p: &MpcProblem,
    sol: &MpcSolution,
    params: &LcsParams,
    w: &DVector<f64>,
) -> Result<Vec<f64>, MpcError> {
    check_params(p, params)?;
    Ok(params.pullback(&vjp(p, sol, w)?))
}

/// (wᵀ du₀*/dΘ, wᵀ du₀*/dx₀, wᵀ du₀*/dx_ref).
pub type ThetaX0Vjp = (Vec<f64>, DVector<f64>, DVector<f64>);

/// wᵀ du₀*/dΘ, wᵀ du₀*/dx₀ and wᵀ du₀*/dx_ref at a solution (Θ of `params`, as in
/// [`vjp_theta`]).
pub fn vjp_theta_x0(
    p: &MpcProblem,
    sol: &MpcSolution,
    params: &LcsParams,
    w: &DVector<f64>,
) -> Result<ThetaX0Vjp, MpcError> {
    check_params(p, params)?;
    let parts = Sensitivity::new(p, sol)?.vjp_parts(w)?;
    Ok((params.pullback(&parts.lcs), parts.x0, parts.x_ref))
}

/// (wᵀ du₀*/dΘ, wᵀ du₀*/du_lo, wᵀ du₀*/du_hi).
pub type ThetaBoundsVjp = (Vec<f64>, DVector<f64>, DVector<f64>);

/// wᵀ du₀*/dΘ and wᵀ du₀* differentiated with respect to the input bounds (shared by every
/// stage; [`VjpParts::u_lo`]) from one adjoint solve (Θ of `params`, as in [`vjp_theta`]).
pub fn vjp_theta_bounds(
    p: &MpcProblem,
    sol: &MpcSolution,
    params: &LcsParams,
    w: &DVector<f64>,
) -> Result<ThetaBoundsVjp, MpcError> {
    check_params(p, params)?;
    let parts = Sensitivity::new(p, sol)?.vjp_parts(w)?;
    Ok((params.pullback(&parts.lcs), parts.u_lo, parts.u_hi))
}

/// wᵀ du₀/dΘ of the barrier problem's solution `sol` ([`Sensitivity::barrier`]).
pub fn vjp_theta_barrier(
    p: &MpcProblem,
    sol: &MpcSolution,
    params: &LcsParams,
    w: &DVector<f64>,
) -> Result<Vec<f64>, MpcError> {
    check_params(p, params)?;
    Ok(params.pullback(&Sensitivity::barrier(p, sol)?.vjp(w)?))
}

/// du₀*/d(A, B, C, d, D, E, F, c): one [`LcsGrad`] per component of u₀.
pub fn jacobian(p: &MpcProblem, sol: &MpcSolution) -> Result<Vec<LcsGrad>, MpcError> {
    Sensitivity::new(p, sol)?.jacobian()
}

/// du₀*/dΘ as an nu × nθ matrix (row i: the gradient of `u₀[i]`).
pub fn jacobian_theta(
    p: &MpcProblem,
    sol: &MpcSolution,
    params: &LcsParams,
) -> Result<DMatrix<f64>, MpcError> {
    check_params(p, params)?;
    let rows = jacobian(p, sol)?;
    let n = params.n_params();
    let mut j = DMatrix::zeros(rows.len(), n);
    for (i, g) in rows.iter().enumerate() {
        let th = params.pullback(g);
        j.row_mut(i).copy_from_slice(&th);
    }
    Ok(j)
}

fn check_params(p: &MpcProblem, params: &LcsParams) -> Result<(), MpcError> {
    if params.dims() != p.lcs.dims() {
        return Err(MpcError::Sensitivity(format!(
            "parameters have dimensions {:?}, the problem's LCS {:?}",
            params.dims(),
            p.lcs.dims()
        )));
    }
    Ok(())
}
