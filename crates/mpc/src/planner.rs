//! Receding-horizon use of a solver: warm starts from the previous plan, and a counted
//! fallback to the previous plan (shifted) when a solve fails, so a failure never becomes a
//! silent garbage action.

use nalgebra::DVector;

use crate::problem::{MpcProblem, MpcSolution};
use crate::{MpcError, MpcSolver};

/// Where a planned action came from.
#[derive(Clone, Debug)]
pub enum PlanSource {
    /// A converged solve of this step's problem.
    Solved,
    /// The solve failed; the action is the previous plan's next input (the error says why).
    Fallback(String),
}

/// The action for one control step.
#[derive(Clone, Debug)]
pub struct Plan {
    /// u₀ to apply.
    pub u0: DVector<f64>,
    pub source: PlanSource,
    /// The converged solution when `source` is [`PlanSource::Solved`] (for sensitivities).
    pub solution: Option<MpcSolution>,
}

/// A solver used step after step along one episode.
pub struct Planner<S: MpcSolver> {
    pub solver: S,
    last: Option<MpcSolution>,
    /// Solves that failed (the fallback was used or no plan existed).
    pub failures: usize,
    pub solves: usize,
}

impl<S: MpcSolver> Planner<S> {
    pub fn new(solver: S) -> Self {
        Self {
            solver,
            last: None,
            failures: 0,
            solves: 0,
        }
    }

    /// Forgets the previous plan (call at the start of an episode).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Solves `p` warm-started from the previous plan; on failure falls back to the previous
    /// plan shifted by one step. Errors only if the solve fails and there is no previous plan
    /// (or the problem itself is invalid).
    pub fn plan(&mut self, p: &MpcProblem) -> Result<Plan, MpcError> {
        p.validate()?;
        match self.solve_valid(p) {
            Ok(sol) => Ok(Plan {
                u0: sol.u[0].clone(),
                source: PlanSource::Solved,
                solution: Some(sol),
            }),
            // `solve` counted the failure and kept the previous plan.
            Err(e) => {
                log::debug!("solve {} failed, the previous plan acts: {e}", self.solves);
                let Some(prev) = self.warm_start(p) else {
                    self.last = None;
                    return Err(e);
                };
                let u0 = prev.u[0].clone();
                self.last = Some(prev);
                Ok(Plan {
                    u0,
                    source: PlanSource::Fallback(e.to_string()),
                    solution: None,
                })
            }
        }
    }
}

impl<S: MpcSolver> Planner<S> {
    /// The previous plan shifted by one step, when it fits `p`: the same horizon, or one step
    /// shorter (a horizon that shrinks towards the episode's end: the shifted plan without its
    /// repeated last stage).
    fn warm_start(&self, p: &MpcProblem) -> Option<MpcSolution> {
        let l = self.last.as_ref()?;
        let h = l.u.len();
        if h != p.horizon && h != p.horizon + 1 {
            return None;
        }
        Some(l.shifted_to(p.horizon)).filter(|w| w.check_fits(p).is_ok())
    }

    /// Solves `p` warm-started from the previous plan, without the fallback: a failed solve
    /// is counted and returned, and the previous plan stays.
    pub fn solve(&mut self, p: &MpcProblem) -> Result<MpcSolution, MpcError> {
        p.validate()?;
        self.solve_valid(p)
    }

    /// [`Planner::solve`] of a problem already validated.
    fn solve_valid(&mut self, p: &MpcProblem) -> Result<MpcSolution, MpcError> {
        self.solves += 1;
        let warm = self.warm_start(p);
        match self.solver.solve(p, warm.as_ref()) {
            Ok(sol) => {
                self.last = Some(sol.clone());
                Ok(sol)
            }
            Err(e) => {
                self.failures += 1;
                Err(e)
            }
        }
    }
}

/// Tries `primary`, and on failure `secondary` (e.g. native, then IPOPT).
pub struct Fallback<A: MpcSolver, B: MpcSolver> {
    pub primary: A,
    pub secondary: B,
    /// How many solves needed the secondary solver.
    pub fallbacks: usize,
}

impl<A: MpcSolver, B: MpcSolver> Fallback<A, B> {
    pub fn new(primary: A, secondary: B) -> Self {
        Self {
            primary,
            secondary,
            fallbacks: 0,
        }
    }
}

impl<A: MpcSolver, B: MpcSolver> MpcSolver for Fallback<A, B> {
    fn name(&self) -> &'static str {
        self.primary.name()
    }

    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&MpcSolution>,
    ) -> Result<MpcSolution, MpcError> {
        match self.primary.solve(p, warm) {
            Ok(s) => Ok(s),
            Err(MpcError::NotConverged { .. }) => {
                self.fallbacks += 1;
                self.secondary.solve(p, warm)
            }
            Err(e) => Err(e),
        }
    }
}
