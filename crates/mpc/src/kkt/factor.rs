//! The Riccati factorisation of the KKT matrix at a point: per stage (backwards), M⁻¹, the
//! contact gains K, S and the dynamics G, the reduced Hessian in (Δx, Δu), the pinned inputs,
//! the Cholesky factor of Q_uu, the feedback and the cost-to-go Hessian P_k.

use nalgebra::DVector;

use super::solve::SolveBuffers;
use crate::dense::{cholesky, cholesky_solve, gemm_nn, gemm_tn_upper, invert, mirror_upper, Mnk};
use crate::problem::{MpcProblem, MpcSolution};

/// The Hessian data of W beyond the cost: Σ_k (diagonal on u, from the bound barrier), a
/// regularisation δ on u, and components of u pinned to zero change (active bounds).
pub(crate) struct HessianExtras<'a> {
    pub sigma_u: Option<&'a [DVector<f64>]>,
    pub delta_u: f64,
    pub pinned: Option<&'a [Vec<bool>]>,
}

/// The Riccati factorisation of the KKT matrix at a point (λ, s, ζ): per stage, column-major
/// blocks in flat buffers (stage k's block at offset k × its size), refilled in place by
/// [`KktFactor::refactor`] at every Newton step.
pub(crate) struct KktFactor {
    pub(super) h: usize,
    pub(super) nx: usize,
    pub(super) nu: usize,
    pub(super) nl: usize,
    /// M⁻¹, M = diag(s) + diag(λ) F (nl × nl).
    pub(super) minv: Vec<f64>,
    /// Δλ = K [Δx; Δu] + kλ and Δs = S [Δx; Δu] + ks (nl × nw each).
    pub(super) k: Vec<f64>,
    pub(super) s: Vec<f64>,
    /// G = [Ā  B̄] (nx × nw).
    pub(super) g: Vec<f64>,
    /// Q_xu (nx × nu), the Cholesky factor of Q_uu (nu × nu), the feedback −Q_uu⁻¹Q_ux
    /// (nu × nx), after pinning.
    pub(super) qxu: Vec<f64>,
    pub(super) quu_l: Vec<f64>,
    pub(super) kfb: Vec<f64>,
    pub(super) pinned: Vec<bool>,
    /// P_1..P_H at index 0..H−1 (P_k: cost-to-go Hessian in Δx_k; nx × nx).
    pub(super) p_mats: Vec<f64>,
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
    pub(super) bufs: SolveBuffers,
}

/// The stage sizes (nx, nu, nλ) of a factorisation, passed to its stages so that a caller can
/// make them constants.
#[derive(Clone, Copy)]
pub(super) struct Dims {
    pub(super) nx: usize,
    pub(super) nu: usize,
    pub(super) nl: usize,
}

impl Dims {
    #[inline(always)]
    pub(super) fn new(nx: usize, nu: usize, nl: usize) -> Self {
        Self { nx, nu, nl }
    }

    /// The first of stage k's columns in w = (Δx, Δu) that a solve uses: Δx₀ = 0 (x₀ is
    /// given), so stage 0 needs only its Δu columns (its x-columns of K, S, G, the x-block of
    /// its Hessian, its feedback and P₀ are never formed).
    #[inline(always)]
    pub(super) fn w0(self, k: usize) -> usize {
        if k == 0 {
            self.nx
        } else {
            0
        }
    }

    /// The side nq of stage k's Hessian in `qw` (its columns w0..) and the offset xo of its
    /// Δu block there: (nw, nx) for k > 0, (nu, 0) for stage 0.
    #[inline(always)]
    pub(super) fn qw_layout(self, k: usize) -> (usize, usize) {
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
        gemm_nn(
            Mnk(nl, nq, nl),
            -1.0,
            minv,
            &self.lam_de[w0 * nl..],
            0.0,
            kmat,
        );
        let smat = &mut self.s[k * nl * nw + w0 * nl..(k + 1) * nl * nw];
        smat.copy_from_slice(&self.de[w0 * nl..]);
        gemm_nn(Mnk(nl, nq, nl), 1.0, fm, kmat, 1.0, smat);
        let g = &mut self.g[k * nx * nw + w0 * nx..(k + 1) * nx * nw];
        g.copy_from_slice(&self.ab[w0 * nx..]);
        gemm_nn(Mnk(nx, nq, nl), 1.0, cm, kmat, 1.0, g);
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
        gemm_nn(Mnk(nx, nq, nx), 1.0, &self.pk, g, 0.0, &mut self.pg);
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
        gemm_nn(Mnk(nx, nx, nu), 1.0, qxu, kfb, 1.0, &mut self.pk);
        for j in 0..nx {
            for i in 0..j {
                let v = 0.5 * (self.pk[j * nx + i] + self.pk[i * nx + j]);
                self.pk[j * nx + i] = v;
                self.pk[i * nx + j] = v;
            }
        }
    }
}
