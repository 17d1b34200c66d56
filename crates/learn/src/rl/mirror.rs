//! `ppo.mirror_samples`: every sample's reflection joins the batch.

use lcs::LcsParams;

use crate::ppo::{self, MpcContext, Resolve, Sample};
use crate::LearnError;

use super::RlRun;

/// What `ppo.mirror_samples` added.
pub(super) struct Mirrored {
    pub(super) added: usize,
    pub(super) failures: usize,
    /// Mean over the added samples of the RMS of (μ_Θk(Mx) − M μ_rollout(x)) / σ: how far the
    /// model is from planning the mirror image of what it planned.
    pub(super) gap: f64,
}

impl RlRun {
    /// `ppo.mirror_samples`: appends each sample's reflection (state, goal and action
    /// mirrored, the same advantage), its log π_old and warm start from a cold solve at Θ_k at
    /// the reflected state; a failed solve drops it.
    pub(super) fn add_mirrored_samples(
        &self,
        ctx: &MpcContext<'_>,
        params: &LcsParams,
        log_std: &[f64],
        samples: &mut Vec<Sample>,
    ) -> Result<Mirrored, LearnError> {
        use trifinger::symmetry::{mirror_action, mirror_state};
        let mirrored: Vec<Sample> = samples
            .iter()
            .map(|x| Sample {
                x: mirror_state(&x.x).to_vec(),
                goal: [x.goal[0], -x.goal[1], -x.goal[2]],
                u: mirror_action(&x.u).to_vec(),
                logp_old: 0.0,
                logp_k: None,
                adv: x.adv,
                mu_rollout: Vec::new(),
                warm: None,
                horizon: x.horizon,
            })
            .collect();
        let refs: Vec<&Sample> = mirrored.iter().collect();
        let at_k = ppo::ppo_loss_and_solutions(ctx, params, log_std, &refs, self.cfg.ppo.clip)?;
        let warm_resolve = self.cfg.ppo.resolve == Resolve::Rollout;
        let n = samples.len();
        let (mut gap, mut n_gap) = (0.0, 0usize);
        for (k, (mut m, r)) in mirrored.into_iter().zip(at_k.per_sample).enumerate() {
            let Some((logp, sol)) = r else { continue };
            m.logp_old = logp;
            m.mu_rollout = sol.u[0].as_slice().to_vec();
            // The model's asymmetry here: μ_Θk(Mx) against M μ_rollout(x), in σ.
            let reflected = mirror_action(&samples[k].mu_rollout);
            let sq: f64 = (0..log_std.len())
                .map(|j| ((m.mu_rollout[j] - reflected[j]) / log_std[j].exp()).powi(2))
                .sum();
            gap += (sq / log_std.len() as f64).sqrt();
            n_gap += 1;
            m.warm = warm_resolve.then_some(sol);
            samples.push(m);
        }
        Ok(Mirrored {
            added: samples.len() - n,
            failures: at_k.failures,
            gap: gap / n_gap.max(1) as f64,
        })
    }
}
