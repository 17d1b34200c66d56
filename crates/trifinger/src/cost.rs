//! Goals (eq. 11), the cost C and final cost C_f (eq. 13), the success test (eq. 12).

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::task::{CostWeights, GoalRange};
use crate::{NU, NX};

/// Goal pose of the object: xy position (m) and yaw (rad).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    pub pos: [f64; 2],
    pub yaw: f64,
}

impl Goal {
    /// Uniform in [−0.06, 0.06]² m × [−0.5, 0.5] rad (eq. 11).
    pub fn sample(rng: &mut impl Rng) -> Goal {
        Goal::sample_in(
            &GoalRange {
                pos: 0.06,
                yaw: 0.5,
            },
            rng,
        )
    }

    /// Uniform in [−pos, pos]² × [−yaw, yaw] (draws x, y, yaw in that order).
    pub fn sample_in(range: &GoalRange, rng: &mut impl Rng) -> Goal {
        let mut u = |h: f64| {
            if h > 0.0 {
                rng.random_range(-h..=h)
            } else {
                0.0
            }
        };
        let x = u(range.pos);
        let y = u(range.pos);
        let yaw = u(range.yaw);
        Goal { pos: [x, y], yaw }
    }

    /// [x, y, yaw].
    pub fn to_array(&self) -> [f64; 3] {
        [self.pos[0], self.pos[1], self.yaw]
    }
}

/// Σ_i ‖p_tip_i − p_obj‖².
fn tip_obj_sq(x: &[f64; NX]) -> f64 {
    (0..3)
        .map(|i| (x[3 + 2 * i] - x[0]).powi(2) + (x[4 + 2 * i] - x[1]).powi(2))
        .sum()
}

fn goal_sq(x: &[f64; NX], goal: &Goal) -> (f64, f64) {
    let pos = (x[0] - goal.pos[0]).powi(2) + (x[1] - goal.pos[1]).powi(2);
    let yaw = (x[2] - goal.yaw).powi(2);
    (pos, yaw)
}

/// Stage cost C(x, u) (eq. 13).
pub fn stage_cost(w: &CostWeights, x: &[f64; NX], u: &[f64; NU], goal: &Goal) -> f64 {
    let (pos, yaw) = goal_sq(x, goal);
    let uu: f64 = u.iter().map(|v| v * v).sum();
    w.tip_obj * tip_obj_sq(x) + w.obj_pos * pos + w.obj_yaw * yaw + w.u * uu
}

/// Final cost C_f(x) (eq. 13).
pub fn final_cost(w: &CostWeights, x: &[f64; NX], goal: &Goal) -> f64 {
    let (pos, yaw) = goal_sq(x, goal);
    w.final_tip_obj * tip_obj_sq(x) + w.final_obj_pos * pos + w.final_obj_yaw * yaw
}

/// Position error ‖p_obj − p_goal‖ and yaw error |α − α_goal| (eq. 12).
pub fn goal_errors(x: &[f64; NX], goal: &Goal) -> (f64, f64) {
    let (pos, yaw) = goal_sq(x, goal);
    (pos.sqrt(), yaw.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn costs_match_eq_13_by_hand() {
        let w = CostWeights::default();
        let x = [0.01, -0.02, 0.1, 0.05, 0.0, -0.03, 0.04, -0.03, -0.04];
        let u = [0.01, 0.0, -0.005, 0.0, 0.0, 0.015];
        let g = Goal {
            pos: [0.03, 0.01],
            yaw: -0.2,
        };
        let tips = (0.04f64.powi(2) + 0.02f64.powi(2))
            + (0.04f64.powi(2) + 0.06f64.powi(2))
            + (0.04f64.powi(2) + 0.02f64.powi(2));
        let pos = 0.02f64.powi(2) + 0.03f64.powi(2);
        let yaw = 0.3f64.powi(2);
        let uu = 0.01f64.powi(2) + 0.005f64.powi(2) + 0.015f64.powi(2);
        let c = 10.0 * tips + 200.0 * pos + 0.3 * yaw + 200.0 * uu;
        let cf = 6.0 * tips + 200.0 * pos + 1.5 * yaw;
        assert!((stage_cost(&w, &x, &u, &g) - c).abs() < 1e-12);
        assert!((final_cost(&w, &x, &g) - cf).abs() < 1e-12);
    }

    #[test]
    fn goals_fill_the_box_of_eq_11() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let goals: Vec<Goal> = (0..2000).map(|_| Goal::sample(&mut rng)).collect();
        for g in &goals {
            assert!(g.pos[0].abs() <= 0.06 && g.pos[1].abs() <= 0.06 && g.yaw.abs() <= 0.5);
        }
        let max_x = goals.iter().map(|g| g.pos[0]).fold(f64::MIN, f64::max);
        let min_yaw = goals.iter().map(|g| g.yaw).fold(f64::MAX, f64::min);
        assert!(max_x > 0.059 && min_yaw < -0.49);
    }
}
