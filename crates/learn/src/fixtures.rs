//! The TriFinger-like MPC problem of tests and benchmarks: the pusher LCS of
//! [`mpc::instances`] with the task's cost (eq. 13, the paper's weights, [`crate::cost`]).

use lcs::LcsParams;
use mpc::instances::pusher_problem;
use mpc::MpcProblem;
use nalgebra::DVector;

use crate::cost::{quad_cost, x_ref_for_goal};

/// The pusher at state x0 with the paper's TriFinger cost for a goal, horizon H, ±0.015 m bounds.
pub fn trifinger_problem(
    params: &LcsParams,
    x0: DVector<f64>,
    goal: [f64; 2],
    yaw: f64,
    horizon: usize,
) -> MpcProblem {
    pusher_problem(
        params,
        x0,
        quad_cost(
            &trifinger::CostWeights::default(),
            x_ref_for_goal(goal, yaw),
        ),
        horizon,
    )
}
