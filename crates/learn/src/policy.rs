//! The LCS-MPC policy: the first action of the LCS-MPC solution (paper eq. 3) for the
//! current state and goal, warm-started from the shifted previous solution.

use nalgebra::DVector;

use mpc::{MpcError, MpcProblem, MpcSolution, MpcSolver};

use crate::config::MpcSettings;
use crate::cost::{quad_cost, x_ref_for_goal};
use crate::LearnError;

/// A solver by name (`native`, `ipopt`), with default options.
pub fn make_solver(name: &str) -> Result<Box<dyn MpcSolver>, LearnError> {
    solver_for(&MpcSettings {
        solver: name.into(),
        ..MpcSettings::default()
    })
}

/// The solver `settings` names, with its options.
pub fn solver_for(settings: &MpcSettings) -> Result<Box<dyn MpcSolver>, LearnError> {
    match settings.solver.as_str() {
        "native" => Ok(Box::new(mpc::NativeSolver::new(mpc::NativeOptions {
            mu_init_warm: settings.native_mu_warm,
            warm_entry: settings.native_warm,
            ..mpc::NativeOptions::default()
        }))),
        "ipopt" => Ok(Box::new(mpc::ipopt::IpoptSolver::new(
            mpc::ipopt::IpoptOptions::default(),
        ))),
        other => Err(LearnError::Config(format!(
            "mpc.solver: unknown solver {other:?} (known: native, ipopt)"
        ))),
    }
}

/// Input bounds of the MPC, the same at every stage.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bounds {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

impl Bounds {
    pub fn symmetric(nu: usize, b: f64) -> Self {
        Self {
            lo: vec![-b; nu],
            hi: vec![b; nu],
        }
    }
}

/// μ_Θ(x): the LCS-MPC mean action, with its solver and warm start.
pub struct MpcPolicy {
    problem: MpcProblem,
    weights: trifinger::CostWeights,
    solver: Box<dyn MpcSolver>,
    warm: Option<MpcSolution>,
    /// Solves that failed since construction (each replaced by the fallback action).
    pub failures: usize,
}

impl MpcPolicy {
    pub fn new(
        lcs: lcs::Lcs,
        weights: &trifinger::CostWeights,
        settings: &MpcSettings,
        bounds: &Bounds,
    ) -> Result<Self, LearnError> {
        let weights = weights.clone();
        let nx = lcs.a.nrows();
        let cost = quad_cost(&weights, x_ref_for_goal([0.0, 0.0], 0.0));
        let problem = MpcProblem::new(
            lcs,
            cost,
            settings.horizon,
            DVector::zeros(nx),
            DVector::from_column_slice(&bounds.lo),
            DVector::from_column_slice(&bounds.hi),
            settings.epsilon,
        )?;
        Ok(Self {
            problem,
            weights,
            solver: solver_for(settings)?,
            warm: None,
            failures: 0,
        })
    }

    /// Forgets the warm start (call at the start of an episode).
    pub fn reset(&mut self) {
        self.warm = None;
    }

    /// The problem at state x for goal g.
    fn set(&mut self, x: &[f64], goal: &trifinger::Goal) {
        self.problem.x0 = DVector::from_column_slice(x);
        self.problem.cost = quad_cost(&self.weights, x_ref_for_goal(goal.pos, goal.yaw));
    }

    /// The problem [`MpcPolicy::solve`] solves at (x, goal), without solving it.
    pub fn problem_at(&mut self, x: &[f64], goal: &trifinger::Goal) -> &MpcProblem {
        self.set(x, goal);
        &self.problem
    }

    /// Solves the MPC at (x, goal); the error is returned to the caller.
    pub fn solve(&mut self, x: &[f64], goal: &trifinger::Goal) -> Result<MpcSolution, MpcError> {
        self.set(x, goal);
        let warm = self.warm.as_ref().map(|w| w.shifted());
        let sol = self.solver.solve(&self.problem, warm.as_ref())?;
        self.warm = Some(sol.clone());
        Ok(sol)
    }

    /// The action μ_Θ(x). A failed solve is counted and replaced by the previous plan's next
    /// action (or zero when there is none), never by an unconverged iterate.
    pub fn act(&mut self, x: &[f64], goal: &trifinger::Goal) -> Vec<f64> {
        self.act_with_plan(x, goal).0
    }

    /// [`MpcPolicy::act`] and the converged solution it came from (`None` for a fallback).
    pub fn act_with_plan(
        &mut self,
        x: &[f64],
        goal: &trifinger::Goal,
    ) -> (Vec<f64>, Option<MpcSolution>) {
        match self.solve(x, goal) {
            Ok(sol) => (sol.u[0].as_slice().to_vec(), Some(sol)),
            Err(_) => {
                self.failures += 1;
                let fallback = match self.warm.take() {
                    Some(prev) if prev.u.len() > 1 => {
                        let s = prev.shifted();
                        let u = s.u[0].as_slice().to_vec();
                        self.warm = Some(s);
                        u
                    }
                    _ => vec![0.0; self.problem.nu()],
                };
                (fallback, None)
            }
        }
    }

    pub fn problem(&self) -> &MpcProblem {
        &self.problem
    }
}
