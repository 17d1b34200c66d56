//! The solve of the QP for a right-hand side with a factorisation ([`KktFactor::solve`]): a
//! backward pass over the right-hand side (affine terms, linear term, feedforward of Δu) and a
//! forward pass (the step and the multipliers), stage by stage, in reusable buffers.

use nalgebra::DVector;

use super::factor::{Dims, KktFactor};
use crate::dense::{cholesky_solve, gemv_n, gemv_t};
use crate::problem::{MpcProblem, MpcSolution};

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

/// What every stage of a solve reads besides the factorisation: the problem, the point the
/// factorisation was made at and the right-hand side.
#[derive(Clone, Copy)]
struct SolveInput<'a> {
    p: &'a MpcProblem,
    pt: &'a MpcSolution,
    rhs: &'a Rhs<'a>,
}

impl KktFactor {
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
        let inp = SolveInput { p, pt, rhs };
        // (the sizes constant at TriFinger's, as in `refactor`)
        match (self.nx, self.nu, self.nl) {
            (9, 6, 5) => self.passes(Dims::new(9, 6, 5), inp, bufs, out),
            (nx, nu, nl) => self.passes(Dims::new(nx, nu, nl), inp, bufs, out),
        }
    }

    #[inline(always)]
    fn passes(&self, d: Dims, inp: SolveInput, bufs: &mut SolveBuffers, out: &mut Step) {
        self.backward_pass(d, inp, &mut bufs.ff, &mut bufs.back);
        self.forward_pass(d, inp, &bufs.ff, &mut bufs.fwd, out);
    }

    /// The backward pass over a right-hand side: per stage, the affine terms kλ, ks, ā, the
    /// feedforward of Δu and the cost-to-go gradient p_{k+1}.
    #[inline(always)]
    fn backward_pass(
        &self,
        d: Dims,
        inp: SolveInput,
        ff: &mut Feedforward,
        sc: &mut BackwardScratch,
    ) {
        let (h, nx) = (self.h, d.nx);
        sc.pvec.copy_from_slice(inp.rhs.g_x[h - 1].as_slice());
        for k in (0..h).rev() {
            ff.p_vecs[k * nx..(k + 1) * nx].copy_from_slice(&sc.pvec);
            self.affine_terms(d, inp, k, ff, sc);
            self.linear_term(d, inp, k, ff, sc);
            self.feedforward(d, k, ff, sc);
        }
    }

    /// Stage k's kλ = −M⁻¹(λ∘r_s + r_c), ks = F kλ + r_s and ā = C kλ + r_dyn.
    #[inline(always)]
    fn affine_terms(
        &self,
        d: Dims,
        inp: SolveInput,
        k: usize,
        ff: &mut Feedforward,
        sc: &mut BackwardScratch,
    ) {
        let SolveInput { p, pt, rhs } = inp;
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
        inp: SolveInput,
        k: usize,
        ff: &Feedforward,
        sc: &mut BackwardScratch,
    ) {
        let SolveInput { pt, rhs, .. } = inp;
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
    fn forward_pass(
        &self,
        d: Dims,
        inp: SolveInput,
        ff: &Feedforward,
        sc: &mut ForwardScratch,
        out: &mut Step,
    ) {
        for k in 0..self.h {
            self.primal_step(d, k, ff, sc, out);
            self.multipliers(d, inp, k, ff, sc, out);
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
    #[inline(always)]
    fn multipliers(
        &self,
        d: Dims,
        inp: SolveInput,
        k: usize,
        ff: &Feedforward,
        sc: &mut ForwardScratch,
        out: &mut Step,
    ) {
        let SolveInput { p, pt, rhs } = inp;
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
pub(super) struct SolveBuffers {
    ff: Feedforward,
    back: BackwardScratch,
    fwd: ForwardScratch,
}

impl SolveBuffers {
    pub(super) fn new(h: usize, nx: usize, nu: usize, nl: usize) -> Self {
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
    use crate::kkt::HessianExtras;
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
