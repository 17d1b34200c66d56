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

#![allow(clippy::needless_range_loop)] // index loops over the stage blocks read like the equations

use nalgebra::DVector;

use crate::dense::{
    cholesky, cholesky_solve, gemm_nn, gemm_tn_upper, gemv_n, gemv_t, invert, mirror_upper,
};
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

/// The Hessian data of W beyond the cost: Σ_k (diagonal on u, from the bound barrier), a
/// regularisation δ on u, and components of u pinned to zero change (active bounds).
pub(crate) struct HessianExtras<'a> {
    pub sigma_u: Option<&'a [DVector<f64>]>,
    pub delta_u: f64,
    pub pinned: Option<&'a [Vec<bool>]>,
}

/// The right-hand side of the QP: gradient g (per block) and constraint residuals r.
pub(crate) struct Rhs<'a> {
    pub g_u: &'a [DVector<f64>],
    /// Gradient on x_1..x_H at index 0..H−1.
    pub g_x: &'a [DVector<f64>],
    pub g_lam: Option<&'a [DVector<f64>]>,
    pub g_s: Option<&'a [DVector<f64>]>,
    pub r_dyn: Option<&'a [DVector<f64>]>,
    pub r_sdef: Option<&'a [DVector<f64>]>,
    pub r_comp: Option<&'a [DVector<f64>]>,
}

/// A solution of the QP: the step and the new multipliers.
#[derive(Clone)]
pub(crate) struct Step {
    pub du: Vec<DVector<f64>>,
    pub dlam: Vec<DVector<f64>>,
    pub ds: Vec<DVector<f64>>,
    /// Δx_1..Δx_H at index 0..H−1.
    pub dx: Vec<DVector<f64>>,
    pub nu: Vec<DVector<f64>>,
    pub eta: Vec<DVector<f64>>,
    pub zeta: Vec<DVector<f64>>,
}

impl Step {
    /// A zero step of the problem's sizes.
    pub fn zeros(p: &MpcProblem) -> Self {
        let (h, nx, nu, nl) = (p.horizon, p.nx(), p.nu(), p.nl());
        Step {
            du: vec![DVector::zeros(nu); h],
            dlam: vec![DVector::zeros(nl); h],
            ds: vec![DVector::zeros(nl); h],
            dx: vec![DVector::zeros(nx); h],
            nu: vec![DVector::zeros(nx); h],
            eta: vec![DVector::zeros(nl); h],
            zeta: vec![DVector::zeros(nl); h],
        }
    }

    /// Every value 0 (the state of [`Step::zeros`]).
    pub fn fill_zero(&mut self) {
        for v in [
            &mut self.du,
            &mut self.dlam,
            &mut self.ds,
            &mut self.dx,
            &mut self.nu,
            &mut self.eta,
            &mut self.zeta,
        ] {
            v.iter_mut().for_each(|b| b.fill(0.0));
        }
    }
}

/// The Riccati factorisation of the KKT matrix at a point (λ, s, ζ): per stage, column-major
/// blocks in flat buffers (stage k's block at offset k × its size), refilled in place by
/// [`KktFactor::refactor`] at every Newton step.
pub(crate) struct KktFactor {
    h: usize,
    nx: usize,
    nu: usize,
    nl: usize,
    /// M⁻¹, M = diag(s) + diag(λ) F (nl × nl).
    minv: Vec<f64>,
    /// Δλ = K [Δx; Δu] + kλ and Δs = S [Δx; Δu] + ks (nl × nw each).
    k: Vec<f64>,
    s: Vec<f64>,
    /// G = [Ā  B̄] (nx × nw).
    g: Vec<f64>,
    /// Q_xu (nx × nu), the Cholesky factor of Q_uu (nu × nu), the feedback −Q_uu⁻¹Q_ux
    /// (nu × nx), after pinning.
    qxu: Vec<f64>,
    quu_l: Vec<f64>,
    kfb: Vec<f64>,
    pinned: Vec<bool>,
    /// P_1..P_H at index 0..H−1 (P_k: cost-to-go Hessian in Δx_k; nx × nx).
    p_mats: Vec<f64>,
    /// Stage-independent blocks: [D E] (nl × nw), [A B] (nx × nw).
    de: Vec<f64>,
    ab: Vec<f64>,
    /// Scratch of the backward pass.
    qw: Vec<f64>,
    lam_de: Vec<f64>,
    zs: Vec<f64>,
    mtmp: Vec<f64>,
    pg: Vec<f64>,
    pk: Vec<f64>,
    /// The buffers of [`KktFactor::solve_into`].
    bufs: SolveBuffers,
}

/// The stage sizes (nx, nu, nλ) of a factorisation, passed to its stages so that a caller can
/// make them constants.
#[derive(Clone, Copy)]
struct Dims {
    nx: usize,
    nu: usize,
    nl: usize,
}

impl Dims {
    #[inline(always)]
    fn new(nx: usize, nu: usize, nl: usize) -> Self {
        Self { nx, nu, nl }
    }

    /// The first of stage k's columns in w = (Δx, Δu) that a solve uses: Δx₀ = 0 (x₀ is
    /// given), so stage 0 needs only its Δu columns (its x-columns of K, S, G, the x-block of
    /// its Hessian, its feedback and P₀ are never formed).
    #[inline(always)]
    fn w0(self, k: usize) -> usize {
        if k == 0 {
            self.nx
        } else {
            0
        }
    }

    /// The side nq of stage k's Hessian in `qw` (its columns w0..) and the offset xo of its
    /// Δu block there: (nw, nx) for k > 0, (nu, 0) for stage 0.
    #[inline(always)]
    fn qw_layout(self, k: usize) -> (usize, usize) {
        let w0 = self.w0(k);
        (self.nx + self.nu - w0, self.nx - w0)
    }
}

/// Reason a factorisation failed.
#[derive(Debug)]
pub(crate) enum FactorError {
    /// W is not positive definite on the null space of J (Q_uu of stage k not PD).
    Inertia(usize),
    /// M = diag(s) + diag(λ)F is singular at stage k.
    Singular(usize),
}

impl KktFactor {
    pub fn new(
        p: &MpcProblem,
        pt: &MpcSolution,
        extras: &HessianExtras,
    ) -> Result<Self, FactorError> {
        let (h, nx, nu, nl) = (p.horizon, p.nx(), p.nu(), p.nl());
        let nw = nx + nu;
        let mut f = Self {
            h,
            nx,
            nu,
            nl,
            minv: vec![0.0; h * nl * nl],
            k: vec![0.0; h * nl * nw],
            s: vec![0.0; h * nl * nw],
            g: vec![0.0; h * nx * nw],
            qxu: vec![0.0; h * nx * nu],
            quu_l: vec![0.0; h * nu * nu],
            kfb: vec![0.0; h * nu * nx],
            pinned: vec![false; h * nu],
            p_mats: vec![0.0; h * nx * nx],
            de: vec![0.0; nl * nw],
            ab: vec![0.0; nx * nw],
            qw: vec![0.0; nw * nw],
            lam_de: vec![0.0; nl * nw],
            zs: vec![0.0; nl * nw],
            mtmp: vec![0.0; nl * nl],
            pg: vec![0.0; nx * nw],
            pk: vec![0.0; nx * nx],
            bufs: SolveBuffers::new(h, nx, nu, nl),
        };
        f.load_problem(p);
        f.refactor(p, pt, extras)?;
        Ok(f)
    }

    /// Takes the stage-independent blocks [D E] and [A B] from `p` (a problem of the sizes
    /// this factorisation was made for): what a factorisation reused for another problem
    /// needs before [`KktFactor::refactor`], which rewrites every other buffer.
    pub fn load_problem(&mut self, p: &MpcProblem) {
        let (nx, nl) = (self.nx, self.nl);
        debug_assert!(self.h == p.horizon && nx == p.nx() && self.nu == p.nu() && nl == p.nl());
        let l = &p.lcs;
        self.de[..nl * nx].copy_from_slice(l.dd.as_slice());
        self.de[nl * nx..].copy_from_slice(l.e.as_slice());
        self.ab[..nx * nx].copy_from_slice(l.a.as_slice());
        self.ab[nx * nx..].copy_from_slice(l.b.as_slice());
    }

    /// Factorises again at another point of the same problem (same LCS and dimensions).
    pub fn refactor(
        &mut self,
        p: &MpcProblem,
        pt: &MpcSolution,
        extras: &HessianExtras,
    ) -> Result<(), FactorError> {
        let (h, nx, nu, nl) = (self.h, self.nx, self.nu, self.nl);
        debug_assert!(h == p.horizon && nx == p.nx() && nu == p.nu() && nl == p.nl());
        // The stages' loops with the sizes constant at TriFinger's (nx 9, nu 6, nλ 5; see
        // `dense`): the same operations, unrolled.
        match (nx, nu, nl) {
            (9, 6, 5) => self.refactor_sized(Dims::new(9, 6, 5), p, pt, extras),
            _ => self.refactor_sized(Dims::new(nx, nu, nl), p, pt, extras),
        }
    }

    #[inline(always)]
    fn refactor_sized(
        &mut self,
        d: Dims,
        p: &MpcProblem,
        pt: &MpcSolution,
        extras: &HessianExtras,
    ) -> Result<(), FactorError> {
        let nx = d.nx;
        for (dst, src) in self.pk.iter_mut().zip(p.cost.q_f.as_slice()) {
            *dst = 2.0 * src;
        }
        for k in (0..self.h).rev() {
            self.p_mats[k * nx * nx..(k + 1) * nx * nx].copy_from_slice(&self.pk);
            self.factor_m(d, p, pt, k)?;
            self.contact_gains(d, p, pt, k);
            self.stage_hessian(d, p, pt, extras, k);
            self.pin_inputs(d, extras, k);
            self.factor_quu(d, k)?;
            if k > 0 {
                self.input_feedback(d, k);
                self.cost_to_go(d, k);
            }
        }
        Ok(())
    }

    /// Stage k's M⁻¹, M = diag(s) + diag(λ) F.
    #[inline(always)]
    fn factor_m(
        &mut self,
        d: Dims,
        p: &MpcProblem,
        pt: &MpcSolution,
        k: usize,
    ) -> Result<(), FactorError> {
        let nl = d.nl;
        let fm = p.lcs.f.as_slice();
        let (lam, sv) = (&pt.lam[k], &pt.s[k]);
        for j in 0..nl {
            for i in 0..nl {
                self.mtmp[j * nl + i] = lam[i] * fm[j * nl + i];
            }
        }
        for i in 0..nl {
            self.mtmp[i * nl + i] += sv[i];
        }
        let minv = &mut self.minv[k * nl * nl..(k + 1) * nl * nl];
        if !invert(nl, &mut self.mtmp, minv) {
            return Err(FactorError::Singular(k));
        }
        Ok(())
    }

    /// Stage k's Δλ gain K = −M⁻¹ diag(λ) [D E], Δs gain S = [D E] + F K and dynamics
    /// G = [A B] + C K.
    #[inline(always)]
    fn contact_gains(&mut self, d: Dims, p: &MpcProblem, pt: &MpcSolution, k: usize) {
        let (nx, nl, nw) = (d.nx, d.nl, d.nx + d.nu);
        let (fm, cm) = (p.lcs.f.as_slice(), p.lcs.c.as_slice());
        let lam = &pt.lam[k];
        let minv = &self.minv[k * nl * nl..(k + 1) * nl * nl];
        // (columns w0.. only: see `w0`)
        let w0 = d.w0(k);
        let nq = nw - w0;
        for j in w0..nw {
            for i in 0..nl {
                self.lam_de[j * nl + i] = lam[i] * self.de[j * nl + i];
            }
        }
        let kmat = &mut self.k[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        gemm_nn(nl, nq, nl, -1.0, minv, &self.lam_de[w0 * nl..], 0.0, kmat);
        let smat = &mut self.s[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        smat.copy_from_slice(&self.de[w0 * nl..]);
        gemm_nn(nl, nq, nl, 1.0, fm, kmat, 1.0, smat);
        let g = &mut self.g[k * nx * nw + w0 * nx..(k + 1) * nx * nw];
        g.copy_from_slice(&self.ab[w0 * nx..]);
        gemm_nn(nx, nq, nl, 1.0, cm, kmat, 1.0, g);
    }

    /// Stage k's reduced Hessian in (Δx, Δu), into `qw` (its columns w0.., nq × nq; see
    /// `qw_layout`): H_w = blockdiag(2Q, 2R + Σ + δ) + KᵀZS + SᵀZK + GᵀPG.
    #[inline(always)]
    fn stage_hessian(
        &mut self,
        d: Dims,
        p: &MpcProblem,
        pt: &MpcSolution,
        extras: &HessianExtras,
        k: usize,
    ) {
        let (nx, nu, nl) = (d.nx, d.nu, d.nl);
        let nw = nx + nu;
        let (nq, xo) = d.qw_layout(k);
        let w0 = nw - nq;
        let c = &p.cost;
        let zeta = &pt.zeta[k];
        let kmat = &self.k[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        let smat = &self.s[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        let g = &self.g[k * nx * nw + w0 * nx..(k + 1) * nx * nw];
        let qw = &mut self.qw[..nq * nq];
        qw.fill(0.0);
        let (q, r) = (c.q.as_slice(), c.r.as_slice());
        if xo > 0 {
            for j in 0..nx {
                for i in 0..nx {
                    qw[j * nq + i] = 2.0 * q[j * nx + i];
                }
            }
        }
        for j in 0..nu {
            for i in 0..nu {
                qw[(xo + j) * nq + xo + i] = 2.0 * r[j * nu + i];
            }
            let sig = extras.sigma_u.map_or(0.0, |sg| sg[k][j]);
            qw[(xo + j) * nq + xo + j] += sig + extras.delta_u;
        }
        for j in 0..nq {
            for i in 0..nl {
                self.zs[j * nl + i] = zeta[i] * smat[j * nl + i];
            }
        }
        // (upper triangles only; the sum is symmetric)
        gemm_tn_upper(nq, nl, 1.0, kmat, &self.zs, qw);
        gemm_tn_upper(nq, nl, 1.0, &self.zs, kmat, qw);
        gemm_nn(nx, nq, nx, 1.0, &self.pk, g, 0.0, &mut self.pg);
        gemm_tn_upper(nq, nx, 1.0, g, &self.pg, qw);
        mirror_upper(nq, qw);
    }

    /// Records stage k's pinned inputs and replaces their rows and columns of `qw` by the
    /// identity's (a zero change of each).
    #[inline(always)]
    fn pin_inputs(&mut self, d: Dims, extras: &HessianExtras, k: usize) {
        let nu = d.nu;
        let (nq, xo) = d.qw_layout(k);
        let qw = &mut self.qw;
        let pinned = &mut self.pinned[k * nu..(k + 1) * nu];
        match extras.pinned {
            Some(pn) => pinned.copy_from_slice(&pn[k]),
            None => pinned.fill(false),
        }
        for (i, &pin) in pinned.iter().enumerate() {
            if pin {
                let r = xo + i;
                for j in 0..nq {
                    qw[j * nq + r] = 0.0;
                    qw[r * nq + j] = 0.0;
                }
                qw[r * nq + r] = 1.0;
            }
        }
    }

    /// Stage k's Cholesky factor of Q_uu (the u-block of `qw`); not PD is an inertia error.
    #[inline(always)]
    fn factor_quu(&mut self, d: Dims, k: usize) -> Result<(), FactorError> {
        let nu = d.nu;
        let (nq, xo) = d.qw_layout(k);
        let qw = &self.qw;
        let quu = &mut self.quu_l[k * nu * nu..(k + 1) * nu * nu];
        for j in 0..nu {
            for i in 0..nu {
                quu[j * nu + i] = qw[(xo + j) * nq + xo + i];
            }
        }
        if !cholesky(nu, quu) {
            return Err(FactorError::Inertia(k));
        }
        Ok(())
    }

    /// Stage k's feedback K_fb = −Q_uu⁻¹ Q_ux and Q_xu = Q_uxᵀ (column j of Q_ux: rows nx..
    /// of column j of `qw`).
    #[inline(always)]
    fn input_feedback(&mut self, d: Dims, k: usize) {
        let (nx, nu) = (d.nx, d.nu);
        let nw = nx + nu;
        let qw = &self.qw;
        let quu = &self.quu_l[k * nu * nu..(k + 1) * nu * nu];
        let kfb = &mut self.kfb[k * nu * nx..(k + 1) * nu * nx];
        let qxu = &mut self.qxu[k * nx * nu..(k + 1) * nx * nu];
        for j in 0..nx {
            let col = &mut kfb[j * nu..(j + 1) * nu];
            for i in 0..nu {
                col[i] = -qw[j * nw + nx + i];
                qxu[i * nx + j] = qw[j * nw + nx + i];
            }
            cholesky_solve(nu, quu, col);
        }
    }

    /// The cost-to-go Hessian of stage k, P_k = Q_xx + Q_xu K_fb symmetrised, into `pk`.
    #[inline(always)]
    fn cost_to_go(&mut self, d: Dims, k: usize) {
        let (nx, nu) = (d.nx, d.nu);
        let nw = nx + nu;
        let qw = &self.qw;
        for j in 0..nx {
            for i in 0..nx {
                self.pk[j * nx + i] = qw[j * nw + i];
            }
        }
        let qxu = &self.qxu[k * nx * nu..(k + 1) * nx * nu];
        let kfb = &self.kfb[k * nu * nx..(k + 1) * nu * nx];
        gemm_nn(nx, nx, nu, 1.0, qxu, kfb, 1.0, &mut self.pk);
        for j in 0..nx {
            for i in 0..j {
                let v = 0.5 * (self.pk[j * nx + i] + self.pk[i * nx + j]);
                self.pk[j * nx + i] = v;
                self.pk[i * nx + j] = v;
            }
        }
    }

    /// Solves the QP for a right-hand side (one linear pass back, one forward).
    pub fn solve(&self, p: &MpcProblem, pt: &MpcSolution, rhs: &Rhs) -> Step {
        let mut out = Step::zeros(p);
        let mut bufs = SolveBuffers::new(self.h, self.nx, self.nu, self.nl);
        self.solve_with(p, pt, rhs, &mut bufs, &mut out);
        out
    }

    /// [`KktFactor::solve`] into a step of the problem's sizes, in the factorisation's own
    /// buffers (no allocation).
    pub fn solve_into(&mut self, p: &MpcProblem, pt: &MpcSolution, rhs: &Rhs, out: &mut Step) {
        let mut bufs = std::mem::take(&mut self.bufs);
        if bufs.ff.klam.len() != self.h * self.nl || bufs.fwd.dw.len() != self.nx + self.nu {
            bufs = SolveBuffers::new(self.h, self.nx, self.nu, self.nl);
        }
        self.solve_with(p, pt, rhs, &mut bufs, out);
        self.bufs = bufs;
    }

    fn solve_with(
        &self,
        p: &MpcProblem,
        pt: &MpcSolution,
        rhs: &Rhs,
        bufs: &mut SolveBuffers,
        out: &mut Step,
    ) {
        bufs.reset();
        // (the sizes constant at TriFinger's, as in `refactor`)
        match (self.nx, self.nu, self.nl) {
            (9, 6, 5) => self.passes(Dims::new(9, 6, 5), p, pt, rhs, bufs, out),
            (nx, nu, nl) => self.passes(Dims::new(nx, nu, nl), p, pt, rhs, bufs, out),
        }
    }

    #[inline(always)]
    fn passes(
        &self,
        d: Dims,
        p: &MpcProblem,
        pt: &MpcSolution,
        rhs: &Rhs,
        bufs: &mut SolveBuffers,
        out: &mut Step,
    ) {
        self.backward_pass(d, p, pt, rhs, &mut bufs.ff, &mut bufs.back);
        self.forward_pass(d, p, pt, rhs, &bufs.ff, &mut bufs.fwd, out);
    }

    /// The backward pass over a right-hand side: per stage, the affine terms kλ, ks, ā, the
    /// feedforward of Δu and the cost-to-go gradient p_{k+1}.
    #[inline(always)]
    fn backward_pass(
        &self,
        d: Dims,
        p: &MpcProblem,
        pt: &MpcSolution,
        rhs: &Rhs,
        ff: &mut Feedforward,
        sc: &mut BackwardScratch,
    ) {
        let (h, nx) = (self.h, d.nx);
        sc.pvec.copy_from_slice(rhs.g_x[h - 1].as_slice());
        for k in (0..h).rev() {
            ff.p_vecs[k * nx..(k + 1) * nx].copy_from_slice(&sc.pvec);
            self.affine_terms(d, p, pt, rhs, k, ff, sc);
            self.linear_term(d, pt, rhs, k, ff, sc);
            self.feedforward(d, k, ff, sc);
        }
    }

    /// Stage k's kλ = −M⁻¹(λ∘r_s + r_c), ks = F kλ + r_s and ā = C kλ + r_dyn.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)] // one stage of the pass: inputs, scratch, output
    fn affine_terms(
        &self,
        d: Dims,
        p: &MpcProblem,
        pt: &MpcSolution,
        rhs: &Rhs,
        k: usize,
        ff: &mut Feedforward,
        sc: &mut BackwardScratch,
    ) {
        let (nx, nl) = (d.nx, d.nl);
        let (fm, cm) = (p.lcs.f.as_slice(), p.lcs.c.as_slice());
        let lam = &pt.lam[k];
        let minv = &self.minv[k * nl * nl..(k + 1) * nl * nl];
        for i in 0..nl {
            sc.t_l[i] = lam[i] * rhs_at(&rhs.r_sdef, k, i) + rhs_at(&rhs.r_comp, k, i);
        }
        let kl = &mut ff.klam[k * nl..(k + 1) * nl];
        gemv_n(nl, nl, -1.0, minv, &sc.t_l, 0.0, kl);
        let ksk = &mut ff.ks[k * nl..(k + 1) * nl];
        for i in 0..nl {
            ksk[i] = rhs_at(&rhs.r_sdef, k, i);
        }
        gemv_n(nl, nl, 1.0, fm, kl, 1.0, ksk);
        let ab = &mut ff.abar[k * nx..(k + 1) * nx];
        for i in 0..nx {
            ab[i] = rhs_at(&rhs.r_dyn, k, i);
        }
        gemv_n(nx, nl, 1.0, cm, kl, 1.0, ab);
    }

    /// Stage k's linear term in (Δx, Δu), into `qwv`:
    /// [g_x; g_u] + Kᵀ(Z ks + g_λ) + Sᵀ(Z kλ + g_s) + Gᵀ(P ā + p) (stage 0: its Δu rows).
    #[inline(always)]
    fn linear_term(
        &self,
        d: Dims,
        pt: &MpcSolution,
        rhs: &Rhs,
        k: usize,
        ff: &Feedforward,
        sc: &mut BackwardScratch,
    ) {
        let (nx, nu, nl) = (d.nx, d.nu, d.nl);
        let nw = nx + nu;
        let w0 = d.w0(k);
        let nq = nw - w0;
        let zeta = &pt.zeta[k];
        let kmat = &self.k[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        let smat = &self.s[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        let g = &self.g[k * nx * nw + w0 * nx..(k + 1) * nx * nw];
        let kl = &ff.klam[k * nl..(k + 1) * nl];
        let ksk = &ff.ks[k * nl..(k + 1) * nl];
        let ab = &ff.abar[k * nx..(k + 1) * nx];
        for i in 0..nl {
            sc.glh[i] = zeta[i] * ksk[i] + rhs_at(&rhs.g_lam, k, i);
            sc.gsh[i] = zeta[i] * kl[i] + rhs_at(&rhs.g_s, k, i);
        }
        gemv_t(nl, nq, 1.0, kmat, &sc.glh, 0.0, &mut sc.qwv[w0..]);
        gemv_t(nl, nq, 1.0, smat, &sc.gsh, 1.0, &mut sc.qwv[w0..]);
        if k > 0 {
            for i in 0..nx {
                sc.qwv[i] += rhs.g_x[k - 1][i];
            }
        }
        for i in 0..nu {
            sc.qwv[nx + i] += rhs.g_u[k][i];
        }
        sc.t_x.copy_from_slice(&sc.pvec);
        let pm = &self.p_mats[k * nx * nx..(k + 1) * nx * nx];
        gemv_n(nx, nx, 1.0, pm, ab, 1.0, &mut sc.t_x);
        gemv_t(nx, nq, 1.0, g, &sc.t_x, 1.0, &mut sc.qwv[w0..]);
    }

    /// Stage k's feedforward of Δu, −Q_uu⁻¹ q_u (0 on pinned inputs), and from it the
    /// cost-to-go gradient p_k = q_x + Q_xu k_ff, into `pvec` (not for stage 0: Δx₀ = 0).
    #[inline(always)]
    fn feedforward(&self, d: Dims, k: usize, ff: &mut Feedforward, sc: &mut BackwardScratch) {
        let (nx, nu) = (d.nx, d.nu);
        let kf = &mut ff.kff[k * nu..(k + 1) * nu];
        for i in 0..nu {
            kf[i] = if self.pinned[k * nu + i] {
                0.0
            } else {
                -sc.qwv[nx + i]
            };
        }
        cholesky_solve(nu, &self.quu_l[k * nu * nu..(k + 1) * nu * nu], kf);
        if k == 0 {
            return;
        }
        sc.pvec.copy_from_slice(&sc.qwv[..nx]);
        let qxu = &self.qxu[k * nx * nu..(k + 1) * nx * nu];
        gemv_n(nx, nu, 1.0, qxu, kf, 1.0, &mut sc.pvec);
    }

    /// The forward pass: per stage, the step (Δu, Δλ, Δs, Δx') from Δx and the multipliers
    /// (ν, ζ, η), into `out`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)] // the pass: inputs, scratch, output
    fn forward_pass(
        &self,
        d: Dims,
        p: &MpcProblem,
        pt: &MpcSolution,
        rhs: &Rhs,
        ff: &Feedforward,
        sc: &mut ForwardScratch,
        out: &mut Step,
    ) {
        for k in 0..self.h {
            self.primal_step(d, k, ff, sc, out);
            self.multipliers(d, p, pt, rhs, k, ff, sc, out);
            sc.dx.copy_from_slice(out.dx[k].as_slice());
        }
    }

    /// Stage k's Δu = k_ff + K_fb Δx, then with Δw = [Δx; Δu]: Δλ = K Δw + kλ,
    /// Δs = S Δw + ks and Δx' = G Δw + ā (stage 0: Δx₀ = 0, its Δu columns alone).
    #[inline(always)]
    fn primal_step(
        &self,
        d: Dims,
        k: usize,
        ff: &Feedforward,
        sc: &mut ForwardScratch,
        out: &mut Step,
    ) {
        let (nx, nu, nl) = (d.nx, d.nu, d.nl);
        let nw = nx + nu;
        let w0 = d.w0(k);
        let nq = nw - w0;
        let du = out.du[k].as_mut_slice();
        du.copy_from_slice(&ff.kff[k * nu..(k + 1) * nu]);
        if k > 0 {
            let kfb = &self.kfb[k * nu * nx..(k + 1) * nu * nx];
            gemv_n(nu, nx, 1.0, kfb, &sc.dx, 1.0, du);
        }
        sc.dw[..nx].copy_from_slice(&sc.dx);
        sc.dw[nx..].copy_from_slice(du);
        let dw = &sc.dw[w0..];
        let dlam = out.dlam[k].as_mut_slice();
        dlam.copy_from_slice(&ff.klam[k * nl..(k + 1) * nl]);
        let kmat = &self.k[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        gemv_n(nl, nq, 1.0, kmat, dw, 1.0, dlam);
        let ds = out.ds[k].as_mut_slice();
        ds.copy_from_slice(&ff.ks[k * nl..(k + 1) * nl]);
        let smat = &self.s[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        gemv_n(nl, nq, 1.0, smat, dw, 1.0, ds);
        let dxn = out.dx[k].as_mut_slice();
        dxn.copy_from_slice(&ff.abar[k * nx..(k + 1) * nx]);
        let g = &self.g[k * nx * nw + w0 * nx..(k + 1) * nx * nw];
        gemv_n(nx, nq, 1.0, g, dw, 1.0, dxn);
    }

    /// Stage k's multipliers: ν_k = P_{k+1} Δx_{k+1} + p_{k+1}; s-stationarity
    /// η = Z Δλ + g_s + λ∘ζ⁺, with ζ⁺ from λ-stationarity
    /// Mᵀζ⁺ = −(Z Δs + g_λ + Cᵀν + Fᵀ(Z Δλ + g_s)).
    #[allow(clippy::too_many_arguments)] // one stage of the pass: inputs, scratch, output
    #[inline(always)]
    fn multipliers(
        &self,
        d: Dims,
        p: &MpcProblem,
        pt: &MpcSolution,
        rhs: &Rhs,
        k: usize,
        ff: &Feedforward,
        sc: &mut ForwardScratch,
        out: &mut Step,
    ) {
        let (nx, nl) = (d.nx, d.nl);
        let (fm, cm) = (p.lcs.f.as_slice(), p.lcs.c.as_slice());
        let (lam, zeta) = (&pt.lam[k], &pt.zeta[k]);
        let minv = &self.minv[k * nl * nl..(k + 1) * nl * nl];
        let (dlam, ds, dxn) = (&out.dlam[k], &out.ds[k], &out.dx[k]);
        let nu_k = out.nu[k].as_mut_slice();
        nu_k.copy_from_slice(&ff.p_vecs[k * nx..(k + 1) * nx]);
        let pm = &self.p_mats[k * nx * nx..(k + 1) * nx * nx];
        gemv_n(nx, nx, 1.0, pm, dxn.as_slice(), 1.0, nu_k);
        for i in 0..nl {
            sc.zdl_gs[i] = zeta[i] * dlam[i] + rhs_at(&rhs.g_s, k, i);
            sc.rhs_z[i] = zeta[i] * ds[i] + rhs_at(&rhs.g_lam, k, i);
        }
        gemv_t(nx, nl, 1.0, cm, nu_k, 1.0, &mut sc.rhs_z);
        gemv_t(nl, nl, 1.0, fm, &sc.zdl_gs, 1.0, &mut sc.rhs_z);
        let zn = out.zeta[k].as_mut_slice();
        gemv_t(nl, nl, -1.0, minv, &sc.rhs_z, 0.0, zn);
        let en = out.eta[k].as_mut_slice();
        for i in 0..nl {
            en[i] = sc.zdl_gs[i] + lam[i] * zn[i];
        }
    }
}

/// Component i of stage k of an optional right-hand-side block (0 when absent).
fn rhs_at(v: &Option<&[DVector<f64>]>, k: usize, i: usize) -> f64 {
    v.map_or(0.0, |v| v[k][i])
}

/// The buffers of one [`KktFactor::solve_into`]: both passes' scratch and what the backward
/// pass leaves the forward one.
#[derive(Default)]
struct SolveBuffers {
    ff: Feedforward,
    back: BackwardScratch,
    fwd: ForwardScratch,
}

impl SolveBuffers {
    fn new(h: usize, nx: usize, nu: usize, nl: usize) -> Self {
        Self {
            ff: Feedforward {
                klam: vec![0.0; h * nl],
                ks: vec![0.0; h * nl],
                abar: vec![0.0; h * nx],
                kff: vec![0.0; h * nu],
                p_vecs: vec![0.0; h * nx],
            },
            back: BackwardScratch {
                pvec: vec![0.0; nx],
                t_l: vec![0.0; nl],
                glh: vec![0.0; nl],
                gsh: vec![0.0; nl],
                qwv: vec![0.0; nx + nu],
                t_x: vec![0.0; nx],
            },
            fwd: ForwardScratch {
                dx: vec![0.0; nx],
                dw: vec![0.0; nx + nu],
                zdl_gs: vec![0.0; nl],
                rhs_z: vec![0.0; nl],
            },
        }
    }

    /// Every value 0, as new (Δx_0 = 0 starts the forward pass).
    fn reset(&mut self) {
        let f = &mut self.ff;
        let (b, w) = (&mut self.back, &mut self.fwd);
        for v in [
            &mut f.klam,
            &mut f.ks,
            &mut f.abar,
            &mut f.kff,
            &mut f.p_vecs,
            &mut b.pvec,
            &mut b.t_l,
            &mut b.glh,
            &mut b.gsh,
            &mut b.qwv,
            &mut b.t_x,
            &mut w.dx,
            &mut w.dw,
            &mut w.zdl_gs,
            &mut w.rhs_z,
        ] {
            v.fill(0.0);
        }
    }
}

/// What the backward pass of [`KktFactor::solve_into`] leaves the forward pass, per stage
/// (stage k's block at offset k × its size).
#[derive(Default)]
struct Feedforward {
    /// kλ and ks (nl each).
    klam: Vec<f64>,
    ks: Vec<f64>,
    /// ā (nx).
    abar: Vec<f64>,
    /// The feedforward of Δu (nu).
    kff: Vec<f64>,
    /// p_{k+1}, the cost-to-go gradient in Δx_{k+1} (nx).
    p_vecs: Vec<f64>,
}

/// Scratch of the backward pass of [`KktFactor::solve_into`].
#[derive(Default)]
struct BackwardScratch {
    /// The cost-to-go gradient of the stage after the current one (nx).
    pvec: Vec<f64>,
    t_l: Vec<f64>,
    glh: Vec<f64>,
    gsh: Vec<f64>,
    /// The stage's linear term in (Δx, Δu) (nw).
    qwv: Vec<f64>,
    t_x: Vec<f64>,
}

/// Scratch of the forward pass of [`KktFactor::solve_into`].
#[derive(Default)]
struct ForwardScratch {
    /// Δx of the current stage (nx).
    dx: Vec<f64>,
    /// [Δx; Δu] (nw).
    dw: Vec<f64>,
    zdl_gs: Vec<f64>,
    rhs_z: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::instances::random_problem;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};

    /// The Riccati solve against a dense LU solve of the full KKT system
    /// [W Jᵀ; J 0][Δz; y⁺] = −[g; r], at a random primal-dual point: at sizes of no task
    /// and at TriFinger's, whose loops the factorisation compiles with constant sizes.
    #[test]
    fn riccati_step_matches_dense_kkt_solve() {
        riccati_against_dense(3, 4, 3, 2);
        riccati_against_dense(5, 9, 6, 5);
    }

    fn riccati_against_dense(h: usize, nx: usize, nu: usize, nl: usize) {
        let dims = lcs::LcsDims { nx, nu, nl };
        let (_, p) = random_problem(dims, h, 1.0, 0.3, 11);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut rv =
            |n: usize, lo: f64, hi: f64| DVector::from_fn(n, |_, _| rng.random_range(lo..hi));
        let mut pt = crate::native::cold_start(&p, 0.1, 0.1);
        for k in 0..h {
            pt.lam[k] = rv(nl, 0.1, 1.0);
            pt.s[k] = rv(nl, 0.1, 1.0);
            pt.zeta[k] = rv(nl, -0.2, 0.2);
        }
        let sigma: Vec<_> = (0..h).map(|_| rv(nu, 0.0, 2.0)).collect();
        let pinned: Vec<Vec<bool>> = (0..h)
            .map(|k| (0..nu).map(|i| k == 1 && i == 0).collect())
            .collect();
        let blocks = |n: usize,
                      rv: &mut dyn FnMut(usize, f64, f64) -> DVector<f64>|
         -> Vec<DVector<f64>> { (0..h).map(|_| rv(n, -1.0, 1.0)).collect() };
        let (g_u, g_x) = (blocks(nu, &mut rv), blocks(nx, &mut rv));
        let (g_lam, g_s) = (blocks(nl, &mut rv), blocks(nl, &mut rv));
        let (r_dyn, r_sdef, r_comp) = (
            blocks(nx, &mut rv),
            blocks(nl, &mut rv),
            blocks(nl, &mut rv),
        );
        let rhs = Rhs {
            g_u: &g_u,
            g_x: &g_x,
            g_lam: Some(&g_lam),
            g_s: Some(&g_s),
            r_dyn: Some(&r_dyn),
            r_sdef: Some(&r_sdef),
            r_comp: Some(&r_comp),
        };
        let extras = HessianExtras {
            sigma_u: Some(&sigma),
            delta_u: 0.3,
            pinned: Some(&pinned),
        };
        let step = KktFactor::new(&p, &pt, &extras)
            .unwrap()
            .solve(&p, &pt, &rhs);

        // Dense assembly: per stage z = [u, λ, s, x_{k+1}], y = [ν, η, ζ], plus one row per
        // pinned input (Δu_i = 0).
        let ns = nu + 2 * nl + nx;
        let mc = nx + 2 * nl;
        let n_pin = pinned.iter().flatten().filter(|&&b| b).count();
        let (n, m) = (h * ns, h * mc + n_pin);
        let mut kmat = DMatrix::<f64>::zeros(n + m, n + m);
        let mut b = DVector::<f64>::zeros(n + m);
        let (iu, il, is, ix) = (
            |k: usize| k * ns,
            |k: usize| k * ns + nu,
            |k: usize| k * ns + nu + nl,
            |k: usize| (k - 1) * ns + nu + 2 * nl,
        );
        let l = &p.lcs;
        let put_j = |kmat: &mut DMatrix<f64>, r: usize, c: usize, v: f64| {
            kmat[(n + r, c)] += v;
            kmat[(c, n + r)] += v;
        };
        let mut pin_row = h * mc;
        for k in 0..h {
            for i in 0..nu {
                for j in 0..nu {
                    kmat[(iu(k) + i, iu(k) + j)] += 2.0 * p.cost.r[(i, j)];
                }
                kmat[(iu(k) + i, iu(k) + i)] += sigma[k][i] + 0.3;
                b[iu(k) + i] = -rhs.g_u[k][i];
                if pinned[k][i] {
                    put_j(&mut kmat, pin_row, iu(k) + i, 1.0);
                    pin_row += 1;
                }
            }
            let w = if k + 1 == h { &p.cost.q_f } else { &p.cost.q };
            for i in 0..nx {
                for j in 0..nx {
                    kmat[(ix(k + 1) + i, ix(k + 1) + j)] += 2.0 * w[(i, j)];
                }
                b[ix(k + 1) + i] = -rhs.g_x[k][i];
            }
            for i in 0..nl {
                kmat[(il(k) + i, is(k) + i)] += pt.zeta[k][i];
                kmat[(is(k) + i, il(k) + i)] += pt.zeta[k][i];
                b[il(k) + i] = -rhs.g_lam.as_ref().unwrap()[k][i];
                b[is(k) + i] = -rhs.g_s.as_ref().unwrap()[k][i];
            }
            let r0 = k * mc;
            for i in 0..nx {
                if k >= 1 {
                    for j in 0..nx {
                        put_j(&mut kmat, r0 + i, ix(k) + j, l.a[(i, j)]);
                    }
                }
                for j in 0..nu {
                    put_j(&mut kmat, r0 + i, iu(k) + j, l.b[(i, j)]);
                }
                for j in 0..nl {
                    put_j(&mut kmat, r0 + i, il(k) + j, l.c[(i, j)]);
                }
                put_j(&mut kmat, r0 + i, ix(k + 1) + i, -1.0);
                b[n + r0 + i] = -rhs.r_dyn.as_ref().unwrap()[k][i];
            }
            for i in 0..nl {
                let r = r0 + nx + i;
                if k >= 1 {
                    for j in 0..nx {
                        put_j(&mut kmat, r, ix(k) + j, l.dd[(i, j)]);
                    }
                }
                for j in 0..nu {
                    put_j(&mut kmat, r, iu(k) + j, l.e[(i, j)]);
                }
                for j in 0..nl {
                    put_j(&mut kmat, r, il(k) + j, l.f[(i, j)]);
                }
                put_j(&mut kmat, r, is(k) + i, -1.0);
                b[n + r] = -rhs.r_sdef.as_ref().unwrap()[k][i];
                let rc = r0 + nx + nl + i;
                put_j(&mut kmat, rc, il(k) + i, pt.s[k][i]);
                put_j(&mut kmat, rc, is(k) + i, pt.lam[k][i]);
                b[n + rc] = -rhs.r_comp.as_ref().unwrap()[k][i];
            }
        }
        // Pinned inputs: the dense system's own u-stationarity rows are absorbed by the
        // pin multipliers, exactly what the Riccati pass does.
        let sol = kmat.lu().solve(&b).expect("nonsingular KKT");
        let close = |a: &DVector<f64>, b: &[f64], what: &str| {
            for i in 0..a.len() {
                assert!(
                    (a[i] - b[i]).abs() < 1e-9 * (1.0 + b[i].abs()),
                    "{what}[{i}]: {} vs {}",
                    a[i],
                    b[i]
                );
            }
        };
        for k in 0..h {
            close(&step.du[k], &sol.as_slice()[iu(k)..iu(k) + nu], "Δu");
            close(&step.dlam[k], &sol.as_slice()[il(k)..il(k) + nl], "Δλ");
            close(&step.ds[k], &sol.as_slice()[is(k)..is(k) + nl], "Δs");
            close(
                &step.dx[k],
                &sol.as_slice()[ix(k + 1)..ix(k + 1) + nx],
                "Δx",
            );
            let y = &sol.as_slice()[n + k * mc..];
            close(&step.nu[k], &y[..nx], "ν");
            close(&step.eta[k], &y[nx..nx + nl], "η");
            close(&step.zeta[k], &y[nx + nl..mc], "ζ");
        }
    }
}
