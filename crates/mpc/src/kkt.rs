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

use nalgebra::{DMatrix, DVector};
use std::ops::AddAssign;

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
pub(crate) struct Constraints {
    pub dyn_: Vec<DVector<f64>>,
    pub sdef: Vec<DVector<f64>>,
    pub comp: Vec<DVector<f64>>,
}

impl Constraints {
    /// The same constraints with the complementarity target lowered by `d` (λ∘s − (τ − d)).
    pub fn shift_comp(&self, d: f64) -> Constraints {
        Constraints {
            dyn_: self.dyn_.clone(),
            sdef: self.sdef.clone(),
            comp: self.comp.iter().map(|c| c.add_scalar(d)).collect(),
        }
    }
    pub fn norm1(&self) -> f64 {
        let n = |v: &Vec<DVector<f64>>| v.iter().map(|e| e.lp_norm(1)).sum::<f64>();
        n(&self.dyn_) + n(&self.sdef) + n(&self.comp)
    }
    pub fn amax(&self) -> f64 {
        let n = |v: &Vec<DVector<f64>>| v.iter().map(|e| e.amax()).fold(0.0, f64::max);
        n(&self.dyn_).max(n(&self.sdef)).max(n(&self.comp))
    }
}

/// ∇_z L at `pt` (with the bound duals z_lo, z_hi).
pub(crate) fn stationarity(p: &MpcProblem, pt: &MpcSolution) -> Stationarity {
    let l = &p.lcs;
    let c = &p.cost;
    let h = p.horizon;
    let mut out = Stationarity {
        u: Vec::with_capacity(h),
        lam: Vec::with_capacity(h),
        s: Vec::with_capacity(h),
        x: Vec::with_capacity(h),
    };
    for k in 0..h {
        let (nu, eta, zeta) = (&pt.nu[k], &pt.eta[k], &pt.zeta[k]);
        out.u.push(
            2.0 * &c.r * &pt.u[k] + l.b.tr_mul(nu) + l.e.tr_mul(eta) - &pt.z_lo[k] + &pt.z_hi[k],
        );
        out.lam
            .push(l.c.tr_mul(nu) + l.f.tr_mul(eta) + zeta.component_mul(&pt.s[k]));
        out.s.push(zeta.component_mul(&pt.lam[k]) - eta);
    }
    for k in 1..=h {
        let e = &pt.x[k] - &c.x_ref;
        let mut r = if k == h {
            2.0 * &c.q_f * e
        } else {
            2.0 * &c.q * e
        };
        if k < h {
            r += l.a.tr_mul(&pt.nu[k]) + l.dd.tr_mul(&pt.eta[k]);
        }
        r -= &pt.nu[k - 1];
        out.x.push(r);
    }
    out
}

/// Constraint values at `pt`, with complementarity target λ∘s = τ.
pub(crate) fn constraints(p: &MpcProblem, pt: &MpcSolution, tau: f64) -> Constraints {
    let l = &p.lcs;
    let h = p.horizon;
    let mut out = Constraints {
        dyn_: Vec::with_capacity(h),
        sdef: Vec::with_capacity(h),
        comp: Vec::with_capacity(h),
    };
    for k in 0..h {
        out.dyn_
            .push(l.step_with(&pt.x[k], &pt.u[k], &pt.lam[k]) - &pt.x[k + 1]);
        out.sdef
            .push(l.lcp_offset(&pt.x[k], &pt.u[k]) + &l.f * &pt.lam[k] - &pt.s[k]);
        out.comp
            .push(pt.lam[k].component_mul(&pt.s[k]).add_scalar(-tau));
    }
    out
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
pub(crate) struct Rhs {
    pub g_u: Vec<DVector<f64>>,
    /// Gradient on x_1..x_H at index 0..H−1.
    pub g_x: Vec<DVector<f64>>,
    pub g_lam: Option<Vec<DVector<f64>>>,
    pub g_s: Option<Vec<DVector<f64>>>,
    pub r_dyn: Option<Vec<DVector<f64>>>,
    pub r_sdef: Option<Vec<DVector<f64>>>,
    pub r_comp: Option<Vec<DVector<f64>>>,
}

/// A solution of the QP: the step and the new multipliers.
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

struct StageFactor {
    minv: DMatrix<f64>,
    /// Δλ = K [Δx; Δu] + kλ and Δs = S [Δx; Δu] + ks.
    k: DMatrix<f64>,
    s: DMatrix<f64>,
    /// G = [Ā  B̄].
    g: DMatrix<f64>,
    /// Q_w = H_w + GᵀPG (after pinning), and the Cholesky factor of its u-block.
    qxu: DMatrix<f64>,
    quu_chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    kfb: DMatrix<f64>,
    pinned: Vec<bool>,
}

/// The Riccati factorisation of the KKT matrix at a point (λ, s, ζ).
pub(crate) struct KktFactor {
    stages: Vec<StageFactor>,
    /// P_1..P_H at index 0..H−1 (P_k: cost-to-go Hessian in Δx_k).
    p_mats: Vec<DMatrix<f64>>,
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
        let l = &p.lcs;
        let c = &p.cost;
        let (h, nx, nu) = (p.horizon, p.nx(), p.nu());
        let nw = nx + nu;
        let mut stages: Vec<Option<StageFactor>> = (0..h).map(|_| None).collect();
        let mut p_mats = vec![DMatrix::zeros(0, 0); h];
        let mut pk = 2.0 * &c.q_f;
        // Stage-independent blocks: [D E], [A B], blockdiag(2Q, 2R).
        let mut de = DMatrix::zeros(l.dd.nrows(), nw);
        de.columns_mut(0, nx).copy_from(&l.dd);
        de.columns_mut(nx, nu).copy_from(&l.e);
        let mut ab = DMatrix::zeros(nx, nw);
        ab.columns_mut(0, nx).copy_from(&l.a);
        ab.columns_mut(nx, nu).copy_from(&l.b);
        let mut hw0 = DMatrix::zeros(nw, nw);
        hw0.view_mut((0, 0), (nx, nx)).copy_from(&(2.0 * &c.q));
        hw0.view_mut((nx, nx), (nu, nu)).copy_from(&(2.0 * &c.r));
        for k in (0..h).rev() {
            p_mats[k] = pk.clone();
            let (lam, s, zeta) = (&pt.lam[k], &pt.s[k], &pt.zeta[k]);
            // M = diag(s) + diag(λ) F
            let mut m = DMatrix::from_fn(l.f.nrows(), l.f.ncols(), |i, j| lam[i] * l.f[(i, j)]);
            for i in 0..m.nrows() {
                m[(i, i)] += s[i];
            }
            let minv = m.lu().try_inverse().ok_or(FactorError::Singular(k))?;
            // K = −M⁻¹ diag(λ) [D E]
            let lam_de = DMatrix::from_fn(de.nrows(), nw, |i, j| lam[i] * de[(i, j)]);
            let mut kmat = DMatrix::zeros(de.nrows(), nw);
            kmat.gemm(-1.0, &minv, &lam_de, 0.0);
            // S = [D E] + F K
            let mut smat = de.clone();
            smat.gemm(1.0, &l.f, &kmat, 1.0);
            // G = [A B] + C K
            let mut g = ab.clone();
            g.gemm(1.0, &l.c, &kmat, 1.0);
            // H_w = blockdiag(2Q, 2R + Σ + δ) + KᵀZS + SᵀZK + GᵀPG
            let zs = DMatrix::from_fn(smat.nrows(), nw, |i, j| zeta[i] * smat[(i, j)]);
            let mut qw = hw0.clone();
            for i in 0..nu {
                let sig = extras.sigma_u.map_or(0.0, |sg| sg[k][i]);
                qw[(nx + i, nx + i)] += sig + extras.delta_u;
            }
            // (gemm on explicit transposes: nalgebra's gemm_tr is a column-by-column dot loop)
            let kt = kmat.transpose();
            qw.gemm(1.0, &kt, &zs, 1.0);
            let zt = zs.transpose();
            qw.gemm(1.0, &zt, &kmat, 1.0);
            let mut pg = DMatrix::zeros(nx, nw);
            pg.gemm(1.0, &pk, &g, 0.0);
            let gt = g.transpose();
            qw.gemm(1.0, &gt, &pg, 1.0);
            let pinned = extras
                .pinned
                .map_or_else(|| vec![false; nu], |pn| pn[k].clone());
            for (i, &pin) in pinned.iter().enumerate() {
                if pin {
                    qw.row_mut(nx + i).fill(0.0);
                    qw.column_mut(nx + i).fill(0.0);
                    qw[(nx + i, nx + i)] = 1.0;
                }
            }
            let quu = qw.view((nx, nx), (nu, nu)).into_owned();
            let quu_chol = quu.cholesky().ok_or(FactorError::Inertia(k))?;
            let qux = qw.view((nx, 0), (nu, nx)).into_owned();
            let kfb = -quu_chol.solve(&qux);
            let qxu = qux.transpose();
            let mut pnew = qw.view((0, 0), (nx, nx)).into_owned() + &qxu * &kfb;
            pnew = 0.5 * (&pnew + pnew.transpose());
            pk = pnew;
            stages[k] = Some(StageFactor {
                minv,
                k: kmat,
                s: smat,
                g,
                qxu,
                quu_chol,
                kfb,
                pinned,
            });
        }
        Ok(Self {
            stages: stages.into_iter().map(|s| s.expect("filled")).collect(),
            p_mats,
        })
    }

    /// Solves the QP for a right-hand side (one linear pass back, one forward).
    pub fn solve(&self, p: &MpcProblem, pt: &MpcSolution, rhs: &Rhs) -> Step {
        let l = &p.lcs;
        let (h, nx, nu, nl) = (p.horizon, p.nx(), p.nu(), p.nl());
        let zero_l = DVector::zeros(nl);
        let get = |v: &Option<Vec<DVector<f64>>>, k: usize| -> DVector<f64> {
            v.as_ref().map_or_else(|| zero_l.clone(), |v| v[k].clone())
        };
        // Per stage: kλ, ks, ā, the linear terms of Δw.
        let mut klam = Vec::with_capacity(h);
        let mut ks = Vec::with_capacity(h);
        let mut abar = Vec::with_capacity(h);
        let mut kff = vec![DVector::zeros(nu); h];
        let mut pvec = rhs.g_x[h - 1].clone();
        let mut p_vecs = vec![DVector::zeros(0); h];
        for k in (0..h).rev() {
            p_vecs[k] = pvec.clone();
            let st = &self.stages[k];
            let (lam, zeta) = (&pt.lam[k], &pt.zeta[k]);
            let r_s = get(&rhs.r_sdef, k);
            let r_c = get(&rhs.r_comp, k);
            // kλ = −M⁻¹(λ∘r_s + r_c), ks = F kλ + r_s, ā = C kλ + r_dyn
            let kl = -(&st.minv * (lam.component_mul(&r_s) + r_c));
            let ksk = &l.f * &kl + &r_s;
            let mut ab = &l.c * &kl;
            if let Some(rd) = &rhs.r_dyn {
                ab += &rd[k];
            }
            // linear term: [g_x; g_u] + Kᵀ(Z ks + g_λ) + Sᵀ(Z kλ + g_s)
            let glh = zeta.component_mul(&ksk) + get(&rhs.g_lam, k);
            let gsh = zeta.component_mul(&kl) + get(&rhs.g_s, k);
            let mut qw = st.k.tr_mul(&glh) + st.s.tr_mul(&gsh);
            if k > 0 {
                qw.rows_mut(0, nx).add_assign(&rhs.g_x[k - 1]);
            }
            qw.rows_mut(nx, nu).add_assign(&rhs.g_u[k]);
            qw += st.g.tr_mul(&(&self.p_mats[k] * &ab + &pvec));
            let mut qu = qw.rows(nx, nu).into_owned();
            for (i, &pin) in st.pinned.iter().enumerate() {
                if pin {
                    qu[i] = 0.0;
                }
            }
            let kf = -st.quu_chol.solve(&qu);
            pvec = qw.rows(0, nx).into_owned() + &st.qxu * &kf;
            kff[k] = kf;
            klam.push(kl);
            ks.push(ksk);
            abar.push(ab);
        }
        klam.reverse();
        ks.reverse();
        abar.reverse();
        // Forward pass.
        let mut out = Step {
            du: Vec::with_capacity(h),
            dlam: Vec::with_capacity(h),
            ds: Vec::with_capacity(h),
            dx: Vec::with_capacity(h),
            nu: Vec::with_capacity(h),
            eta: Vec::with_capacity(h),
            zeta: Vec::with_capacity(h),
        };
        let mut dx = DVector::zeros(nx);
        let mut dw = DVector::zeros(nx + nu);
        for k in 0..h {
            let st = &self.stages[k];
            let du = &st.kfb * &dx + &kff[k];
            dw.rows_mut(0, nx).copy_from(&dx);
            dw.rows_mut(nx, nu).copy_from(&du);
            let dlam = &st.k * &dw + &klam[k];
            let ds = &st.s * &dw + &ks[k];
            let dx_next = &st.g * &dw + &abar[k];
            // ν_k = P_{k+1} Δx_{k+1} + p_{k+1}
            let nu_k = &self.p_mats[k] * &dx_next + &p_vecs[k];
            let (lam, s, zeta) = (&pt.lam[k], &pt.s[k], &pt.zeta[k]);
            let gs = get(&rhs.g_s, k);
            // s-stationarity: η = Z Δλ + g_s + λ∘ζ⁺; λ-stationarity then gives
            // Mᵀζ⁺ = −(Z Δs + g_λ + Cᵀν + Fᵀ(Z Δλ + g_s))
            let zdl_gs = zeta.component_mul(&dlam) + gs;
            let rhs_z = zeta.component_mul(&ds)
                + get(&rhs.g_lam, k)
                + l.c.tr_mul(&nu_k)
                + l.f.tr_mul(&zdl_gs);
            let zeta_new = -st.minv.tr_mul(&rhs_z);
            let eta_new = zdl_gs + lam.component_mul(&zeta_new);
            let _ = s;
            out.du.push(du);
            out.dlam.push(dlam);
            out.ds.push(ds);
            out.dx.push(dx_next.clone());
            out.nu.push(nu_k);
            out.eta.push(eta_new);
            out.zeta.push(zeta_new);
            dx = dx_next;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::instances::random_problem;
    use rand::{Rng, SeedableRng};

    /// The Riccati solve against a dense LU solve of the full KKT system
    /// [W Jᵀ; J 0][Δz; y⁺] = −[g; r], at a random primal-dual point.
    #[test]
    fn riccati_step_matches_dense_kkt_solve() {
        let dims = lcs::LcsDims {
            nx: 4,
            nu: 3,
            nl: 2,
        };
        let (h, nx, nu, nl) = (3, 4, 3, 2);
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
        let rhs = Rhs {
            g_u: (0..h).map(|_| rv(nu, -1.0, 1.0)).collect(),
            g_x: (0..h).map(|_| rv(nx, -1.0, 1.0)).collect(),
            g_lam: Some((0..h).map(|_| rv(nl, -1.0, 1.0)).collect()),
            g_s: Some((0..h).map(|_| rv(nl, -1.0, 1.0)).collect()),
            r_dyn: Some((0..h).map(|_| rv(nx, -1.0, 1.0)).collect()),
            r_sdef: Some((0..h).map(|_| rv(nl, -1.0, 1.0)).collect()),
            r_comp: Some((0..h).map(|_| rv(nl, -1.0, 1.0)).collect()),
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
