//! The buffers of an interior-point run that the solver keeps for its next run
//! ([`Workspace`]), and how they are kept ([`WorkCache`]).

use nalgebra::DVector;

use super::corrector::Corrector;
use crate::kkt::{self, KktFactor};
use crate::problem::{MpcProblem, MpcSolution, ObjectiveScratch};

/// A [`Workspace`] kept between solves: not cloned with the solver (a clone starts empty)
/// and shown only as whether it holds one.
#[derive(Default)]
pub(super) struct WorkCache(pub(super) Option<Box<Workspace>>);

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

/// The buffers of an interior-point run that outlive it: [`NativeSolver`] keeps them for its
/// next run on a problem of the same sizes, so that a solve allocates little more than its
/// solution. [`Ipm::new`] zeroes each of them (or overwrites it from the start point) and
/// loads the problem's blocks into the factorisation, so a reused workspace gives the same
/// iterates, bit for bit, as new buffers.
///
/// [`NativeSolver`]: super::NativeSolver
/// [`Ipm::new`]: super::ipm::Ipm::new
pub(super) struct Workspace {
    /// (H, n_x, n_u, n_λ) of the problem the buffers fit.
    pub(super) dims: (usize, usize, usize, usize),
    /// The line search's trial point.
    pub(super) trial: MpcSolution,
    /// The iterate's stationarity, and the trial point's (the line search's test near
    /// feasibility).
    pub(super) st: kkt::Stationarity,
    pub(super) st_trial: kkt::Stationarity,
    /// Constraints at target ε, at τ, at the trial point.
    pub(super) cons_eps: kkt::Constraints,
    pub(super) cons: kkt::Constraints,
    pub(super) cons_trial: kkt::Constraints,
    /// Σ (the bound barrier's Hessian on u), the barrier objective's gradient on u and x.
    pub(super) sigma: Vec<DVector<f64>>,
    pub(super) g_u: Vec<DVector<f64>>,
    pub(super) g_x: Vec<DVector<f64>>,
    /// The bound duals' step.
    pub(super) dz_lo: Vec<DVector<f64>>,
    pub(super) dz_hi: Vec<DVector<f64>>,
    pub(super) ex: Vec<f64>,
    pub(super) wu: Vec<f64>,
    pub(super) factor: Option<KktFactor>,
    pub(super) step: kkt::Step,
    /// The corrector's buffers (`NativeOptions::corrector`; `None` when off).
    pub(super) corr: Option<Corrector>,
    pub(super) obj: ObjectiveScratch,
}

pub(super) fn dims(p: &MpcProblem) -> (usize, usize, usize, usize) {
    (p.horizon, p.nx(), p.nu(), p.nl())
}

pub(super) fn zero_blocks(v: &mut [DVector<f64>]) {
    v.iter_mut().for_each(|b| b.fill(0.0));
}

impl Workspace {
    /// New buffers for `p`, `trial` a copy of the start point.
    pub(super) fn new(p: &MpcProblem, pt: &MpcSolution, corrector: bool) -> Self {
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
    pub(super) fn reset(&mut self, p: &MpcProblem, pt: &MpcSolution, corrector: bool) {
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
