//! Rollouts and the rollout buffer (the latest `capacity` rollouts, first in first out).

use serde::{Deserialize, Serialize};
use trifinger::symmetry::{mirror_action, mirror_state};

/// One episode on the task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Goal [x, y, yaw].
    pub goal: [f64; 3],
    /// x_0 .. x_T.
    pub states: Vec<Vec<f64>>,
    /// Executed (clipped) actions u_0 .. u_{T−1}.
    pub actions: Vec<Vec<f64>>,
    /// Rewards r_0 .. r_{T−1} (eq. 14).
    pub rewards: Vec<f64>,
    pub success: bool,
    pub final_pos_err: f64,
    pub final_yaw_err: f64,
    /// The object's largest tilt during the episode (rad; `trifinger::StepInfo::tilt`): above
    /// about 0.3 it has tipped over. 0 in records made before it was kept.
    #[serde(default)]
    pub max_tilt: f64,
    /// MPC solves that failed during the episode (the fallback action was used).
    pub mpc_failures: usize,
    /// The Gaussian policy's sampled (unclipped) actions, when it acted (eq. 6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampled: Option<Vec<Vec<f64>>>,
    /// The Gaussian policy's MPC solution at every step (`None` where the solve failed and
    /// the fallback acted): μ_Θ(x_t) = its first input, and the warm start of PPO's re-solves.
    /// Not serialised (rollouts of the main phase are not kept between iterations).
    #[serde(skip)]
    pub plans: Option<Vec<Option<mpc::MpcSolution>>>,
    /// MuJoCo became unstable (a bad acceleration) during the step after the last recorded
    /// one: the episode stops there, is not a success, and its final errors are the last
    /// recorded state's. Training drops such episodes ([`crate::collect::drop_sim_failures`]);
    /// evaluation counts them as failures.
    #[serde(default, skip_serializing_if = "is_false")]
    pub sim_failed: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl Episode {
    /// Ends the episode at a simulation failure, `x` being the last recorded state.
    pub fn stop_at_sim_failure(&mut self, x: &[f64; trifinger::NX], goal: &trifinger::Goal) {
        let (pos_err, yaw_err) = trifinger::cost::goal_errors(x, goal);
        self.sim_failed = true;
        self.success = false;
        self.final_pos_err = pos_err;
        self.final_yaw_err = yaw_err;
    }

    pub fn len(&self) -> usize {
        self.actions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// The latest rollouts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Buffer {
    pub capacity: usize,
    pub episodes: Vec<Episode>,
}

impl Buffer {
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            episodes: Vec::new(),
        }
    }

    pub fn extend(&mut self, eps: impl IntoIterator<Item = Episode>) {
        self.episodes.extend(eps);
        if self.episodes.len() > self.capacity {
            let drop = self.episodes.len() - self.capacity;
            self.episodes.drain(..drop);
        }
    }

    /// Every transition (x_t, u_t, x_{t+1}) in the buffer, in order; with `mirror`, followed
    /// by their reflections ([`trifinger::symmetry`]) in the same order.
    pub fn transitions(&self, mirror: bool) -> Vec<lcs::Transition> {
        let mut out = Vec::new();
        for ep in &self.episodes {
            for t in 0..ep.len() {
                out.push(lcs::Transition::new(
                    &ep.states[t],
                    &ep.actions[t],
                    &ep.states[t + 1],
                ));
            }
        }
        if mirror {
            for ep in &self.episodes {
                for t in 0..ep.len() {
                    out.push(lcs::Transition::new(
                        &mirror_state(&ep.states[t]),
                        &mirror_action(&ep.actions[t]),
                        &mirror_state(&ep.states[t + 1]),
                    ));
                }
            }
        }
        out
    }

    /// Per-component mean and (population) standard deviation of the buffer's actions, with
    /// `mirror` over the actions and their reflections.
    pub fn action_stats(&self, nu: usize, mirror: bool) -> (Vec<f64>, Vec<f64>) {
        let mut n = 0.0;
        let mut mean = vec![0.0; nu];
        let mut sq = vec![0.0; nu];
        let actions = self.episodes.iter().flat_map(|e| e.actions.iter());
        let reflected: Vec<Vec<f64>> = if mirror {
            actions.clone().map(|u| mirror_action(u).to_vec()).collect()
        } else {
            Vec::new()
        };
        for u in actions.chain(reflected.iter()) {
            n += 1.0;
            for i in 0..nu {
                mean[i] += u[i];
                sq[i] += u[i] * u[i];
            }
        }
        if n == 0.0 {
            return (mean, sq);
        }
        let std = (0..nu)
            .map(|i| {
                let m = mean[i] / n;
                (sq[i] / n - m * m).max(0.0).sqrt()
            })
            .collect();
        (mean.iter().map(|m| m / n).collect(), std)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(k: f64) -> Episode {
        let x = |t: f64| (0..trifinger::NX).map(|i| k + t + 0.1 * i as f64).collect();
        let u = |t: f64| {
            (0..trifinger::NU)
                .map(|i| k - t + 0.01 * i as f64)
                .collect()
        };
        Episode {
            goal: [0.0; 3],
            states: vec![x(0.0), x(1.0), x(2.0)],
            actions: vec![u(0.0), u(1.0)],
            rewards: vec![0.0; 2],
            success: false,
            final_pos_err: 0.0,
            final_yaw_err: 0.0,
            max_tilt: 0.0,
            mpc_failures: 0,
            sampled: None,
            plans: None,
            sim_failed: false,
        }
    }

    #[test]
    fn mirrored_transitions_follow_the_originals_and_centre_the_action_statistics() {
        let mut b = Buffer::new(10);
        b.extend([episode(1.0), episode(-0.5)]);
        let plain = b.transitions(false);
        let both = b.transitions(true);
        assert_eq!(plain.len(), 4);
        assert_eq!(both.len(), 8);
        for (p, m) in plain.iter().zip(&both[4..]) {
            assert_eq!(m.x.as_slice(), mirror_state(p.x.as_slice()));
            assert_eq!(m.u.as_slice(), mirror_action(p.u.as_slice()));
            assert_eq!(m.x_next.as_slice(), mirror_state(p.x_next.as_slice()));
        }
        let (mean, std) = b.action_stats(trifinger::NU, true);
        // The reflection negates fingertip 0's y and swaps fingertips 1 and 2.
        assert!(mean[1].abs() < 1e-15, "{mean:?}");
        assert!((mean[2] - mean[4]).abs() < 1e-15 && (mean[3] + mean[5]).abs() < 1e-15);
        assert!((std[2] - std[4]).abs() < 1e-15 && std.iter().all(|s| *s > 0.0));
        let (mean0, _) = b.action_stats(trifinger::NU, false);
        assert!((mean0[0] - mean[0]).abs() < 1e-15 && mean0[1].abs() > 0.1);
    }
}
