//! A cost for the pusher instances of the tests (`mpc::instances::pusher_*`): the object to a
//! goal position and yaw, the fingertips to the object, ‖u‖² (the shape of the TriFinger
//! task's eq. 13 with its paper weights; the solver itself knows no task).

use mpc::QuadCost;
use nalgebra::{DMatrix, DVector};

fn state_weights(w_tip: f64, w_obj: f64, w_yaw: f64) -> DMatrix<f64> {
    let mut q = DMatrix::zeros(9, 9);
    for axis in 0..2 {
        q[(axis, axis)] += w_obj;
        for tip in 0..3 {
            let t = 3 + 2 * tip + axis;
            q[(t, t)] += w_tip;
            q[(axis, axis)] += w_tip;
            q[(t, axis)] -= w_tip;
            q[(axis, t)] -= w_tip;
        }
    }
    q[(2, 2)] = w_yaw;
    q
}

/// The pushing cost towards (goal, yaw).
pub fn pushing_cost(goal: [f64; 2], yaw: f64) -> QuadCost {
    let [gx, gy] = goal;
    QuadCost {
        q: state_weights(10.0, 200.0, 0.3),
        r: DMatrix::identity(6, 6) * 200.0,
        q_f: state_weights(6.0, 200.0, 1.5),
        x_ref: DVector::from_vec(vec![gx, gy, yaw, gx, gy, gx, gy, gx, gy]),
    }
}
