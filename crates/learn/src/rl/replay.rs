//! GePPO's sample reuse (`ppo.reuse_iters`): the kept episodes and their samples' rejoining.

use serde::{Deserialize, Serialize};

use lcs::LcsParams;

use crate::ppo::{self, MpcContext, Resolve, Sample};
use crate::LearnError;

use super::samples::advantages;
use super::RlRun;

/// A main-phase episode kept for reuse (`ppo.reuse_iters`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReplayEpisode {
    pub goal: [f64; 3],
    /// Its rollout group within its iteration (`ppo.group_size`).
    pub group: usize,
    /// The value network's features of x_0..x_T.
    pub feats: Vec<Vec<f64>>,
    pub rewards: Vec<f64>,
    /// Per step, its PPO sample (`None` where the rollout's solve failed).
    pub steps: Vec<Option<ReplayStep>>,
}

/// One step of a [`ReplayEpisode`]: what [`Sample`] needs beside the advantage.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReplayStep {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    /// log π_old(u|x): the policy that acted.
    pub logp_old: f64,
    pub mu_rollout: Vec<f64>,
    /// The re-solves' warm start (`resolve = "rollout"`): the latest solution at this sample,
    /// at the Θ of the last update it took part in.
    pub warm: Option<mpc::MpcSolution>,
    /// The horizon the action was planned with (`Sample::horizon`); absent in checkpoints
    /// written before `mpc.shrink_horizon`, whose horizon was H.
    #[serde(default)]
    pub horizon: Option<usize>,
}

impl ReplayStep {
    /// What of `sample` is kept for reuse.
    pub(super) fn of(sample: &Sample) -> Self {
        Self {
            x: sample.x.clone(),
            u: sample.u.clone(),
            logp_old: sample.logp_old,
            mu_rollout: sample.mu_rollout.clone(),
            warm: sample.warm.clone(),
            horizon: Some(sample.horizon),
        }
    }
}

impl RlRun {
    /// GePPO: appends the kept iterations' samples, their advantages by GAE with the current
    /// V_φ; a reused sample's clip is centred at π_θk/π_old, its log π_θk by a re-solve at Θ_k
    /// (warm from its latest solution, which the kept copy then follows); a failed re-solve
    /// drops the sample. Returns the failed re-solves.
    pub(super) fn add_reused_samples(
        &mut self,
        ctx: &MpcContext<'_>,
        params: &LcsParams,
        log_std: &[f64],
        samples: &mut Vec<Sample>,
    ) -> Result<usize, LearnError> {
        let s = self.cfg.ppo.clone();
        let n_fresh = samples.len();
        let mut reused_at = Vec::new();
        for (b, batch) in self.replay.iter().enumerate() {
            let inputs: Vec<_> = batch
                .iter()
                .map(|e| (e.feats.as_slice(), e.rewards.as_slice(), e.group))
                .collect();
            let est = advantages(&self.value, &inputs, &s);
            for (j, (e, (adv, _))) in batch.iter().zip(est).enumerate() {
                for (t, st) in e.steps.iter().enumerate() {
                    let Some(st) = st else { continue };
                    samples.push(Sample {
                        x: st.x.clone(),
                        goal: e.goal,
                        u: st.u.clone(),
                        logp_old: st.logp_old,
                        logp_k: None,
                        adv: adv[t],
                        mu_rollout: st.mu_rollout.clone(),
                        warm: st.warm.clone(),
                        horizon: st.horizon.unwrap_or(ctx.horizon),
                    });
                    reused_at.push((b, j, t));
                }
            }
        }
        if reused_at.is_empty() {
            return Ok(0);
        }
        let warm_resolve = s.resolve == Resolve::Rollout;
        let old: Vec<&Sample> = samples[n_fresh..].iter().collect();
        let at_k = ppo::ppo_loss_and_solutions(ctx, params, log_std, &old, s.clip)?;
        let mut keep = vec![true; samples.len()];
        for (n, (r, &(b, j, t))) in at_k.per_sample.into_iter().zip(&reused_at).enumerate() {
            let sample = &mut samples[n_fresh + n];
            match r {
                Some((logp, sol)) => {
                    sample.logp_k = Some(logp);
                    if warm_resolve {
                        let step = self.replay[b][j].steps[t].as_mut().expect("kept step");
                        step.warm = Some(sol.clone());
                        sample.warm = Some(sol);
                    }
                }
                None => keep[n_fresh + n] = false,
            }
        }
        let mut n = 0;
        samples.retain(|_| {
            n += 1;
            keep[n - 1]
        });
        Ok(at_k.failures)
    }
}
