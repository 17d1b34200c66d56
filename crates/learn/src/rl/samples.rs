//! Algorithm 2 line 3: the PPO samples of an iteration's rollouts, their advantages (eq. 5's
//! GAE or a group estimator) and the batch the update steps over.

use lcs::LcsParams;
use trifinger::Task;

use crate::gaussian;
use crate::ppo::{self, Advantage, MpcContext, PpoSettings, Resolve, Sample};
use crate::value::{value_features, ValueNet};
use crate::LearnError;

use super::mirror::Mirrored;
use super::replay::{ReplayEpisode, ReplayStep};
use super::rollouts::Rollouts;
use super::RlRun;

/// A_t of each episode (eq. 5's GAE with V_φ, or `ppo.advantage`'s group estimator), and per
/// episode V_φ(x_0..x_T) (V(x_T) = 0: the end is terminal) and GAE's own A_t. `episodes`: the
/// value features of x_0..x_T, the rewards and the group of each.
#[allow(clippy::type_complexity)]
pub(super) fn advantages(
    value: &ValueNet,
    episodes: &[(&[Vec<f64>], &[f64], usize)],
    s: &PpoSettings,
) -> Vec<(Vec<f64>, (Vec<f64>, Vec<f64>))> {
    let gae: Vec<(Vec<f64>, Vec<f64>)> = episodes
        .iter()
        .map(|(f, r, _)| {
            let mut v: Vec<f64> = f.iter().map(|fi| value.value(fi)).collect();
            *v.last_mut().expect("V(x_T)") = 0.0;
            let a = ppo::gae(r, &v, s.gamma, s.gae_lambda);
            (v, a)
        })
        .collect();
    let mut adv: Vec<Vec<f64>> = gae.iter().map(|(_, a)| a.clone()).collect();
    if s.advantage != Advantage::Gae {
        // Per group: the quantity whose leave-one-out mean is the baseline.
        let own: Vec<Vec<f64>> = match s.advantage {
            Advantage::Rloo => episodes
                .iter()
                .map(|(_, r, _)| ppo::returns_to_go(r, s.gamma))
                .collect(),
            _ => adv.clone(),
        };
        let mut seen: Vec<usize> = episodes.iter().map(|e| e.2).collect();
        seen.dedup();
        for g in seen {
            let members: Vec<usize> = (0..episodes.len())
                .filter(|&j| episodes[j].2 == g)
                .collect();
            let vals: Vec<&[f64]> = members.iter().map(|&j| own[j].as_slice()).collect();
            for (&j, base) in members.iter().zip(ppo::leave_one_out(&vals)) {
                for (t, b) in base.into_iter().enumerate() {
                    // A lone member (the others' simulation failed) keeps GAE's A_t.
                    if let Some(b) = b {
                        adv[j][t] = own[j][t] - b;
                    }
                }
            }
        }
    }
    adv.into_iter().zip(gae).collect()
}

/// Algorithm 2 line 3's samples of this iteration's rollouts.
pub(super) struct Fresh {
    pub(super) samples: Vec<Sample>,
    /// V_φ's inputs and targets R_t, and V_φ(x_t) before its fit.
    pub(super) feats: Vec<Vec<f64>>,
    pub(super) returns: Vec<f64>,
    pub(super) values_old: Vec<f64>,
    /// The episodes kept for reuse (`ppo.reuse_iters`).
    pub(super) kept: Vec<ReplayEpisode>,
    /// Failed cold re-solves of μ_old.
    pub(super) failures: usize,
}

/// One main-phase iteration's batch (Algorithm 2 line 3).
pub(super) struct Batch {
    /// This iteration's samples (the first `n_fresh`, reflections included), then the
    /// `n_reused` kept ones.
    pub(super) samples: Vec<Sample>,
    pub(super) n_fresh: usize,
    pub(super) n_reused: usize,
    /// V_φ's inputs and targets R_t, and V_φ(x_t) before its fit.
    pub(super) feats: Vec<Vec<f64>>,
    pub(super) returns: Vec<f64>,
    pub(super) values_old: Vec<f64>,
    /// The episodes kept for reuse (`ppo.reuse_iters`).
    pub(super) kept: Vec<ReplayEpisode>,
    /// Failed cold re-solves of μ_old (MPC failures).
    pub(super) failures: usize,
    /// Failed re-solves of reused and reflected samples (dropped from the batch).
    pub(super) ppo_failures: usize,
    pub(super) mirrored: Option<Mirrored>,
    pub(super) vio_data: lcs::Dataset,
    pub(super) grad_norm_vio: f64,
    /// L_PPO and its figures on the fresh samples at Θ_k.
    pub(super) before: ppo::PpoLoss,
}

impl RlRun {
    /// Algorithm 2 line 3's batch: the rollouts' samples (their reflections with
    /// `mirror_samples`), the kept iterations' (`reuse_iters`), advantages normalised
    /// (`norm_adv`); L_vio's data; the diagnostics at Θ_k.
    pub(super) fn batch(
        &mut self,
        task: &Task,
        rollouts: &Rollouts,
        ctx: &MpcContext<'_>,
        params: &LcsParams,
        log_std: &[f64],
    ) -> Result<Batch, LearnError> {
        let s = self.cfg.ppo.clone();
        let fresh = self.fresh_samples(task, rollouts, ctx, &params.to_lcs(), log_std)?;
        let Fresh {
            mut samples,
            feats,
            returns,
            values_old,
            kept,
            failures,
        } = fresh;
        let mirrored = if s.mirror_samples {
            Some(self.add_mirrored_samples(ctx, params, log_std, &mut samples)?)
        } else {
            None
        };
        let n_fresh = samples.len();
        // GePPO: the kept iterations' samples, centred at π_θk/π_old.
        let reuse_failures = self.add_reused_samples(ctx, params, log_std, &mut samples)?;
        if s.norm_adv {
            let mut a: Vec<f64> = samples.iter().map(|x| x.adv).collect();
            ppo::normalise(&mut a);
            for (x, ai) in samples.iter_mut().zip(a) {
                x.adv = ai;
            }
        }
        // L_vio's data (eq. 7, used when β < 1): this iteration's transitions; its gradient at
        // Θ_k beside L_PPO's (for β).
        let transitions: Vec<lcs::Transition> = rollouts
            .episodes
            .iter()
            .flat_map(|e| {
                (0..e.len()).map(move |t| {
                    lcs::Transition::new(&e.states[t], &e.actions[t], &e.states[t + 1])
                })
            })
            .collect();
        let vio_data = lcs::Dataset::new(trifinger::NX, trifinger::NU, &transitions)?;
        let (_, g_vio0) = lcs::violation_loss_and_grad(params, &vio_data, &self.cfg.vio)?;
        // Diagnostics at Θ_k: the new samples' surrogate and KL (0 and 0 when π_old is the
        // policy that acted), pinned first actions, the re-solve's distance from the rollout's μ.
        let all: Vec<&Sample> = samples[..n_fresh].iter().collect();
        let before = ppo::ppo_loss(ctx, params, log_std, &all, s.clip, false)?;
        Ok(Batch {
            n_reused: samples.len() - n_fresh,
            samples,
            n_fresh,
            feats,
            returns,
            values_old,
            kept,
            failures,
            ppo_failures: reuse_failures + mirrored.as_ref().map_or(0, |m| m.failures),
            mirrored,
            vio_data,
            grad_norm_vio: g_vio0.iter().map(|g| g * g).sum::<f64>().sqrt(),
            before,
        })
    }

    /// The PPO samples of this iteration's rollouts (μ_old from the rollout's solution, or a
    /// cold re-solve at Θ_k), V_φ's inputs and targets, and the episodes to keep for reuse.
    pub(super) fn fresh_samples(
        &self,
        task: &Task,
        rollouts: &Rollouts,
        ctx: &MpcContext<'_>,
        lcs_now: &lcs::Lcs,
        log_std: &[f64],
    ) -> Result<Fresh, LearnError> {
        let s = &self.cfg.ppo;
        let warm_resolve = s.resolve == Resolve::Rollout;
        let episodes = &rollouts.episodes;
        let mu_old = if warm_resolve {
            Vec::new()
        } else {
            cold_means(ctx, lcs_now, episodes)
        };
        let ep_feats = episode_features(task, episodes);
        let est = advantages(
            &self.value,
            &ep_feats
                .iter()
                .zip(episodes)
                .zip(&rollouts.groups)
                .map(|((f, e), &g)| (f.as_slice(), e.rewards.as_slice(), g))
                .collect::<Vec<_>>(),
            s,
        );
        let mut out = Fresh {
            samples: Vec::new(),
            feats: Vec::new(),
            returns: Vec::new(),
            values_old: Vec::new(),
            kept: Vec::new(),
            failures: 0,
        };
        let mut k = 0;
        for (((e, f), (adv, (v, gae_adv))), &group) in
            episodes.iter().zip(ep_feats).zip(est).zip(&rollouts.groups)
        {
            let mut steps = Vec::new();
            let sampled = e.sampled.as_ref().expect("Gaussian rollouts record u");
            let plans = e
                .plans
                .as_ref()
                .expect("Gaussian rollouts record their plans");
            for t in 0..e.len() {
                out.feats.push(f[t].clone());
                out.returns.push(gae_adv[t] + v[t]);
                out.values_old.push(v[t]);
                let mu_rollout = plans[t].as_ref().map(|p| p.u[0].as_slice().to_vec());
                let mu = if warm_resolve {
                    // A step whose solve failed (counted in the rollout) acted by the
                    // fallback, not by π_θ: it is no PPO sample.
                    mu_rollout.clone()
                } else {
                    if mu_old[k].is_none() {
                        out.failures += 1;
                    }
                    mu_old[k].clone()
                };
                k += 1;
                let Some(mu) = mu else {
                    if s.reuse_iters > 0 {
                        steps.push(None);
                    }
                    continue;
                };
                let sample = Sample {
                    x: e.states[t].clone(),
                    goal: e.goal,
                    u: sampled[t].clone(),
                    logp_old: gaussian::log_density(&sampled[t], &mu, log_std),
                    logp_k: None,
                    adv: adv[t],
                    mu_rollout: mu_rollout.unwrap_or(mu),
                    warm: if warm_resolve { plans[t].clone() } else { None },
                    horizon: plans[t].as_ref().map_or(ctx.horizon, |p| p.u.len()),
                };
                if s.reuse_iters > 0 {
                    steps.push(Some(ReplayStep::of(&sample)));
                }
                out.samples.push(sample);
            }
            if s.reuse_iters > 0 {
                out.kept.push(ReplayEpisode {
                    goal: e.goal,
                    group,
                    feats: f,
                    rewards: e.rewards.clone(),
                    steps,
                });
            }
        }
        Ok(out)
    }
}

/// μ_old by a cold solve at Θ_k at every step of the episodes, in order (`resolve = "cold"`).
fn cold_means(
    ctx: &MpcContext<'_>,
    lcs_now: &lcs::Lcs,
    episodes: &[crate::buffer::Episode],
) -> Vec<Option<Vec<f64>>> {
    let points: Vec<(Vec<f64>, [f64; 3])> = episodes
        .iter()
        .flat_map(|e| (0..e.len()).map(|t| (e.states[t].clone(), e.goal)))
        .collect();
    ctx.means(lcs_now, &points)
}

/// The value network's features of x_0..x_T of every episode.
fn episode_features(task: &Task, episodes: &[crate::buffer::Episode]) -> Vec<Vec<Vec<f64>>> {
    episodes
        .iter()
        .map(|e| {
            (0..=e.len())
                .map(|t| value_features(&e.states[t], &e.goal, t, task.episode_len))
                .collect()
        })
        .collect()
}
