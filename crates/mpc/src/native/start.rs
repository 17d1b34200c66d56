//! Starting points of an interior-point run: a cold start (inputs at 0, λ and s on the
//! central path of each stage's LCP, x simulated), a warm start (the previous plan rolled out
//! from the new x₀ on the central path), and that central path itself ([`central_lcp`]).

use nalgebra::DVector;

use super::options::WarmEntry;
use super::step::ftb;
use crate::problem::{ActiveSetRecord, KktResiduals, MpcProblem, MpcSolution, SolveStatus};
use crate::MpcError;

/// Slack of the finite bounds of u: (u − u_lo, u_hi − u), +∞ where the bound is infinite.
fn slacks(p: &MpcProblem, u: &DVector<f64>) -> (DVector<f64>, DVector<f64>) {
    let lo = DVector::from_fn(u.len(), |i, _| {
        if p.u_lo[i].is_finite() {
            u[i] - p.u_lo[i]
        } else {
            f64::INFINITY
        }
    });
    let hi = DVector::from_fn(u.len(), |i, _| {
        if p.u_hi[i].is_finite() {
            p.u_hi[i] - u[i]
        } else {
            f64::INFINITY
        }
    });
    (lo, hi)
}

/// Moves u strictly inside its bounds (IPOPT's bound push: 1e-2 relative).
fn push_inside(p: &MpcProblem, u: &mut DVector<f64>, frac: f64) {
    for i in 0..u.len() {
        let (lo, hi) = (p.u_lo[i], p.u_hi[i]);
        let width = hi - lo;
        let plo = if lo.is_finite() {
            (frac * lo.abs().max(1.0)).min(frac * width)
        } else {
            0.0
        };
        let phi = if hi.is_finite() {
            (frac * hi.abs().max(1.0)).min(frac * width)
        } else {
            0.0
        };
        if lo.is_finite() && u[i] < lo + plo {
            u[i] = lo + plo;
        }
        if hi.is_finite() && u[i] > hi - phi {
            u[i] = hi - phi;
        }
    }
}

/// The point on the central path of the LCP 0 <= λ ⟂ Fλ + q >= 0: λ∘(Fλ + q) = τ, λ, s > 0,
/// by a small path-following interior point (F is a P-matrix, so the point is unique).
pub fn central_lcp(
    f: &nalgebra::DMatrix<f64>,
    q: &DVector<f64>,
    tau: f64,
) -> (DVector<f64>, DVector<f64>) {
    let n = q.len();
    central_lcp_from(
        f,
        q,
        tau,
        DVector::from_element(n, 1.0),
        DVector::from_element(n, 1.0),
    )
}

/// [`central_lcp`] from a starting point with λ, s > 0 (e.g. the previous plan's).
pub fn central_lcp_from(
    f: &nalgebra::DMatrix<f64>,
    q: &DVector<f64>,
    tau: f64,
    mut lam: DVector<f64>,
    mut s: DVector<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let n = q.len();
    for _ in 0..100 {
        let r_s = f * &lam + q - &s;
        let mean = lam.dot(&s) / n as f64;
        let target = tau.max(0.1 * mean);
        let r_c = lam.component_mul(&s).add_scalar(-target);
        if r_s.amax() < 1e-12
            && lam.component_mul(&s).add_scalar(-tau).amax() < 1e-12 * tau.max(1.0)
        {
            break;
        }
        // s∘Δλ + λ∘Δs = −r_c, Δs = FΔλ + r_s  ⇒  (diag(s) + diag(λ)F)Δλ = −r_c − λ∘r_s
        let mut m = nalgebra::DMatrix::from_fn(n, n, |i, j| lam[i] * f[(i, j)]);
        for i in 0..n {
            m[(i, i)] += s[i];
        }
        let Some(dl) = m.lu().solve(&(-r_c - lam.component_mul(&r_s))) else {
            break;
        };
        let ds = f * &dl + r_s;
        let a = ftb(&lam, &dl, 0.99).min(ftb(&s, &ds, 0.99));
        lam += a * dl;
        s += a * ds;
    }
    (lam, s)
}

/// A primal point with zero multipliers: inputs at 0 (pushed inside the bounds), λ on the
/// central path of each stage's LCP with target τ, x simulated through the dynamics.
pub(crate) fn cold_start(p: &MpcProblem, tau: f64, mu: f64) -> MpcSolution {
    let (h, nx, nu, nl) = (p.horizon, p.nx(), p.nu(), p.nl());
    let l = &p.lcs;
    let mut sol = MpcSolution {
        u: Vec::with_capacity(h),
        x: vec![p.x0.clone()],
        lam: Vec::with_capacity(h),
        s: Vec::with_capacity(h),
        nu: vec![DVector::zeros(nx); h],
        eta: vec![DVector::zeros(nl); h],
        zeta: vec![DVector::zeros(nl); h],
        z_lo: Vec::with_capacity(h),
        z_hi: Vec::with_capacity(h),
        status: SolveStatus::Optimal,
        iterations: 0,
        restarts: 0,
        objective: f64::NAN,
        residuals: KktResiduals::default(),
        active_set: ActiveSetRecord::default(),
    };
    for k in 0..h {
        let mut u = DVector::zeros(nu);
        push_inside(p, &mut u, 1e-2);
        let q = l.lcp_offset(&sol.x[k], &u);
        let (lam, s) = central_lcp(&l.f, &q, tau);
        let x_next = l.step_with(&sol.x[k], &u, &lam);
        let (sl, sh) = slacks(p, &u);
        sol.z_lo
            .push(sl.map(|v| if v.is_finite() { mu / v } else { 0.0 }));
        sol.z_hi
            .push(sh.map(|v| if v.is_finite() { mu / v } else { 0.0 }));
        sol.u.push(u);
        sol.lam.push(lam);
        sol.s.push(s);
        sol.x.push(x_next);
    }
    sol
}

/// Moves each bounded input of a warm start at least μ/z from its bound (z its previous
/// dual; at most 5% of the bounds' width), so that z·slack ≈ μ at re-entry instead of a
/// slack of ~0 meeting z = μ/slack (a huge dual and a huge stationarity residual).
fn center_bounds(
    p: &MpcProblem,
    u: &mut DVector<f64>,
    z_lo: &DVector<f64>,
    z_hi: &DVector<f64>,
    mu: f64,
) {
    for i in 0..u.len() {
        let (lo, hi) = (p.u_lo[i], p.u_hi[i]);
        let cap = if lo.is_finite() && hi.is_finite() {
            0.05 * (hi - lo)
        } else {
            f64::INFINITY
        };
        if lo.is_finite() && z_lo[i] > 0.0 {
            let want = (mu / z_lo[i]).min(cap);
            if u[i] - lo < want {
                u[i] = lo + want;
            }
        }
        if hi.is_finite() && z_hi[i] > 0.0 {
            let want = (mu / z_hi[i]).min(cap);
            if hi - u[i] < want {
                u[i] = hi - want;
            }
        }
    }
}

/// The warm start `w` from the problem's x₀ (module docs), entering as `entry` says.
pub(super) fn warm_start(
    p: &MpcProblem,
    w: &MpcSolution,
    mu: f64,
    tau: f64,
    entry: WarmEntry,
) -> Result<MpcSolution, MpcError> {
    w.check_fits(p)?;
    let mut sol = w.clone();
    sol.x[0] = p.x0.clone();
    let l = &p.lcs;
    for k in 0..p.horizon {
        if entry == WarmEntry::Recentre {
            center_bounds(p, &mut sol.u[k], &sol.z_lo[k], &sol.z_hi[k], mu);
        }
        push_inside(p, &mut sol.u[k], 1e-8);
        // Roll the warm inputs out from the new x0 on the central path λ∘s = τ (a primal
        // feasible start); ζ = η/λ keeps the s-stationarity of the shifted multipliers.
        let q = l.lcp_offset(&sol.x[k], &sol.u[k]);
        let guess = |v: &DVector<f64>| v.map(|x| x.max(1e-3 * p.eps.sqrt()));
        let (lam, s) = central_lcp_from(&l.f, &q, tau, guess(&sol.lam[k]), guess(&sol.s[k]));
        sol.x[k + 1] = l.step_with(&sol.x[k], &sol.u[k], &lam);
        sol.zeta[k] = sol.eta[k].component_div(&lam);
        sol.lam[k] = lam;
        sol.s[k] = s;
        let (sl, sh) = slacks(p, &sol.u[k]);
        for i in 0..p.nu() {
            sol.z_lo[k][i] = if sl[i].is_finite() {
                sol.z_lo[k][i].max(mu / sl[i])
            } else {
                0.0
            };
            sol.z_hi[k][i] = if sh[i].is_finite() {
                sol.z_hi[k][i].max(mu / sh[i])
            } else {
                0.0
            };
        }
    }
    Ok(sol)
}
