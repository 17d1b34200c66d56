//! One interior-point run: its state ([`Ipm`]), its set-up from a starting point, and its
//! iterations (the active-set iteration first where a warm start asks for it), up to
//! convergence, an acceptable point or failure.

use super::active_set;
use super::options::{
    NativeOptions, Schedule, WarmEntry, ACTIVE_SET_MAX_BACKOFF, ACTIVE_SET_SETTLE,
    ACTIVE_SET_STEPS, FAST, MONOTONE,
};
use super::start::{cold_start, warm_start};
use super::workspace::{dims, Workspace};
use crate::kkt;
use crate::problem::{ActiveSetRecord, KktResiduals, MpcProblem, MpcSolution, SolveStatus};
use crate::MpcError;

/// One interior-point run from one starting point; on failure, the iterations spent. With
/// `barrier = Some(μ_s)` the barrier problem at fixed μ_s (τ = ε, converged when the barrier
/// problem's KKT error is below `tol`). `work`: the buffers of an earlier run, taken and left
/// there again for the next.
///
/// Each iteration: [`Ipm::residuals`] (converged?), [`Ipm::update_barrier`],
/// [`Ipm::newton_rhs`], [`Ipm::factorise`], [`Ipm::solve_step`],
/// [`Ipm::fraction_to_boundary`], [`Ipm::line_search`], [`Ipm::accept`].
pub(super) fn run_ipm(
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
    let (spent, record) = match active_set_first(ipm, p, warm, o, barrier) {
        Ok(sol) => return Ok(sol),
        Err(tried) => tried,
    };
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

/// [`ipm_loop`]'s start: with `NativeOptions::active_set`, a warm start (not of the barrier
/// problem) first tries the active-set iteration, unless the backoff skips it. `Ok`: its
/// converged solution; `Err`: the steps it spent and what the solution records of the active
/// set.
fn active_set_first(
    ipm: &mut Ipm,
    p: &MpcProblem,
    warm: Option<&MpcSolution>,
    o: &NativeOptions,
    barrier: Option<f64>,
) -> Result<MpcSolution, (usize, ActiveSetRecord)> {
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
    Err((spent, record))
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
pub(super) struct Ipm<'a> {
    pub(super) p: &'a MpcProblem,
    pub(super) sched: Schedule,
    pub(super) mu_min: f64,
    /// τ = ε whatever μ (the barrier problem at fixed μ).
    pub(super) fixed_tau: bool,
    /// μ: the bound barrier; τ = max(ε, μ) the complementarity target.
    pub(super) mu: f64,
    /// ℓ1 merit penalty ρ, the last inertia correction δ.
    pub(super) rho: f64,
    pub(super) delta_last: f64,
    /// Consecutive iterations whose step collapsed below 1e-8.
    pub(super) stalled: usize,
    /// The barrier objective of `pt` at a μ, (μ, value), from the line search that made `pt`
    /// (the next line search's φ(0) while μ stays).
    pub(super) f_pt: Option<(f64, f64)>,
    /// `cons_trial` holds the dynamics and s-definition residuals of `pt` (the line search's
    /// last trial point became it), which do not depend on τ.
    pub(super) cons_of_pt: bool,
    pub(super) pt: MpcSolution,
    /// The buffers every Newton step reuses (kept by the solver for its next run).
    pub(super) w: Box<Workspace>,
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
