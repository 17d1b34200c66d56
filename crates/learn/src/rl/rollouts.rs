//! Algorithm 2 line 2: an iteration's rollouts of the Gaussian LCS-MPC policy.

use trifinger::Task;

use crate::collect::{Behaviour, EpisodeSpec};
use crate::policy::Bounds;
use crate::seeds::{self, Purpose};
use crate::LearnError;

use super::RlRun;

/// Algorithm 2 line 2's rollouts of one iteration (complete episodes only).
pub(super) struct Rollouts {
    pub(super) episodes: Vec<crate::buffer::Episode>,
    /// Each episode's rollout group (`ppo.group_size`).
    pub(super) groups: Vec<usize>,
    pub(super) sim_failures: usize,
    pub(super) mpc_failures: usize,
    /// The rollouts' CPU: the planner's and the environment's.
    pub(super) cpu: crate::collect::StepCpu,
}

impl Rollouts {
    pub(super) fn mean_return(&self) -> f64 {
        self.episodes
            .iter()
            .map(|e| e.rewards.iter().sum::<f64>())
            .sum::<f64>()
            / self.episodes.len().max(1) as f64
    }
    pub(super) fn success_rate(&self) -> f64 {
        self.episodes.iter().filter(|e| e.success).count() as f64
            / self.episodes.len().max(1) as f64
    }
}

impl RlRun {
    /// Algorithm 2 line 2: this iteration's rollouts of the Gaussian LCS-MPC policy; rollout
    /// groups of `group_size` share the episode seed (start and goal), not the noise.
    pub(super) fn rollouts(
        &self,
        task: &Task,
        lcs_now: &lcs::Lcs,
        bounds: &Bounds,
        log_std: &[f64],
    ) -> Result<Rollouts, LearnError> {
        let s = &self.cfg.ppo;
        let i = self.iter as u64;
        let group_of = |k: usize| k / s.group_size;
        let specs: Vec<EpisodeSpec> = (0..s.rollouts_per_iter)
            .map(|k| {
                let g = if s.group_size > 1 { group_of(k) } else { k };
                EpisodeSpec {
                    seed: seeds::derive(self.cfg.seed, Purpose::Rollout, i, g as u64),
                    goal: None,
                    noise_seed: (s.group_size > 1)
                        .then(|| seeds::derive(self.cfg.seed, Purpose::Noise, i, k as u64)),
                }
            })
            .collect();
        let settings = self.mpc_settings();
        let behaviour = Behaviour::Gaussian {
            lcs: lcs_now,
            settings: &settings,
            bounds,
            log_std,
        };
        let (eps, cpu) = crate::collect::collect_timed(task, behaviour, &specs)?;
        let mut out = Rollouts {
            episodes: Vec::new(),
            groups: Vec::new(),
            sim_failures: 0,
            mpc_failures: 0,
            cpu,
        };
        for (k, e) in eps.into_iter().enumerate() {
            // Training data holds complete episodes only.
            if e.sim_failed {
                out.sim_failures += 1;
            } else {
                out.groups.push(group_of(k));
                out.episodes.push(e);
            }
        }
        out.mpc_failures = out.episodes.iter().map(|e| e.mpc_failures).sum();
        Ok(out)
    }
}
