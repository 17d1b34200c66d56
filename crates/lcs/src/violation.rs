//! The violation-based loss (paper eq. 2; Jin et al., L4DC 2022) and its gradient.
//!
//! For a transition (x, u, x'), with r₀ = A x + B u + d − x' and q = D x + E u + c:
//!
//! ```text
//! L_vio = min_{λ>=0, φ>=0}  ½‖r₀ + Cλ‖² + (1/ξ)(λᵀφ + (1/(2γ))‖q + Fλ − φ‖²)        (eq. 2)
//!       = min_{z>=0} ½ zᵀ Q z + gᵀ z + k,        z = (λ, φ)
//!   Q = [ CᵀC + FᵀF/(ξγ)   (I − Fᵀ/γ)/ξ ]      g = [ Cᵀr₀ + Fᵀq/(ξγ) ]
//!       [ (I − F/γ)/ξ       I/(ξγ)      ]          [ −q/(ξγ)          ]
//! ```
//!
//! Q depends only on (C, F, ξ, γ), so it is built once per batch. The Schur complement of
//! Q's φφ block is CᵀC + (F + Fᵀ − γI)/ξ, so the inner QP is convex when γ <= σ_min(F + Fᵀ);
//! a larger γ is reported as [`LcsError::NotConvex`]. The QP is solved exactly as the
//! LCP(Q, g) of its KKT conditions by block principal pivoting (Júdice & Pires) with Murty's
//! single-pivot fallback, which is finite for positive definite Q; each step solves the
//! principal system Q_FF z_F = −g_F by Cholesky.
//!
//! The gradient is the envelope theorem's: the partial derivatives of the objective at the
//! minimiser (λ*, φ*), with r = r₀ + Cλ* and v = q + Fλ* − φ*,
//!
//! ```text
//! ∂/∂(A, B, C, d) = r (xᵀ, uᵀ, λ*ᵀ, 1),   ∂/∂(D, E, F, c) = (1/(ξγ)) v (xᵀ, uᵀ, λ*ᵀ, 1)
//! ```
//!
//! then pulled back to Θ through F(G, H) by [`LcsParams::pullback`]. The batch loss is the
//! mean over its transitions. Batches are cut into fixed chunks that rayon evaluates in
//! parallel and that are summed in order, so the result does not depend on the thread count.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use options::Options;

use crate::{Dataset, Lcs, LcsDims, LcsError, LcsGrad, LcsParams};

/// Configuration of violation-loss learning (docs/reference.md §2 defaults: the baseline's
/// settings); each option's doc, default and range declared on its field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "vio")]
pub struct VioConfig {
    /// ξ: weight 1/ξ of the complementarity violation (eq. 2).
    #[option(default = 1e-2, range = "(0.0, 1e6]")]
    pub xi: f64,
    /// γ: the relaxation of eq. 2; the inner QP is convex when γ <= σ_min(F + Fᵀ).
    #[option(default = 1e-1, range = "(0.0, 1e6]")]
    pub gamma: f64,
    /// Adam's initial learning rate.
    #[option(default = 1e-2, range = "(0.0, 10.0]")]
    pub lr: f64,
    /// Learning rate multiplied by this after every step (reset at each training call).
    #[option(default = 0.99, range = "(0.0, 1.0]")]
    pub lr_decay: f64,
    /// Adam's β1.
    #[option(default = 0.9, range = "[0.0, 1.0)")]
    pub beta1: f64,
    /// Adam's β2.
    #[option(default = 0.9, range = "[0.0, 1.0)")]
    pub beta2: f64,
    /// Adam's ε.
    #[option(default = 1e-6, range = "(0.0, 1.0]")]
    pub eps: f64,
    /// Transitions per minibatch.
    #[option(default = 100, range = "[1, 10_000_000]")]
    pub batch_size: usize,
    /// Fraction of the data held out from training (for a held-out loss).
    #[option(default = 0.0, range = "[0.0, 1.0)")]
    pub holdout_fraction: f64,
}

impl VioConfig {
    /// Checks every field's range, naming the offending one (`vio.KEY`).
    pub fn validate(&self) -> Result<(), LcsError> {
        self.check_ranges()
            .map_err(|e| LcsError::Config(e.to_string()))
    }
}

/// Transitions per parallel chunk: fixed, so that sums do not depend on the thread count.
const CHUNK: usize = 64;

/// The solution of one inner problem of eq. 2.
#[derive(Clone, Debug, PartialEq)]
pub struct InnerSolution {
    pub lambda: DVector<f64>,
    pub phi: DVector<f64>,
    /// The inner problem's optimal value: this transition's L_vio.
    pub loss: f64,
    /// Principal pivoting steps taken.
    pub iterations: usize,
}

/// The model's matrices in row-major slices and the batch-constant Hessian Q.
struct Prepared {
    nx: usize,
    nu: usize,
    nl: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
    dd: Vec<f64>,
    e: Vec<f64>,
    f: Vec<f64>,
    lc: Vec<f64>,
    /// Q, 2nλ × 2nλ, row-major.
    q: Vec<f64>,
    /// 1/ξ and 1/(ξγ).
    kx: f64,
    kq: f64,
    gamma: f64,
}

fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    m.transpose().as_slice().to_vec()
}

/// σ_min(F + Fᵀ), the smallest eigenvalue of the symmetric matrix F + Fᵀ.
pub fn sigma_min_sym(f: &DMatrix<f64>) -> f64 {
    (f + f.transpose()).symmetric_eigen().eigenvalues.min()
}

impl Prepared {
    fn new(lcs: &Lcs, cfg: &VioConfig) -> Result<Self, LcsError> {
        cfg.validate()?;
        lcs.validate()?;
        let LcsDims { nx, nu, nl } = lcs.dims();
        let sigma = sigma_min_sym(&lcs.f);
        if cfg.gamma > sigma {
            return Err(LcsError::NotConvex(format!(
                "γ = {} exceeds σ_min(F + Fᵀ) = {sigma:.6e}, so the inner QP of the \
                 violation loss (eq. 2) may be non-convex; lower γ or raise s",
                cfg.gamma
            )));
        }
        let (kx, kq) = (1.0 / cfg.xi, 1.0 / (cfg.xi * cfg.gamma));
        let n = 2 * nl;
        let ctc = lcs.c.transpose() * &lcs.c;
        let ftf = lcs.f.transpose() * &lcs.f;
        let mut q = vec![0.0; n * n];
        for i in 0..nl {
            for j in 0..nl {
                let id = if i == j { 1.0 } else { 0.0 };
                q[i * n + j] = ctc[(i, j)] + kq * ftf[(i, j)];
                // Q_λφ = (I − Fᵀ/γ)/ξ, Q_φλ = (I − F/γ)/ξ, Q_φφ = I/(ξγ).
                q[i * n + nl + j] = kx * id - kq * lcs.f[(j, i)];
                q[(nl + i) * n + j] = kx * id - kq * lcs.f[(i, j)];
                q[(nl + i) * n + nl + j] = kq * id;
            }
        }
        Ok(Self {
            nx,
            nu,
            nl,
            a: row_major(&lcs.a),
            b: row_major(&lcs.b),
            c: row_major(&lcs.c),
            d: lcs.d.as_slice().to_vec(),
            dd: row_major(&lcs.dd),
            e: row_major(&lcs.e),
            f: row_major(&lcs.f),
            lc: lcs.lcp_c.as_slice().to_vec(),
            q,
            kx,
            kq,
            gamma: cfg.gamma,
        })
    }

    /// Width of the gradient accumulator rows: (x, u, λ, 1).
    fn m(&self) -> usize {
        self.nx + self.nu + self.nl + 1
    }
}

/// Scratch space of one chunk, allocated once and reused for every transition.
struct Work {
    r: Vec<f64>,
    v: Vec<f64>,
    qv: Vec<f64>,
    g: Vec<f64>,
    z: Vec<f64>,
    free: Vec<bool>,
    bad: Vec<bool>,
    idx: Vec<usize>,
    l: Vec<f64>,
    y: Vec<f64>,
    row: Vec<f64>,
}

impl Work {
    fn new(p: &Prepared) -> Self {
        let n = 2 * p.nl;
        Self {
            r: vec![0.0; p.nx],
            v: vec![0.0; p.nl],
            qv: vec![0.0; p.nl],
            g: vec![0.0; n],
            z: vec![0.0; n],
            free: vec![false; n],
            bad: vec![false; n],
            idx: Vec::with_capacity(n),
            l: vec![0.0; n * n],
            y: vec![0.0; n],
            row: vec![0.0; p.m()],
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}

/// Exact solution of min ½zᵀQz + gᵀz s.t. z >= 0 for positive definite Q (row-major n×n),
/// i.e. of LCP(Q, g), by block principal pivoting with Murty's fallback. Writes z into
/// `w.z`; returns the number of principal systems solved.
fn solve_bound_qp(q: &[f64], n: usize, w: &mut Work) -> Result<usize, LcsError> {
    const P_BAR: usize = 3;
    let g = &w.g;
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    w.free.iter_mut().for_each(|f| *f = false);
    let (mut best_ninf, mut p) = (n + 1, P_BAR);
    let max_iter = 50 + 10 * n;
    for it in 1..=max_iter {
        // z_F = −Q_FF⁻¹ g_F by Cholesky; z_G = 0.
        w.idx.clear();
        w.idx.extend((0..n).filter(|&i| w.free[i]));
        let k = w.idx.len();
        for a in 0..k {
            let ia = w.idx[a];
            for b in 0..=a {
                let mut s = q[ia * n + w.idx[b]];
                for t in 0..b {
                    s -= w.l[a * n + t] * w.l[b * n + t];
                }
                if a == b {
                    if s.is_nan() || s <= 0.0 {
                        return Err(LcsError::NotConvex(format!(
                            "the inner QP's Hessian is not positive definite (pivot {s:e} \
                             on a {k}x{k} principal block)"
                        )));
                    }
                    w.l[a * n + a] = s.sqrt();
                } else {
                    w.l[a * n + b] = s / w.l[b * n + b];
                }
            }
        }
        for a in 0..k {
            let mut s = -g[w.idx[a]];
            for t in 0..a {
                s -= w.l[a * n + t] * w.y[t];
            }
            w.y[a] = s / w.l[a * n + a];
        }
        for a in (0..k).rev() {
            let mut s = w.y[a];
            for t in a + 1..k {
                s -= w.l[t * n + a] * w.y[t];
            }
            w.y[a] = s / w.l[a * n + a];
        }
        w.z.iter_mut().for_each(|v| *v = 0.0);
        let mut zmax = 0.0f64;
        for a in 0..k {
            w.z[w.idx[a]] = w.y[a];
            zmax = zmax.max(w.y[a].abs());
        }
        // Infeasible: free z_i < 0 or fixed w_i = (Q z + g)_i < 0.
        let (tol_z, tol_w) = (1e-13 * zmax, 1e-13 * (gmax + 1e-300));
        let (mut ninf, mut last) = (0, 0);
        for i in 0..n {
            w.bad[i] = if w.free[i] {
                w.z[i] < -tol_z
            } else {
                let mut wi = g[i];
                for &j in &w.idx {
                    wi += q[i * n + j] * w.z[j];
                }
                wi < -tol_w
            };
            if w.bad[i] {
                ninf += 1;
                last = i;
            }
        }
        if ninf == 0 {
            w.z.iter_mut().for_each(|v| *v = v.max(0.0));
            return Ok(it);
        }
        // Júdice–Pires: flip every infeasible index while the count of infeasibilities
        // keeps falling (or for P_BAR more tries), else only the largest one (Murty).
        let flip_all = if ninf < best_ninf {
            best_ninf = ninf;
            p = P_BAR;
            true
        } else if p > 0 {
            p -= 1;
            true
        } else {
            false
        };
        if flip_all {
            for i in 0..n {
                if w.bad[i] {
                    w.free[i] = !w.free[i];
                }
            }
        } else {
            w.free[last] = !w.free[last];
        }
    }
    Err(LcsError::Lcp(format!(
        "principal pivoting for the inner QP did not finish in {max_iter} steps (n = {n})"
    )))
}

/// Solves the inner problem of one transition and, if `acc` is given, adds the objective's
/// partials (rows r·(x,u,λ,1) then (1/(ξγ)) v·(x,u,λ,1)) to it. Returns (loss, iterations);
/// λ, φ are left in `w.z`.
fn transition(
    p: &Prepared,
    x: &[f64],
    u: &[f64],
    xn: &[f64],
    w: &mut Work,
    acc: Option<&mut [f64]>,
) -> Result<(f64, usize), LcsError> {
    let (nx, nu, nl) = (p.nx, p.nu, p.nl);
    // r₀ = A x + B u + d − x'; q = D x + E u + c.
    for i in 0..nx {
        w.r[i] = dot(&p.a[i * nx..(i + 1) * nx], x) + dot(&p.b[i * nu..(i + 1) * nu], u) + p.d[i]
            - xn[i];
    }
    for i in 0..nl {
        w.qv[i] =
            dot(&p.dd[i * nx..(i + 1) * nx], x) + dot(&p.e[i * nu..(i + 1) * nu], u) + p.lc[i];
    }
    // g = (Cᵀ r₀ + Fᵀ q/(ξγ), −q/(ξγ)).
    for j in 0..nl {
        let mut s = 0.0;
        for i in 0..nx {
            s += p.c[i * nl + j] * w.r[i];
        }
        let mut t = 0.0;
        for i in 0..nl {
            t += p.f[i * nl + j] * w.qv[i];
        }
        w.g[j] = s + p.kq * t;
        w.g[nl + j] = -p.kq * w.qv[j];
    }
    let iters = solve_bound_qp(&p.q, 2 * nl, w)?;
    let (lam, phi) = w.z.split_at(nl);
    // r = r₀ + C λ; v = q + F λ − φ; the objective of eq. 2 at the minimiser.
    for i in 0..nx {
        w.r[i] += dot(&p.c[i * nl..(i + 1) * nl], lam);
    }
    for i in 0..nl {
        w.v[i] = w.qv[i] + dot(&p.f[i * nl..(i + 1) * nl], lam) - phi[i];
    }
    let loss = 0.5 * dot(&w.r, &w.r) + p.kx * (dot(lam, phi) + 0.5 / p.gamma * dot(&w.v, &w.v));
    if let Some(acc) = acc {
        let m = p.m();
        w.row[..nx].copy_from_slice(x);
        w.row[nx..nx + nu].copy_from_slice(u);
        w.row[nx + nu..nx + nu + nl].copy_from_slice(lam);
        w.row[m - 1] = 1.0;
        for i in 0..nx {
            let ri = w.r[i];
            let dst = &mut acc[i * m..(i + 1) * m];
            for (a, y) in dst.iter_mut().zip(&w.row) {
                *a += ri * y;
            }
        }
        for i in 0..nl {
            let vi = p.kq * w.v[i];
            let dst = &mut acc[(nx + i) * m..(nx + i + 1) * m];
            for (a, y) in dst.iter_mut().zip(&w.row) {
                *a += vi * y;
            }
        }
    }
    Ok((loss, iters))
}

/// The accumulator (rows of (x, u, λ, 1)-partials) as an [`LcsGrad`], scaled by `k`.
fn acc_to_grad(p: &Prepared, acc: &[f64], k: f64) -> LcsGrad {
    let (nx, nu, nl, m) = (p.nx, p.nu, p.nl, p.m());
    let at = |i: usize, j: usize| k * acc[i * m + j];
    LcsGrad {
        a: DMatrix::from_fn(nx, nx, at),
        b: DMatrix::from_fn(nx, nu, |i, j| at(i, nx + j)),
        c: DMatrix::from_fn(nx, nl, |i, j| at(i, nx + nu + j)),
        d: DVector::from_fn(nx, |i, _| at(i, m - 1)),
        dd: DMatrix::from_fn(nl, nx, |i, j| at(nx + i, j)),
        e: DMatrix::from_fn(nl, nu, |i, j| at(nx + i, nx + j)),
        f: DMatrix::from_fn(nl, nl, |i, j| at(nx + i, nx + nu + j)),
        lcp_c: DVector::from_fn(nl, |i, _| at(nx + i, m - 1)),
    }
}

/// Mean violation loss over `data[indices]` (all of `data` if `None`) and, if `with_grad`,
/// its gradient with respect to the assembled LCS matrices.
fn batch(
    lcs: &Lcs,
    data: &Dataset,
    indices: Option<&[usize]>,
    cfg: &VioConfig,
    with_grad: bool,
) -> Result<(f64, Option<LcsGrad>), LcsError> {
    let p = Prepared::new(lcs, cfg)?;
    data.check_dims(lcs.dims())?;
    let all: Vec<usize>;
    let idx = match indices {
        Some(i) => i,
        None => {
            all = (0..data.len()).collect();
            &all
        }
    };
    if idx.is_empty() {
        return Err(LcsError::Dimension("the batch has no transitions".into()));
    }
    if let Some(&k) = idx.iter().find(|&&k| k >= data.len()) {
        return Err(LcsError::Dimension(format!(
            "transition index {k} out of range for {} transitions",
            data.len()
        )));
    }
    let acc_len = if with_grad { (p.nx + p.nl) * p.m() } else { 0 };
    let parts: Vec<Result<(f64, Vec<f64>), LcsError>> = idx
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut w = Work::new(&p);
            let mut acc = vec![0.0; acc_len];
            let mut loss = 0.0;
            for &k in chunk {
                let a = if with_grad { Some(&mut acc[..]) } else { None };
                loss += transition(&p, data.x(k), data.u(k), data.x_next(k), &mut w, a)
                    .map_err(|e| match e {
                        LcsError::Lcp(m) => LcsError::Lcp(format!("transition {k}: {m}")),
                        other => other,
                    })?
                    .0;
            }
            Ok((loss, acc))
        })
        .collect();
    // Ordered reduction: identical for every thread count.
    let mut loss = 0.0;
    let mut acc = vec![0.0; acc_len];
    for part in parts {
        let (l, a) = part?;
        loss += l;
        for (s, v) in acc.iter_mut().zip(&a) {
            *s += v;
        }
    }
    let inv_n = 1.0 / idx.len() as f64;
    let grad = with_grad.then(|| acc_to_grad(&p, &acc, inv_n));
    Ok((loss * inv_n, grad))
}

/// Mean violation loss (eq. 2) of an assembled LCS over `data[indices]` (all if `None`) and its
/// gradient with respect to the assembled matrices (A, B, C, d, D, E, F, c).
pub fn lcs_violation_loss_and_grad(
    lcs: &Lcs,
    data: &Dataset,
    indices: Option<&[usize]>,
    cfg: &VioConfig,
) -> Result<(f64, LcsGrad), LcsError> {
    let (l, g) = batch(lcs, data, indices, cfg, true)?;
    Ok((l, g.expect("requested")))
}

/// Mean violation loss (eq. 2) over `data[indices]` (all if `None`) and dL/dΘ (layout of
/// [`LcsParams::theta`]).
pub fn violation_loss_and_grad_subset(
    params: &LcsParams,
    data: &Dataset,
    indices: Option<&[usize]>,
    cfg: &VioConfig,
) -> Result<(f64, Vec<f64>), LcsError> {
    let (l, g) = lcs_violation_loss_and_grad(&params.to_lcs(), data, indices, cfg)?;
    Ok((l, params.pullback(&g)))
}

/// Mean violation loss (eq. 2) over the whole `batch` and dL/dΘ (layout of
/// [`LcsParams::theta`]).
pub fn violation_loss_and_grad(
    params: &LcsParams,
    batch: &Dataset,
    cfg: &VioConfig,
) -> Result<(f64, Vec<f64>), LcsError> {
    violation_loss_and_grad_subset(params, batch, None, cfg)
}

/// Mean violation loss (eq. 2) of an assembled LCS over all of `data`, without the gradient.
pub fn violation_loss(lcs: &Lcs, data: &Dataset, cfg: &VioConfig) -> Result<f64, LcsError> {
    Ok(batch(lcs, data, None, cfg, false)?.0)
}

/// The inner problem of eq. 2 for one transition, solved exactly.
pub fn inner_solution(
    lcs: &Lcs,
    x: &[f64],
    u: &[f64],
    x_next: &[f64],
    cfg: &VioConfig,
) -> Result<InnerSolution, LcsError> {
    let p = Prepared::new(lcs, cfg)?;
    let mut data = Dataset::empty(p.nx, p.nu);
    data.push(x, u, x_next)?;
    let mut w = Work::new(&p);
    let (loss, iterations) = transition(&p, x, u, x_next, &mut w, None)?;
    Ok(InnerSolution {
        lambda: DVector::from_column_slice(&w.z[..p.nl]),
        phi: DVector::from_column_slice(&w.z[p.nl..]),
        loss,
        iterations,
    })
}

/// The inner problem of eq. 2 for one transition as a QP in z = (λ, φ):
/// (Q, g, k) with objective ½ zᵀ Q z + gᵀ z + k over z >= 0.
pub fn inner_qp(
    lcs: &Lcs,
    x: &[f64],
    u: &[f64],
    x_next: &[f64],
    cfg: &VioConfig,
) -> Result<(DMatrix<f64>, DVector<f64>, f64), LcsError> {
    let p = Prepared::new(lcs, cfg)?;
    let mut data = Dataset::empty(p.nx, p.nu);
    data.push(x, u, x_next)?;
    let n = 2 * p.nl;
    let xv = DVector::from_column_slice(x);
    let uv = DVector::from_column_slice(u);
    let r0 = &lcs.a * &xv + &lcs.b * &uv + &lcs.d - DVector::from_column_slice(x_next);
    let q = lcs.lcp_offset(&xv, &uv);
    let gl = lcs.c.transpose() * &r0 + lcs.f.transpose() * &q * p.kq;
    let g = DVector::from_fn(n, |i, _| if i < p.nl { gl[i] } else { -p.kq * q[i - p.nl] });
    let qm = DMatrix::from_fn(n, n, |i, j| p.q[i * n + j]);
    let k = 0.5 * r0.norm_squared() + 0.5 * p.kq * q.norm_squared();
    Ok((qm, g, k))
}
