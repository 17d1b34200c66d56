//! Rollouts and the rollout buffer (the latest `capacity` rollouts, first in first out).

use serde::{Deserialize, Serialize};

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

    /// Every transition (x_t, u_t, x_{t+1}) in the buffer, in order.
    pub fn transitions(&self) -> Vec<lcs::Transition> {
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
        out
    }

    /// Per-component mean and (population) standard deviation of the buffer's actions.
    pub fn action_stats(&self, nu: usize) -> (Vec<f64>, Vec<f64>) {
        let mut n = 0.0;
        let mut mean = vec![0.0; nu];
        let mut sq = vec![0.0; nu];
        for u in self.episodes.iter().flat_map(|e| e.actions.iter()) {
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
