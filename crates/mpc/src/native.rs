//! A primal-dual interior-point solver written for the LCS-MPC's stage structure.
//!
//! Newton steps on the KKT conditions of the barrier problem
//! min f − μ Σ log(u − u_lo) − μ Σ log(u_hi − u) s.t. dynamics, s-definition, λ∘s = τ,
//! each solved stage by stage by the Riccati recursion of [`crate::kkt`] (O(H)), with
//! - a homotopy τ = max(ε, μ) on the relaxed complementarity (cold starts; warm starts re-enter at τ = max(ε, `native_mu_warm`)),
//!   μ decreased as in IPOPT's monotone strategy (μ ← min(κ μ, μ^1.5) once the barrier
//!   problem is solved to 10 μ);
//! - inertia correction: δ·I added to the u-block until every Riccati Q_uu is positive
//!   definite (W positive definite on the null space of J);
//! - fraction-to-the-boundary on λ, s, the input slacks and the bound duals;
//! - an Armijo backtracking line search on the ℓ1 merit f_μ + ρ‖c‖₁.
//!
//! Converged iterates satisfy the exact NLP's KKT conditions (λ∘s = ε) to `tol`.

mod active_set;

use nalgebra::DVector;

use crate::kkt::{self, FactorError, HessianExtras, KktFactor, Rhs};
use crate::problem::{
    ActiveSetRecord, KktResiduals, MpcProblem, MpcSolution, ObjectiveScratch, SolveStatus,
};
use crate::{MpcError, MpcSolver};

/// Options of [`NativeSolver`].
#[derive(Clone, Debug)]
pub struct NativeOptions {
    /// Converged when every KKT residual of the exact NLP is below this.
    pub tol: f64,
    /// Reported as [`SolveStatus::Acceptable`] if the solve stalls below this.
    pub acceptable_tol: f64,
    pub max_iter: usize,
    /// Initial barrier parameter for cold starts.
    pub mu_init: f64,
    /// Initial barrier parameter for warm starts (with [`WarmEntry::Recentre`]: the target
    /// τ at which λ∘s is re-centred).
    pub mu_init_warm: f64,
    /// How a warm start re-enters the barrier path.
    pub warm_entry: WarmEntry,
    /// A second-order (Mehrotra-type) correction of each Newton step: the bilinear terms
    /// Δλ∘Δs of λ∘s = τ and Δz·Δu of the bound complementarity, predicted by the step, are
    /// added to its right-hand side and the system solved again with the same factorisation;
    /// the corrected step is kept when the fraction to the boundary lets it go at least as far.
    pub corrector: bool,
    /// Warm starts first try the input bounds by a primal-dual active set (the previous
    /// plan's active set, updated after each Newton step) instead of the barrier, up to
    /// [`ACTIVE_SET_STEPS`] Newton steps with the set settled by step [`ACTIVE_SET_SETTLE`];
    /// the interior point from the same warm start if that does not converge
    /// (`native::active_set`).
    pub active_set: bool,
    /// With `active_set`: after the active set fails on n warm starts in a row, the next
    /// 2^n − 1 (at most 2^[`ACTIVE_SET_MAX_BACKOFF`] − 1) go to the interior point directly,
    /// counted along the closed loop in the solutions ([`ActiveSetRecord`]).
    pub active_set_backoff: bool,
}

/// The Newton steps a warm start's active-set iteration may take before the interior point
/// takes over, and the step by which its active set must have stopped changing.
pub const ACTIVE_SET_STEPS: usize = 12;
pub const ACTIVE_SET_SETTLE: usize = 8;
/// With `NativeOptions::active_set_backoff`, the most warm starts skipped after failures in a
/// row are 2^this − 1.
pub const ACTIVE_SET_MAX_BACKOFF: u32 = 4;

/// How a warm start (the previous plan, shifted) re-enters the interior-point path.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WarmEntry {
    /// IPOPT's: re-enter at μ = `mu_init_warm` and follow the monotone barrier path down
    /// (μ ← min(κ_μ μ, μ^θ) once the barrier problem is solved to κ_ε μ; κ_ε = 10, κ_μ = 0.2,
    /// θ = 1.5). From μ = 0.1 that is about 20 Newton steps on learned models.
    Path,
    /// Re-centre the contact variables on λ∘s = `mu_init_warm` (the previous contact mode
    /// relaxed, not kept), move each bounded input μ/z inside its bound (z its previous dual:
    /// z·slack ≈ μ instead of a slack of ~0 and a dual of μ/slack), then lower the barrier as
    /// fast as the iterate allows (κ_ε = 1e4, κ_μ = 0.1, θ = 2). On learned models (`lcsrl
    /// bench mpc`) 7–11 Newton steps from `mu_init_warm` = 1e-3, and closed-loop success at
    /// least that of `Path` from 0.1.
    #[default]
    Recentre,
}

/// IPOPT's monotone barrier rule: (κ_ε, κ_μ, θ_μ).
#[derive(Clone, Copy)]
struct Schedule {
    kappa_eps: f64,
    kappa_mu: f64,
    theta_mu: f64,
}

const MONOTONE: Schedule = Schedule {
    kappa_eps: 10.0,
    kappa_mu: 0.2,
    theta_mu: 1.5,
};
const FAST: Schedule = Schedule {
    kappa_eps: 1e4,
    kappa_mu: 0.1,
    theta_mu: 2.0,
};

impl Default for NativeOptions {
    fn default() -> Self {
        Self {
            tol: 1e-9,
            acceptable_tol: 1e-6,
            max_iter: 100,
            mu_init: 0.1,
            mu_init_warm: 1e-7,
            warm_entry: WarmEntry::default(),
            corrector: false,
            active_set: false,
            active_set_backoff: false,
        }
    }
}

impl NativeSolver {
    /// The solution of the barrier problem at a fixed μ_s > 0,
    /// min f − μ_s Σ log(slacks of u's bounds) s.t. the LCS-MPC's constraints with λ∘s = ε,
    /// by Newton steps from `from`, a converged solution of the same problem (its bounded
    /// inputs moved μ_s/z inside first). Strictly inside its bounds, this solution — and its
    /// first input — is a smooth function of Θ where the exact one is pinned at active bounds;
    /// [`crate::sens::Sensitivity::barrier`] differentiates it.
    pub fn solve_barrier(
        &mut self,
        p: &MpcProblem,
        from: &MpcSolution,
        mu_s: f64,
    ) -> Result<MpcSolution, MpcError> {
        self.opts.validate()?;
        p.validate()?;
        from.check_fits(p)?;
        if !(mu_s.is_finite() && mu_s > 0.0 && mu_s <= 1.0) {
            return Err(MpcError::Settings(format!(
                "barrier parameter μ_s = {mu_s}: must be in (0, 1]"
            )));
        }
        let o = NativeOptions {
            warm_entry: WarmEntry::Recentre,
            ..self.opts.clone()
        };
        run_ipm(p, Some(from), mu_s, &o, Some(mu_s), &mut self.work.0).map_err(|(_, e)| e)
    }
}

impl NativeOptions {
    /// Every option in its range (checked before each solve).
    pub fn validate(&self) -> Result<(), MpcError> {
        let pos = |name: &str, v: f64, hi: f64| {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(MpcError::Settings(format!(
                    "{name} = {v}: must be in (0, {hi}]"
                )))
            }
        };
        pos("tol", self.tol, 1.0)?;
        pos("acceptable_tol", self.acceptable_tol, 1.0)?;
        pos("mu_init", self.mu_init, 1e3)?;
        pos("mu_init_warm", self.mu_init_warm, 1e3)?;
        if self.acceptable_tol < self.tol {
            return Err(MpcError::Settings(format!(
                "acceptable_tol = {} is below tol = {}",
                self.acceptable_tol, self.tol
            )));
        }
        if self.max_iter == 0 || self.max_iter > 100_000 {
            return Err(MpcError::Settings(format!(
                "max_iter = {}: must be in [1, 100000]",
                self.max_iter
            )));
        }
        Ok(())
    }
}

/// The structure-exploiting interior-point solver.
#[derive(Clone, Debug, Default)]
pub struct NativeSolver {
    pub opts: NativeOptions,
    /// The buffers of the last interior-point run, for the next one (see [`Workspace`]).
    work: WorkCache,
}

impl NativeSolver {
    pub fn new(opts: NativeOptions) -> Self {
        Self {
            opts,
            work: WorkCache::default(),
        }
    }
}

/// A [`Workspace`] kept between solves: not cloned with the solver (a clone starts empty)
/// and shown only as whether it holds one.
#[derive(Default)]
struct WorkCache(Option<Box<Workspace>>);

impl Clone for WorkCache {
    fn clone(&self) -> Self {
        Self(None)
    }
}

impl std::fmt::Debug for WorkCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "WorkCache({})",
            if self.0.is_some() { "kept" } else { "empty" }
        )
    }
}

impl MpcSolver for NativeSolver {
    fn name(&self) -> &'static str {
        "native"
    }

    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&MpcSolution>,
    ) -> Result<MpcSolution, MpcError> {
        self.opts.validate()?;
        p.validate()?;
        if let Some(w) = warm {
            w.check_fits(p)?;
        }
        // A warm start first; if it fails, cold starts from a few initial barrier parameters
        // (interior points on nonconvex problems can jam; another path usually does not).
        let mut starts: Vec<(Option<&MpcSolution>, f64)> = Vec::new();
        if warm.is_some() {
            starts.push((warm, self.opts.mu_init_warm));
        }
        for mu in [self.opts.mu_init, 1e-3, 1.0, 1e-2, 0.3] {
            starts.push((None, mu));
        }
        let mut spent = 0;
        let mut last_err = None;
        for (start, (w, mu0)) in starts.into_iter().enumerate() {
            match run_ipm(p, w, mu0, &self.opts, None, &mut self.work.0) {
                Ok(mut sol) => {
                    sol.iterations += spent;
                    sol.restarts = start;
                    return Ok(sol);
                }
                Err((it, e)) => {
                    spent += it;
                    last_err = Some(e);
                }
            }
        }
        Err(match last_err.expect("at least one start") {
            MpcError::NotConverged {
                solver,
                reason,
                primal,
                dual,
                ..
            } => MpcError::NotConverged {
                solver,
                iterations: spent,
                reason: format!("{reason} (after all restarts)"),
                primal,
                dual,
            },
            e => e,
        })
    }
}

const KAPPA_SIGMA: f64 = 1e10;
const ARMIJO: f64 = 1e-4;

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

/// The largest α in (0, 1] with v + αΔv >= (1 − frac) v (fraction to the boundary).
fn ftb(v: &DVector<f64>, dv: &DVector<f64>, frac: f64) -> f64 {
    let mut a: f64 = 1.0;
    for i in 0..v.len() {
        if dv[i] < 0.0 && v[i].is_finite() {
            a = a.min(-frac * v[i] / dv[i]);
        }
    }
    a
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

fn warm_start(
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

/// Barrier-problem error: max of stationarity, constraints (target τ) and μ-complementarity.
fn barrier_error(
    p: &MpcProblem,
    pt: &MpcSolution,
    st: &kkt::Stationarity,
    cons: &kkt::Constraints,
    shift: f64,
    mu: f64,
) -> (f64, f64, f64) {
    let amax = |v: &Vec<DVector<f64>>| v.iter().map(|e| e.amax()).fold(0.0, f64::max);
    let dual = amax(&st.u)
        .max(amax(&st.lam))
        .max(amax(&st.s))
        .max(amax(&st.x));
    let mut compl: f64 = 0.0;
    for k in 0..p.horizon {
        for i in 0..p.nu() {
            let u = pt.u[k][i];
            if p.u_lo[i].is_finite() {
                compl = compl.max((pt.z_lo[k][i] * (u - p.u_lo[i]) - mu).abs());
            }
            if p.u_hi[i].is_finite() {
                compl = compl.max((pt.z_hi[k][i] * (p.u_hi[i] - u) - mu).abs());
            }
        }
    }
    (cons.amax_shifted(shift), dual, compl)
}

/// f − μ Σ log(slacks), or +∞ outside the bounds.
fn barrier_objective(p: &MpcProblem, pt: &MpcSolution, mu: f64, s: &mut ObjectiveScratch) -> f64 {
    let mut f = p.objective_with(&pt.x, &pt.u, s);
    for u in &pt.u {
        for i in 0..u.len() {
            for (finite, v) in [
                (p.u_lo[i].is_finite(), u[i] - p.u_lo[i]),
                (p.u_hi[i].is_finite(), p.u_hi[i] - u[i]),
            ] {
                if finite {
                    if v <= 0.0 {
                        return f64::INFINITY;
                    }
                    f -= mu * v.ln();
                }
            }
        }
    }
    f
}

/// One interior-point run from one starting point; on failure, the iterations spent. With
/// `barrier = Some(μ_s)` the barrier problem at fixed μ_s (τ = ε, converged when the barrier
/// problem's KKT error is below `tol`). `work`: the buffers of an earlier run, taken and left
/// there again for the next.
///
/// Each iteration: [`Ipm::residuals`] (converged?), [`Ipm::update_barrier`],
/// [`Ipm::newton_rhs`], [`Ipm::factorise`], [`Ipm::solve_step`],
/// [`Ipm::fraction_to_boundary`], [`Ipm::line_search`], [`Ipm::accept`].
fn run_ipm(
    p: &MpcProblem,
    warm: Option<&MpcSolution>,
    mu0: f64,
    o: &NativeOptions,
    barrier: Option<f64>,
    work: &mut Option<Box<Workspace>>,
) -> Result<MpcSolution, (usize, MpcError)> {
    let mut ipm = Ipm::new(p, warm, mu0, o, barrier, work.take()).map_err(|e| (0, e))?;
    let out = ipm_loop(&mut ipm, p, warm, o, barrier);
    *work = Some(ipm.w);
    out
}

/// [`run_ipm`]'s iterations on a set-up run (the workspace stays in `ipm`).
fn ipm_loop(
    ipm: &mut Ipm,
    p: &MpcProblem,
    warm: Option<&MpcSolution>,
    o: &NativeOptions,
    barrier: Option<f64>,
) -> Result<MpcSolution, (usize, MpcError)> {
    // Steps of the active-set iteration that did not converge, before the interior point's.
    let mut spent = 0;
    // What the solution records of the active set (`ActiveSetRecord`).
    let mut record = ActiveSetRecord::default();
    if let (true, None, Some(w)) = (o.active_set, barrier, warm) {
        let last = w.active_set;
        if o.active_set_backoff && last.skip > 0 {
            record = ActiveSetRecord {
                fails: last.fails,
                skip: last.skip - 1,
            };
        } else {
            let holds = active_set::initial_holds(p, w);
            match ipm.active_set_solve(holds, ACTIVE_SET_STEPS, ACTIVE_SET_SETTLE, o.tol) {
                Ok((sol, res, used)) => {
                    log::trace!("active set: converged in {used} steps");
                    return Ok(finish(p, sol, used, SolveStatus::Optimal, res));
                }
                Err(used) => {
                    log::trace!("active set: not converged in {used} steps, the interior point");
                    spent = used;
                    let fails = (last.fails + 1).min(ACTIVE_SET_MAX_BACKOFF);
                    record = ActiveSetRecord {
                        fails,
                        skip: (1 << fails) - 1,
                    };
                }
            }
        }
    }
    let mut best: Option<(f64, MpcSolution)> = None;
    for iter in 0..=o.max_iter {
        if !ipm.finite() {
            let res = kkt::kkt_residuals(p, &ipm.pt);
            return Err(not_converged(
                spent + iter,
                "non-finite iterate".into(),
                &res,
            ));
        }
        let res = ipm.residuals();
        let err = match barrier {
            Some(_) => ipm.barrier_problem_error(),
            None => res.max(),
        };
        if err <= o.tol {
            let mut sol = finish(p, ipm.take_point(), spent + iter, SolveStatus::Optimal, res);
            sol.active_set = record;
            return Ok(sol);
        }
        if err <= o.acceptable_tol && best.as_ref().is_none_or(|(e, _)| err < *e) {
            best = Some((err, ipm.pt.clone()));
        }
        if iter == o.max_iter {
            break;
        }
        let e_mu = ipm.update_barrier();
        log::trace!(
            "it {iter:3} mu {:.1e} tau {:.1e} pr {:.2e} du {:.2e} co {:.2e} rho {:.1e} dlast {:.1e}",
            ipm.mu,
            ipm.tau(),
            res.primal,
            res.dual,
            res.complementarity,
            ipm.rho,
            ipm.delta_last
        );
        ipm.newton_rhs();
        let delta = ipm
            .factorise()
            .map_err(|reason| not_converged(spent + iter, reason, &res))?;
        ipm.solve_step();
        let (mut a_pr, mut a_du) = ipm.fraction_to_boundary();
        if o.corrector {
            (a_pr, a_du) = ipm.correct_step(a_pr, a_du);
        }
        let alpha = ipm.line_search(delta, a_pr, a_du, e_mu);
        log::trace!("      delta {delta:.1e} a_pr {a_pr:.2e} alpha {alpha:.2e} a_du {a_du:.2e}");
        ipm.accept(alpha)
            .map_err(|reason| not_converged(spent + iter, reason, &res))?;
    }
    let res = kkt::kkt_residuals(p, &ipm.pt);
    if let Some((_, b)) = best {
        let r = kkt::kkt_residuals(p, &b);
        let mut sol = finish(p, b, spent + o.max_iter, SolveStatus::Acceptable, r);
        sol.active_set = record;
        return Ok(sol);
    }
    Err(not_converged(
        spent + o.max_iter,
        "iteration limit reached".into(),
        &res,
    ))
}

fn not_converged(it: usize, reason: String, r: &KktResiduals) -> (usize, MpcError) {
    (
        it,
        MpcError::NotConverged {
            solver: "native",
            iterations: it,
            reason,
            primal: r.primal,
            dual: r.dual,
        },
    )
}

/// The state of one interior-point run: the iterate, the barrier and merit parameters, and
/// the buffers every Newton step reuses.
struct Ipm<'a> {
    p: &'a MpcProblem,
    sched: Schedule,
    mu_min: f64,
    /// τ = ε whatever μ (the barrier problem at fixed μ).
    fixed_tau: bool,
    /// μ: the bound barrier; τ = max(ε, μ) the complementarity target.
    mu: f64,
    /// ℓ1 merit penalty ρ, the last inertia correction δ.
    rho: f64,
    delta_last: f64,
    /// Consecutive iterations whose step collapsed below 1e-8.
    stalled: usize,
    /// The barrier objective of `pt` at a μ, (μ, value), from the line search that made `pt`
    /// (the next line search's φ(0) while μ stays).
    f_pt: Option<(f64, f64)>,
    /// `cons_trial` holds the dynamics and s-definition residuals of `pt` (the line search's
    /// last trial point became it), which do not depend on τ.
    cons_of_pt: bool,
    pt: MpcSolution,
    /// The buffers every Newton step reuses (kept by the solver for its next run).
    w: Box<Workspace>,
}

/// The buffers of an interior-point run that outlive it: [`NativeSolver`] keeps them for its
/// next run on a problem of the same sizes, so that a solve allocates little more than its
/// solution. [`Ipm::new`] zeroes each of them (or overwrites it from the start point) and
/// loads the problem's blocks into the factorisation, so a reused workspace gives the same
/// iterates, bit for bit, as new buffers.
struct Workspace {
    /// (H, n_x, n_u, n_λ) of the problem the buffers fit.
    dims: (usize, usize, usize, usize),
    /// The line search's trial point.
    trial: MpcSolution,
    /// The iterate's stationarity, and the trial point's (the line search's test near
    /// feasibility).
    st: kkt::Stationarity,
    st_trial: kkt::Stationarity,
    /// Constraints at target ε, at τ, at the trial point.
    cons_eps: kkt::Constraints,
    cons: kkt::Constraints,
    cons_trial: kkt::Constraints,
    /// Σ (the bound barrier's Hessian on u), the barrier objective's gradient on u and x.
    sigma: Vec<DVector<f64>>,
    g_u: Vec<DVector<f64>>,
    g_x: Vec<DVector<f64>>,
    /// The bound duals' step.
    dz_lo: Vec<DVector<f64>>,
    dz_hi: Vec<DVector<f64>>,
    ex: Vec<f64>,
    wu: Vec<f64>,
    factor: Option<KktFactor>,
    step: kkt::Step,
    /// The corrector's buffers (`NativeOptions::corrector`; `None` when off).
    corr: Option<Corrector>,
    obj: ObjectiveScratch,
}

fn dims(p: &MpcProblem) -> (usize, usize, usize, usize) {
    (p.horizon, p.nx(), p.nu(), p.nl())
}

fn zero_blocks(v: &mut [DVector<f64>]) {
    v.iter_mut().for_each(|b| b.fill(0.0));
}

impl Workspace {
    /// New buffers for `p`, `trial` a copy of the start point.
    fn new(p: &MpcProblem, pt: &MpcSolution, corrector: bool) -> Self {
        let (h, nx, nu, _) = dims(p);
        Self {
            dims: dims(p),
            trial: pt.clone(),
            st: kkt::stationarity(p, pt),
            // (written whole before it is read)
            st_trial: kkt::stationarity(p, pt),
            cons_eps: kkt::Constraints::zeros(p),
            cons: kkt::Constraints::zeros(p),
            cons_trial: kkt::Constraints::zeros(p),
            sigma: vec![DVector::zeros(nu); h],
            g_u: vec![DVector::zeros(nu); h],
            g_x: vec![DVector::zeros(nx); h],
            dz_lo: vec![DVector::zeros(nu); h],
            dz_hi: vec![DVector::zeros(nu); h],
            ex: vec![0.0; nx],
            wu: vec![0.0; nu],
            factor: None,
            step: kkt::Step::zeros(p),
            corr: corrector.then(|| Corrector::new(p)),
            obj: ObjectiveScratch::new(p),
        }
    }

    /// The same state as [`Workspace::new`] in these buffers (which fit `p`).
    fn reset(&mut self, p: &MpcProblem, pt: &MpcSolution, corrector: bool) {
        debug_assert_eq!(self.dims, dims(p));
        self.trial.copy_from(pt);
        kkt::stationarity_into(p, pt, &mut self.st);
        for c in [&mut self.cons_eps, &mut self.cons, &mut self.cons_trial] {
            c.fill_zero();
        }
        for v in [
            &mut self.sigma,
            &mut self.g_u,
            &mut self.g_x,
            &mut self.dz_lo,
            &mut self.dz_hi,
        ] {
            zero_blocks(v);
        }
        self.ex.fill(0.0);
        self.wu.fill(0.0);
        if let Some(f) = &mut self.factor {
            f.load_problem(p);
        }
        self.step.fill_zero();
        match (corrector, &mut self.corr) {
            (false, c) => *c = None,
            (true, Some(c)) => c.fill_zero(),
            (true, c) => *c = Some(Corrector::new(p)),
        }
    }
}

/// What [`Ipm::correct_step`] keeps: the predictor step while the corrected one is tried, its
/// Δλ∘Δs, and the second-order bound terms Δz·Δslack / slack (below, above).
struct Corrector {
    step_pred: kkt::Step,
    comp: Vec<DVector<f64>>,
    lo: Vec<DVector<f64>>,
    hi: Vec<DVector<f64>>,
}

impl Corrector {
    fn new(p: &MpcProblem) -> Self {
        let (h, nu) = (p.horizon, p.nu());
        Self {
            step_pred: kkt::Step::zeros(p),
            comp: vec![DVector::zeros(p.nl()); h],
            lo: vec![DVector::zeros(nu); h],
            hi: vec![DVector::zeros(nu); h],
        }
    }

    fn fill_zero(&mut self) {
        self.step_pred.fill_zero();
        for v in [&mut self.comp, &mut self.lo, &mut self.hi] {
            zero_blocks(v);
        }
    }
}

impl<'a> Ipm<'a> {
    fn new(
        p: &'a MpcProblem,
        warm: Option<&MpcSolution>,
        mu0: f64,
        o: &NativeOptions,
        barrier: Option<f64>,
        reuse: Option<Box<Workspace>>,
    ) -> Result<Self, MpcError> {
        let (mu0, tau0) = match barrier {
            Some(mu_s) => (mu_s, p.eps),
            None => (mu0, p.eps.max(mu0)),
        };
        let pt = match warm {
            Some(w) => warm_start(p, w, mu0, tau0, o.warm_entry)?,
            None => cold_start(p, tau0, mu0),
        };
        let sched = match (warm.is_some(), o.warm_entry) {
            (true, WarmEntry::Recentre) => FAST,
            _ => MONOTONE,
        };
        let w = match reuse {
            Some(mut w) if w.dims == dims(p) => {
                w.reset(p, &pt, o.corrector);
                w
            }
            _ => Box::new(Workspace::new(p, &pt, o.corrector)),
        };
        Ok(Self {
            p,
            sched,
            mu_min: barrier.unwrap_or(o.tol / 10.0),
            fixed_tau: barrier.is_some(),
            mu: mu0,
            rho: 0.0,
            delta_last: 0.0,
            stalled: 0,
            f_pt: None,
            cons_of_pt: false,
            pt,
            w,
        })
    }

    /// The iterate, moved out (an empty point left in its place).
    fn take_point(&mut self) -> MpcSolution {
        let empty = MpcSolution {
            u: Vec::new(),
            x: Vec::new(),
            lam: Vec::new(),
            s: Vec::new(),
            nu: Vec::new(),
            eta: Vec::new(),
            zeta: Vec::new(),
            z_lo: Vec::new(),
            z_hi: Vec::new(),
            status: SolveStatus::Optimal,
            iterations: 0,
            restarts: 0,
            objective: f64::NAN,
            residuals: KktResiduals::default(),
            active_set: ActiveSetRecord::default(),
        };
        std::mem::replace(&mut self.pt, empty)
    }

    fn tau_of(&self, mu: f64) -> f64 {
        if self.fixed_tau {
            self.p.eps
        } else {
            self.p.eps.max(mu)
        }
    }

    /// The barrier problem's KKT error at μ (after [`Ipm::residuals`]).
    fn barrier_problem_error(&self) -> f64 {
        let shift = self.p.eps - self.tau();
        let (pr, du, co) = barrier_error(
            self.p,
            &self.pt,
            &self.w.st,
            &self.w.cons_eps,
            shift,
            self.mu,
        );
        pr.max(du).max(co)
    }

    fn tau(&self) -> f64 {
        self.tau_of(self.mu)
    }

    fn finite(&self) -> bool {
        let pt = &self.pt;
        [
            &pt.u, &pt.x, &pt.lam, &pt.s, &pt.nu, &pt.eta, &pt.zeta, &pt.z_lo, &pt.z_hi,
        ]
        .iter()
        .all(|g| g.iter().all(|e| e.as_slice().iter().all(|v| v.is_finite())))
    }

    /// The exact NLP's KKT residuals at the iterate (stationarity and constraints kept).
    fn residuals(&mut self) -> KktResiduals {
        kkt::stationarity_into(self.p, &self.pt, &mut self.w.st);
        if self.cons_of_pt {
            kkt::constraints_from_trial(self.p, &self.pt, &self.w.cons_trial, &mut self.w.cons_eps);
        } else {
            kkt::constraints_into(self.p, &self.pt, self.p.eps, &mut self.w.cons_eps);
        }
        kkt::residuals_from(self.p, &self.pt, &self.w.st, &self.w.cons_eps)
    }

    /// IPOPT's monotone rule: μ ← max(μ_min, min(κ_μ μ, μ^θ)) while the barrier problem is
    /// solved to κ_ε μ. Returns the barrier problem's error at the new μ.
    fn update_barrier(&mut self) -> f64 {
        let (p, eps) = (self.p, self.p.eps);
        loop {
            let shift = eps - self.tau_of(self.mu);
            let (pr, du, co) =
                barrier_error(p, &self.pt, &self.w.st, &self.w.cons_eps, shift, self.mu);
            let e = pr.max(du).max(co);
            if e > self.sched.kappa_eps * self.mu || self.mu <= self.mu_min {
                // (the error at the μ kept)
                return e;
            }
            self.mu = self
                .mu_min
                .max((self.sched.kappa_mu * self.mu).min(self.mu.powf(self.sched.theta_mu)));
        }
    }

    /// The Newton QP's data: Σ, the barrier objective's gradient, the constraints at τ.
    fn newton_rhs(&mut self) {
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
    fn factorise(&mut self) -> Result<f64, String> {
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
    fn solve_step(&mut self) {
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

    /// Mehrotra's second-order correction of the step just solved (`NativeOptions::corrector`):
    /// the right-hand side gains the predicted bilinear terms, Δλ∘Δs on λ∘s = τ and
    /// Δz·Δslack on each bound's z·slack = μ (through the barrier gradient of u), and the
    /// system is solved again with the same factorisation. Keeps the corrected step if its
    /// primal fraction to the boundary is at least the predictor's, else the predictor.
    fn correct_step(&mut self, a_pr: f64, a_du: f64) -> (f64, f64) {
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

    /// The bound duals' step (z∘slack = μ linearised) and the fraction-to-the-boundary step
    /// sizes (primal, bound duals).
    fn fraction_to_boundary(&mut self) -> (f64, f64) {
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

    /// Armijo backtracking on the ℓ1 merit f_μ + ρ‖c‖₁ from α = `a_pr`, the penalty raised
    /// for a descent direction first (Nocedal & Wright 18.36). Leaves the accepted point in
    /// `trial` and returns its α.
    fn line_search(&mut self, delta: f64, a_pr: f64, a_du: f64, e_mu: f64) -> f64 {
        let (p, mu, tau) = (self.p, self.mu, self.tau());
        let (h, nx, nu) = (p.horizon, p.nx(), p.nu());
        let (pt, step) = (&self.pt, &self.w.step);
        let cons = &self.w.cons;
        let c1 = cons.norm1();
        let mut gtd = 0.0;
        let mut dwd = 0.0;
        for k in 0..h {
            let (du, dx) = (&step.du[k], &step.dx[k]);
            gtd += self.w.g_u[k].dot(du) + self.w.g_x[k].dot(dx);
            // ΔuᵀW_uΔu = Δuᵀ(2R + Σ + δ)Δu, ΔxᵀW_xΔx = 2ΔxᵀQΔx, the λ–s cross terms 2Δλᵀ Z Δs
            crate::dense::gemv_n(
                nu,
                nu,
                2.0,
                p.cost.r.as_slice(),
                du.as_slice(),
                0.0,
                &mut self.w.wu,
            );
            let wx = if k + 1 == h { &p.cost.q_f } else { &p.cost.q };
            crate::dense::gemv_n(
                nx,
                nx,
                2.0,
                wx.as_slice(),
                dx.as_slice(),
                0.0,
                &mut self.w.ex,
            );
            for i in 0..nu {
                dwd += du[i] * (self.w.wu[i] + (self.w.sigma[k][i] + delta) * du[i]);
            }
            for i in 0..nx {
                dwd += dx[i] * self.w.ex[i];
            }
            for i in 0..p.nl() {
                dwd += 2.0 * step.dlam[k][i] * pt.zeta[k][i] * step.ds[k][i];
            }
        }
        if c1 > 1e-14 {
            let need = (gtd + 0.5 * dwd.max(0.0)) / (0.9 * c1);
            if self.rho < need {
                self.rho = need + 1.0;
            }
        }
        let rho = self.rho;
        let dphi = gtd - rho * c1;
        let f0 = match self.f_pt {
            Some((m, f)) if m == mu => f,
            _ => barrier_objective(p, pt, mu, &mut self.w.obj),
        };
        let phi0 = f0 + rho * c1;
        let mut alpha = a_pr;
        loop {
            take_step(
                p,
                pt,
                step,
                &self.w.dz_lo,
                &self.w.dz_hi,
                alpha,
                a_du,
                &mut self.w.trial,
            );
            kkt::constraints_into(p, &self.w.trial, tau, &mut self.w.cons_trial);
            self.cons_of_pt = true;
            let f_trial = barrier_objective(p, &self.w.trial, mu, &mut self.w.obj);
            // (the trial point last evaluated becomes the iterate, whichever way this ends)
            self.f_pt = Some((mu, f_trial));
            let phi = f_trial + rho * self.w.cons_trial.norm1();
            // Armijo, with room for the merit's own rounding error near the solution.
            let roundoff = 10.0 * f64::EPSILON * phi0.abs().max(1.0);
            if phi <= phi0 + ARMIJO * alpha * dphi + roundoff {
                break;
            }
            // Near feasibility the merit's changes drown in rounding (ρ‖c‖₁ of round-off
            // residuals); then a full step that reduces the barrier problem's KKT error is
            // accepted instead.
            if alpha == a_pr && cons.amax() <= 1e-9 {
                kkt::stationarity_into(p, &self.w.trial, &mut self.w.st_trial);
                let (pr_t, du_t, co_t) = barrier_error(
                    p,
                    &self.w.trial,
                    &self.w.st_trial,
                    &self.w.cons_trial,
                    0.0,
                    mu,
                );
                if pr_t.max(du_t).max(co_t) <= 0.9 * e_mu {
                    break;
                }
            }
            alpha *= 0.5;
            if alpha < 1e-12 {
                // The merit cannot be decreased; accept the shortest step (as a last resort,
                // the outer loop's residual test decides convergence).
                break;
            }
        }
        alpha
    }

    /// Makes the trial point the iterate, its bound duals kept near the central path
    /// (IPOPT's κ_Σ safeguard); an error once the steps have collapsed three times running.
    fn accept(&mut self, alpha: f64) -> Result<(), String> {
        let (p, mu) = (self.p, self.mu);
        let trial = &mut self.w.trial;
        for k in 0..p.horizon {
            for i in 0..p.nu() {
                let u = trial.u[k][i];
                if p.u_lo[i].is_finite() {
                    let c = mu / (u - p.u_lo[i]);
                    trial.z_lo[k][i] = trial.z_lo[k][i].clamp(c / KAPPA_SIGMA, c * KAPPA_SIGMA);
                }
                if p.u_hi[i].is_finite() {
                    let c = mu / (p.u_hi[i] - u);
                    trial.z_hi[k][i] = trial.z_hi[k][i].clamp(c / KAPPA_SIGMA, c * KAPPA_SIGMA);
                }
            }
        }
        self.stalled = if alpha < 1e-8 { self.stalled + 1 } else { 0 };
        if self.stalled >= 3 {
            return Err("step sizes collapsed (jamming)".into());
        }
        std::mem::swap(&mut self.pt, &mut self.w.trial);
        Ok(())
    }
}

/// trial = pt + (α on the primal and the equality multipliers, α_z on the bound duals) × step.
#[allow(clippy::too_many_arguments)]
fn take_step(
    p: &MpcProblem,
    pt: &MpcSolution,
    st: &kkt::Step,
    dz_lo: &[DVector<f64>],
    dz_hi: &[DVector<f64>],
    a: f64,
    a_du: f64,
    t: &mut MpcSolution,
) {
    // (over the vectors' slices: nalgebra's own iterators do not vectorise)
    let lin = |out: &mut DVector<f64>, base: &DVector<f64>, d: &DVector<f64>, a: f64| {
        let (out, base, d) = (out.as_mut_slice(), base.as_slice(), d.as_slice());
        for ((o, b), d) in out.iter_mut().zip(base).zip(d) {
            *o = b + a * d;
        }
    };
    // Multipliers move towards the QP's: y + α (y⁺ − y).
    let toward = |out: &mut DVector<f64>, base: &DVector<f64>, y: &DVector<f64>, a: f64| {
        let (out, base, y) = (out.as_mut_slice(), base.as_slice(), y.as_slice());
        for ((o, b), y) in out.iter_mut().zip(base).zip(y) {
            *o = b + a * (y - b);
        }
    };
    t.x[0].copy_from(&pt.x[0]);
    for k in 0..pt.u.len() {
        lin(&mut t.u[k], &pt.u[k], &st.du[k], a);
        // Fraction to the boundary keeps u inside its bounds in exact arithmetic; in floating
        // point a slack of 1e-20 rounds to zero. Keep a margin of a few ulps.
        for i in 0..t.u[k].len() {
            let (lo, hi) = (p.u_lo[i], p.u_hi[i]);
            if lo.is_finite() {
                t.u[k][i] = t.u[k][i].max(lo + 1e-15 * lo.abs().max(1.0));
            }
            if hi.is_finite() {
                t.u[k][i] = t.u[k][i].min(hi - 1e-15 * hi.abs().max(1.0));
            }
        }
        lin(&mut t.lam[k], &pt.lam[k], &st.dlam[k], a);
        lin(&mut t.s[k], &pt.s[k], &st.ds[k], a);
        lin(&mut t.x[k + 1], &pt.x[k + 1], &st.dx[k], a);
        toward(&mut t.nu[k], &pt.nu[k], &st.nu[k], a);
        toward(&mut t.eta[k], &pt.eta[k], &st.eta[k], a);
        toward(&mut t.zeta[k], &pt.zeta[k], &st.zeta[k], a);
        lin(&mut t.z_lo[k], &pt.z_lo[k], &dz_lo[k], a_du);
        lin(&mut t.z_hi[k], &pt.z_hi[k], &dz_hi[k], a_du);
    }
}

fn finish(
    p: &MpcProblem,
    mut pt: MpcSolution,
    iterations: usize,
    status: SolveStatus,
    res: KktResiduals,
) -> MpcSolution {
    pt.objective = p.objective(&pt.x, &pt.u);
    pt.iterations = iterations;
    pt.status = status;
    pt.residuals = res;
    pt
}
