//! The LCS-MPC policy: the first action of the LCS-MPC solution (paper eq. 3) for the
//! current state and goal, warm-started from the shifted previous solution.

use nalgebra::DVector;

use mpc::{MpcError, MpcProblem, MpcSolution, MpcSolver, Planner};

use crate::config::{MpcSettings, Solver};
use crate::cost::{quad_cost, x_ref_for_goal};
use crate::LearnError;

/// What asking for IPOPT says in a build without it (the standalone Python wheel).
pub const NO_IPOPT: &str =
    "mpc.solver = \"ipopt\": this build has no IPOPT (the standalone Python wheel \
     is built without it; the native solver needs none). For IPOPT, build from a clone: bash \
     scripts/setup.sh (Debian's coinor-libipopt-dev), then pip install ./crates/py";

/// A solver by name (`native`, `ipopt`), with default options.
pub fn make_solver(name: &str) -> Result<Box<dyn MpcSolver>, LearnError> {
    solver_for(&MpcSettings {
        solver: name
            .parse()
            .map_err(|e| LearnError::Config(format!("mpc.solver: {e}")))?,
        ..MpcSettings::default()
    })
}

/// The solver `settings` names, with its options.
pub fn solver_for(settings: &MpcSettings) -> Result<Box<dyn MpcSolver>, LearnError> {
    match settings.solver {
        Solver::Native => Ok(Box::new(mpc::NativeSolver::new(settings.native.clone()))),
        #[cfg(feature = "ipopt")]
        Solver::Ipopt => Ok(Box::new(mpc::ipopt::IpoptSolver::new(
            mpc::ipopt::IpoptOptions::default(),
        ))),
        #[cfg(not(feature = "ipopt"))]
        Solver::Ipopt => Err(LearnError::Config(NO_IPOPT.into())),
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

/// μ_Θ(x): the LCS-MPC mean action, planned along an episode by [`mpc::Planner`] (warm
/// starts from the shifted previous plan, a counted fallback to it when a solve fails).
pub struct MpcPolicy {
    problem: MpcProblem,
    weights: trifinger::CostWeights,
    planner: Planner<Box<dyn MpcSolver>>,
    /// H, the configured horizon.
    horizon: usize,
    /// T with `mpc.shrink_horizon` ([`MpcPolicy::for_episodes`]): step t plans
    /// min(H, T − t) steps ahead.
    episode_len: Option<usize>,
    shrink: bool,
    /// Steps planned since the last [`MpcPolicy::reset`].
    t: usize,
}

impl MpcPolicy {
    /// `weights` are the task's; the MPC plans with `settings.plan_cost` applied to them.
    pub fn new(
        lcs: lcs::Lcs,
        weights: &trifinger::CostWeights,
        settings: &MpcSettings,
        bounds: &Bounds,
    ) -> Result<Self, LearnError> {
        // `[mpc.plan_cost]`: the planner's own weights where given (the reward keeps the task's).
        let weights = settings.plan_cost.apply(weights);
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
            planner: Planner::new(solver_for(settings)?),
            horizon: settings.horizon,
            episode_len: None,
            shrink: settings.shrink_horizon,
            t: 0,
        })
    }

    /// The policy of episodes of T steps: with `mpc.shrink_horizon`, step t (counted from
    /// [`MpcPolicy::reset`]) plans min(H, T − t) steps ahead; otherwise nothing changes.
    pub fn for_episodes(mut self, episode_len: usize) -> Self {
        self.episode_len = self.shrink.then_some(episode_len);
        self
    }

    /// The horizon the next step plans with.
    pub fn next_horizon(&self) -> usize {
        match self.episode_len {
            Some(t_end) => self.horizon.min(t_end.saturating_sub(self.t)).max(1),
            None => self.horizon,
        }
    }

    /// Solves that failed since construction (in [`MpcPolicy::act`] each replaced by the
    /// fallback action).
    pub fn failures(&self) -> usize {
        self.planner.failures
    }

    /// Forgets the warm start (call at the start of an episode).
    pub fn reset(&mut self) {
        self.planner.reset();
        self.t = 0;
    }

    /// The problem at state x for goal g.
    fn set(&mut self, x: &[f64], goal: &trifinger::Goal) {
        self.problem.x0 = DVector::from_column_slice(x);
        self.problem.cost = quad_cost(&self.weights, x_ref_for_goal(goal.pos, goal.yaw));
        self.problem.horizon = self.next_horizon();
    }

    /// The problem [`MpcPolicy::solve`] solves at (x, goal), without solving it.
    pub fn problem_at(&mut self, x: &[f64], goal: &trifinger::Goal) -> &MpcProblem {
        self.set(x, goal);
        &self.problem
    }

    /// Solves the MPC at (x, goal), warm-started; the error is returned to the caller.
    pub fn solve(&mut self, x: &[f64], goal: &trifinger::Goal) -> Result<MpcSolution, MpcError> {
        self.set(x, goal);
        self.t += 1;
        self.planner.solve(&self.problem)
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
        self.set(x, goal);
        self.t += 1;
        match self.planner.plan(&self.problem) {
            Ok(plan) => (plan.u0.as_slice().to_vec(), plan.solution),
            Err(_) => (vec![0.0; self.problem.nu()], None),
        }
    }

    pub fn problem(&self) -> &MpcProblem {
        &self.problem
    }
}
