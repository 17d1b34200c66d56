//! LCS-RL (paper §IV): the warm-up phase (Algorithm 1, [`VioRun`] itself) up to
//! `ppo.warmup_minutes` of data, then the main phase (Algorithm 2) up to
//! `ppo.total_minutes`; and the PPO-only baseline (the main phase from the initial Θ).
//!
//! ```text
//! main-phase iteration k:
//!   collect N̄ rollouts with π_θ = N(μ_Θ(x), Σ_k)        (eq. 6; stored actions as sampled)
//!   μ_old, log π_old: the MPC re-solved at Θ_k for every sample
//!   A_t by GAE with V_φ (eq. 5); R_t = A_t + V_φ(x_t)
//!   (ppo.reuse_iters = M > 0: the samples of iterations k−M..k−1 join, their A_t by GAE
//!    with the current V_φ, their clip centred at π_θk/π_old; GePPO); A normalised
//!   epochs × minibatches: L_c = β L_PPO + (1 − β) L_vio (eq. 7), ∇ by eq. 8 (MPC VJP,
//!                         re-solving each sample at the current Θ), norm-clipped, Adam
//!   fit V_φ by MSE to R_t; evaluate on the fixed goal set
//! ```
//!
//! Every random draw of iteration i comes from generators seeded by (seed, i), and the run's
//! state between iterations is [`RlRun`]'s fields (Adam moments and value weights included),
//! so a resumed run continues with the same numbers as one never interrupted.

use std::collections::BTreeMap;
use std::time::Instant;

use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use lcs::LcsParams;
use trifinger::Task;

use crate::clock::TaskClock;
use crate::collect::{collect, Behaviour, EpisodeSpec};
use crate::config::{Method, TrainConfig};
use crate::eval::scheduled_evaluation;
use crate::gaussian::{self, SigmaMode};
use crate::policy::{solver_for, Bounds};
use crate::ppo::{self, Advantage, MpcContext, Optimizer, PpoSettings, Resolve, Sample};
use crate::run::IterMetrics;
use crate::seeds::{self, Purpose};
use crate::value::{value_features, ValueNet};
use crate::vio::VioRun;
use crate::LearnError;
use lcs::Adam;

/// `optimizer = "natural"`: the step is halved at most this many times (then Θ stays).
const NATURAL_BACKTRACKS: usize = 10;

/// The whole state of an LCS-RL or PPO-only run between iterations.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RlRun {
    pub cfg: TrainConfig,
    /// Algorithm 1 while the warm-up lasts (`lcs-rl`); `None` in the main phase.
    pub warmup: Option<VioRun>,
    /// Completed iterations (warm-up and main).
    pub iter: usize,
    /// Completed main-phase iterations (k of the σ schedule).
    pub main_iter: usize,
    pub theta: Vec<f64>,
    /// log σ per action component (θ = [Θ, log σ]).
    pub log_std: Vec<f64>,
    pub theta_adam: Adam,
    pub log_std_adam: Adam,
    pub value: ValueNet,
    /// The MPC's input bounds at the start of the main phase (set at its first iteration):
    /// the robot's, or the warm-up's trust region (`keep_warmup_bounds`, `bounds_widen_iters`).
    pub main_bounds: Option<Bounds>,
    pub env_steps: usize,
    /// The task's control step and episode length, from the task the run was made for.
    #[serde(flatten)]
    pub clock: TaskClock,
    pub metrics: Vec<IterMetrics>,
    pub wall_s: f64,
    /// The last `ppo.reuse_iters` main-phase iterations' episodes, oldest first.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub replay: Vec<Vec<ReplayEpisode>>,
    #[serde(skip)]
    params: Option<LcsParams>,
}

/// A_t of each episode (eq. 5's GAE with V_φ, or `ppo.advantage`'s group estimator), and per
/// episode V_φ(x_0..x_T) (V(x_T) = 0: the end is terminal) and GAE's own A_t. `episodes`: the
/// value features of x_0..x_T, the rewards and the group of each.
#[allow(clippy::type_complexity)]
fn advantages(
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
}

impl RlRun {
    /// A new run of `cfg` on `task`.
    pub fn new(cfg: TrainConfig, task: &Task) -> Result<Self, LearnError> {
        if !matches!(cfg.method, Method::LcsRl | Method::Ppo) {
            return Err(LearnError::Config(format!(
                "method {} is not an RL method (lcs-rl, ppo)",
                cfg.method
            )));
        }
        // VioRun draws the same initial Θ from the seed for both methods.
        let vio = VioRun::new(cfg.clone(), task)?;
        let clock = vio.clock;
        let theta = vio.theta.clone();
        let n_theta = theta.len();
        let s = &cfg.ppo;
        let nu = trifinger::NU;
        Ok(Self {
            warmup: (cfg.method == Method::LcsRl).then_some(vio),
            iter: 0,
            main_iter: 0,
            theta,
            log_std: vec![s.sigma0.ln(); nu],
            theta_adam: Adam::new(n_theta, s.lr),
            log_std_adam: Adam::new(nu, s.log_std_lr),
            value: ValueNet::new(
                trifinger::NX + 1,
                s.value_lr,
                seeds::derive(cfg.seed, Purpose::Init, 0, 1),
            ),
            main_bounds: None,
            env_steps: 0,
            clock,
            metrics: Vec::new(),
            wall_s: 0.0,
            replay: Vec::new(),
            params: None,
            cfg,
        })
    }

    /// Starts from a given model (transfer) instead of the random one.
    pub fn with_initial_model(mut self, params: LcsParams) -> Result<Self, LearnError> {
        // VioRun's check of the model's dimensions, for both methods.
        let v = match self.warmup.take() {
            Some(v) => v,
            None => VioRun::with_clock(self.cfg.clone(), self.clock)?,
        };
        let v = v.with_initial_model(params.clone())?;
        self.warmup = (self.cfg.method == Method::LcsRl).then_some(v);
        self.theta = params.theta();
        self.params = Some(params);
        Ok(self)
    }

    fn in_warmup(&self) -> bool {
        match &self.warmup {
            Some(v) => !v.is_done() && v.env_steps < self.clock.steps(self.cfg.ppo.warmup_minutes),
            None => false,
        }
    }

    /// Iterations of the whole run (the main phase's count estimated from the episode length).
    pub fn total_iterations(&self) -> usize {
        let t = self.clock.episode_len;
        let mut it = self.iter;
        let mut steps = self.env_steps;
        if let Some(v) = &self.warmup {
            let w = &self.cfg.warmup;
            let mut vi = v.iter;
            while vi < v.total_iterations() && steps < self.clock.steps(self.cfg.ppo.warmup_minutes)
            {
                steps += t * if vi == 0 {
                    w.random_rollouts
                } else {
                    w.rollouts_per_iter
                };
                vi += 1;
                it += 1;
            }
        }
        let total = self.clock.steps(self.cfg.ppo.total_minutes);
        let per = t * self.cfg.ppo.rollouts_per_iter;
        it + total.saturating_sub(steps).div_ceil(per.max(1))
    }

    pub fn is_done(&self) -> bool {
        !self.in_warmup() && self.env_steps >= self.clock.steps(self.cfg.ppo.total_minutes)
    }

    /// The current model.
    pub fn params(&mut self) -> &LcsParams {
        if let Some(v) = self.warmup.as_mut() {
            return v.params();
        }
        if self.params.is_none() {
            let mut p = self.cfg.lcs.zeros();
            p.set_theta(&self.theta)
                .expect("checkpoint Θ has the configured length");
            self.params = Some(p);
        }
        self.params.as_ref().unwrap()
    }

    /// The MPC's input bounds: Algorithm 1's during the warm-up; in the main phase the
    /// warm-up's last ones (`ppo.keep_warmup_bounds`) or the robot's.
    pub fn bounds(&self, task: &Task) -> Bounds {
        if self.main_bounds.is_some() {
            return self.main_phase_bounds(task, self.main_iter);
        }
        let widen = self.cfg.ppo.bounds_widen_iters > 0;
        match &self.warmup {
            Some(v) if self.cfg.ppo.keep_warmup_bounds || widen || self.in_warmup() => {
                v.bounds(task)
            }
            _ => Bounds::symmetric(trifinger::NU, task.action_bound),
        }
    }

    /// The bounds after `k` main-phase iterations of widening: the start's moved the fraction
    /// min(1, k / bounds_widen_iters) of the way to the robot's ±action_bound.
    fn main_phase_bounds(&self, task: &Task, k: usize) -> Bounds {
        let start = self
            .main_bounds
            .clone()
            .expect("set on entering the main phase");
        let n = self.cfg.ppo.bounds_widen_iters;
        if n == 0 {
            return start;
        }
        let a = (k as f64 / n as f64).min(1.0);
        let b = task.action_bound;
        Bounds {
            lo: start.lo.iter().map(|l| l + a * (-b - l)).collect(),
            hi: start.hi.iter().map(|h| h + a * (b - h)).collect(),
        }
    }

    /// σ of main-phase iteration k (eq. 6's Σ = diag(σ²)).
    fn current_log_std(&self) -> Vec<f64> {
        let s = &self.cfg.ppo;
        match s.sigma_mode {
            SigmaMode::Schedule => {
                let sig = gaussian::scheduled_sigma(
                    s.sigma0,
                    s.sigma_decay,
                    s.sigma_floor,
                    self.main_iter,
                );
                vec![sig.ln(); trifinger::NU]
            }
            SigmaMode::Learned => self.log_std.clone(),
        }
    }

    /// Runs the next iteration and returns its metrics.
    pub fn step(&mut self, task: &Task) -> Result<IterMetrics, LearnError> {
        self.clock.check(task)?;
        if self.in_warmup() {
            let v = self.warmup.as_mut().expect("in warm-up");
            let mut m = v.step(task)?;
            m.iter = self.iter;
            self.iter += 1;
            self.env_steps = v.env_steps;
            self.theta = v.theta.clone();
            self.wall_s = v.wall_s;
            self.metrics.push(m.clone());
            return Ok(m);
        }
        if self.main_bounds.is_none() {
            // The transition to the main phase: Θ_M and the bounds from the warm-up.
            let b = self.bounds(task);
            if let Some(mut v) = self.warmup.take() {
                self.theta = v.theta.clone();
                self.params = Some(v.params().clone());
                let s = &self.cfg.ppo;
                if s.value_pretrain_epochs > 0 {
                    // V_φ from the warm-up's rollouts: Monte-Carlo returns-to-go R_t.
                    let (mut feats, mut returns) = (Vec::new(), Vec::new());
                    for e in &v.buffer.episodes {
                        let g = ppo::returns_to_go(&e.rewards, s.gamma);
                        for (t, r) in g.into_iter().enumerate() {
                            feats.push(value_features(&e.states[t], &e.goal, t, task.episode_len));
                            returns.push(r);
                        }
                    }
                    self.value.fit(
                        &feats,
                        &returns,
                        s.value_pretrain_epochs,
                        s.value_minibatch,
                        seeds::derive(self.cfg.seed, Purpose::Value, self.iter as u64, 1),
                    )?;
                }
            }
            self.main_bounds = Some(b);
        }
        self.main_step(task)
    }

    fn main_step(&mut self, task: &Task) -> Result<IterMetrics, LearnError> {
        let started = Instant::now();
        let i = self.iter;
        let s = self.cfg.ppo.clone();
        let bounds = self.main_phase_bounds(task, self.main_iter + 1);
        let mut params = self.params().clone();
        let log_std = self.current_log_std();
        // Adam's rate per entry of Θ: `lr`, or the block's `lr_blocks` entry, times the
        // fraction of the main phase's data still to come (`lr_anneal`), from before this
        // iteration's rollouts.
        let anneal = if s.lr_anneal {
            let start = match self.cfg.method {
                Method::LcsRl => self.clock.steps(s.warmup_minutes),
                _ => 0,
            };
            let total = self.clock.steps(s.total_minutes);
            let left = total.saturating_sub(self.env_steps) as f64;
            (left / total.saturating_sub(start).max(1) as f64).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let lr_theta: Vec<f64> = params
            .block_lens()
            .into_iter()
            .flat_map(|(name, len)| {
                let lr = s.lr_blocks.get(name).copied().unwrap_or(s.lr);
                std::iter::repeat_n(anneal * lr, len)
            })
            .collect();

        // Algorithm 2 line 2: N̄ new rollouts of π_θk (eq. 6).
        let lcs_now = params.to_lcs();
        // Groups of K rollouts share the episode seed (start and goal), not the noise.
        let group_of = |k: usize| k / s.group_size;
        let specs: Vec<EpisodeSpec> = (0..s.rollouts_per_iter)
            .map(|k| {
                let g = if s.group_size > 1 { group_of(k) } else { k };
                EpisodeSpec {
                    seed: seeds::derive(self.cfg.seed, Purpose::Rollout, i as u64, g as u64),
                    goal: None,
                    noise_seed: (s.group_size > 1)
                        .then(|| seeds::derive(self.cfg.seed, Purpose::Noise, i as u64, k as u64)),
                }
            })
            .collect();
        let behaviour = Behaviour::Gaussian {
            lcs: &lcs_now,
            settings: &self.cfg.mpc,
            bounds: &bounds,
            log_std: &log_std,
        };
        let mut sim_failures = 0;
        let mut groups = Vec::new();
        let mut episodes = Vec::new();
        for (k, e) in collect(task, behaviour, &specs)?.into_iter().enumerate() {
            // Training data holds complete episodes only.
            if e.sim_failed {
                sim_failures += 1;
            } else {
                groups.push(group_of(k));
                episodes.push(e);
            }
        }
        let mut mpc_failures: usize = episodes.iter().map(|e| e.mpc_failures).sum();
        let episode_return = episodes
            .iter()
            .map(|e| e.rewards.iter().sum::<f64>())
            .sum::<f64>()
            / episodes.len().max(1) as f64;
        let rollout_success =
            episodes.iter().filter(|e| e.success).count() as f64 / episodes.len().max(1) as f64;
        self.env_steps += episodes.iter().map(|e| e.len()).sum::<usize>();

        // μ_old: the rollout's own μ_Θk(x_t) (`resolve = "rollout"`), or a cold re-solve at Θ_k
        // (`"cold"`), the same way as in the policy-improvement steps.
        let warm_resolve = s.resolve == Resolve::Rollout;
        let mut settings = self.cfg.mpc.clone();
        if warm_resolve && s.resolve_mu_warm > 0.0 {
            settings.native_mu_warm = s.resolve_mu_warm;
        }
        solver_for(&settings)?; // an unknown name fails here, not in a worker
        let make = move || solver_for(&settings).expect("checked above");
        let ctx = MpcContext {
            weights: task.cost.clone(),
            horizon: self.cfg.mpc.horizon,
            eps: self.cfg.mpc.epsilon,
            bounds: &bounds,
            make_solver: &make,
            grad_barrier: s.grad_barrier,
        };
        let points: Vec<(Vec<f64>, [f64; 3])> = episodes
            .iter()
            .flat_map(|e| (0..e.len()).map(|t| (e.states[t].clone(), e.goal)))
            .collect();
        let mu_old = if warm_resolve {
            Vec::new()
        } else {
            ctx.means(&lcs_now, &points)
        };

        // Algorithm 2 line 3: A_t by GAE (eq. 5; or a group estimator), R_t = GAE's A_t + V(x_t).
        let mut samples: Vec<Sample> = Vec::new();
        let mut feats = Vec::new();
        let mut returns = Vec::new();
        let mut values_old = Vec::new();
        let mut k = 0;
        let mut kept: Vec<ReplayEpisode> = Vec::new();
        let ep_feats: Vec<Vec<Vec<f64>>> = episodes
            .iter()
            .map(|e| {
                (0..=e.len())
                    .map(|t| value_features(&e.states[t], &e.goal, t, task.episode_len))
                    .collect()
            })
            .collect();
        let est = advantages(
            &self.value,
            &ep_feats
                .iter()
                .zip(&episodes)
                .zip(&groups)
                .map(|((f, e), &g)| (f.as_slice(), e.rewards.as_slice(), g))
                .collect::<Vec<_>>(),
            &s,
        );
        for (((e, f), (adv, (v, gae_adv))), &group) in
            episodes.iter().zip(ep_feats).zip(est).zip(&groups)
        {
            let t_len = e.len();
            let mut steps = Vec::new();
            let sampled = e.sampled.as_ref().expect("Gaussian rollouts record u");
            let plans = e
                .plans
                .as_ref()
                .expect("Gaussian rollouts record their plans");
            for t in 0..t_len {
                feats.push(f[t].clone());
                returns.push(gae_adv[t] + v[t]);
                values_old.push(v[t]);
                let mu_rollout = plans[t].as_ref().map(|p| p.u[0].as_slice().to_vec());
                let mu = if warm_resolve {
                    // A step whose solve failed (counted in the rollout) acted by the
                    // fallback, not by π_θ: it is no PPO sample.
                    mu_rollout.clone()
                } else {
                    if mu_old[k].is_none() {
                        mpc_failures += 1;
                    }
                    mu_old[k].clone()
                };
                if let Some(mu) = mu {
                    let sample = Sample {
                        x: e.states[t].clone(),
                        goal: e.goal,
                        u: sampled[t].clone(),
                        logp_old: gaussian::log_density(&sampled[t], &mu, &log_std),
                        logp_k: None,
                        adv: adv[t],
                        mu_rollout: mu_rollout.unwrap_or(mu),
                        warm: if warm_resolve { plans[t].clone() } else { None },
                    };
                    if s.reuse_iters > 0 {
                        steps.push(Some(ReplayStep {
                            x: sample.x.clone(),
                            u: sample.u.clone(),
                            logp_old: sample.logp_old,
                            mu_rollout: sample.mu_rollout.clone(),
                            warm: sample.warm.clone(),
                        }));
                    }
                    samples.push(sample);
                } else if s.reuse_iters > 0 {
                    steps.push(None);
                }
                k += 1;
            }
            if s.reuse_iters > 0 {
                kept.push(ReplayEpisode {
                    goal: e.goal,
                    group,
                    feats: f,
                    rewards: e.rewards.clone(),
                    steps,
                });
            }
        }
        let n_fresh = samples.len();

        // GePPO: the kept iterations' samples, their advantages by GAE with the current V_φ.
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
                    });
                    reused_at.push((b, j, t));
                }
            }
        }
        if s.norm_adv {
            let mut a: Vec<f64> = samples.iter().map(|x| x.adv).collect();
            ppo::normalise(&mut a);
            for (x, ai) in samples.iter_mut().zip(a) {
                x.adv = ai;
            }
        }

        // L_vio's data (eq. 7, used when β < 1): this iteration's transitions.
        let transitions: Vec<lcs::Transition> = episodes
            .iter()
            .flat_map(|e| {
                (0..e.len()).map(move |t| {
                    lcs::Transition::new(&e.states[t], &e.actions[t], &e.states[t + 1])
                })
            })
            .collect();
        let vio_data = lcs::Dataset::new(trifinger::NX, trifinger::NU, &transitions)?;

        // A reused sample's clip is centred at π_θk/π_old: its log π_θk by a re-solve at Θ_k
        // (warm from its latest solution, which the kept copy then follows); a failed
        // re-solve drops the sample.
        let mut reuse_failures = 0;
        if !reused_at.is_empty() {
            let old: Vec<&Sample> = samples[n_fresh..].iter().collect();
            let at_k = ppo::ppo_loss_with(&ctx, &params, &log_std, &old, s.clip, false, true)?;
            reuse_failures = at_k.failures;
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
        }
        let n_reused = samples.len() - n_fresh;
        // L_vio's gradient at Θ_k on this iteration's transitions, beside L_PPO's (for β).
        let (_, g_vio0) = lcs::violation_loss_and_grad(&params, &vio_data, &self.cfg.vio)?;
        let grad_norm_vio = g_vio0.iter().map(|g| g * g).sum::<f64>().sqrt();

        // Diagnostics at Θ_k: the new samples' surrogate and KL (0 and 0 when π_old is the
        // policy that acted), pinned first actions, the re-solve's distance from the rollout's μ.
        let all: Vec<&Sample> = samples[..n_fresh].iter().collect();
        let before = ppo::ppo_loss(&ctx, &params, &log_std, &all, s.clip, false)?;
        let blocks = params.block_lens();
        let mut grad_norms = vec![0.0; blocks.len()];
        let mut n_grads = 0usize;

        // Algorithm 2 lines 4–7: N̄_p policy-improvement steps on L_c (eq. 7).
        let mut theta = params.theta();
        let mut ls = self.log_std.clone();
        let (mut clip_fracs, mut kls, mut ppo_losses) = (Vec::new(), Vec::new(), Vec::new());
        let mut idx: Vec<usize> = (0..samples.len()).collect();
        let mut natural_alpha = f64::NAN;
        if s.optimizer == Optimizer::Natural {
            let step = natural_update(
                &ctx,
                &mut params,
                &mut theta,
                &log_std,
                &all,
                before.loss,
                &s,
            )?;
            mpc_failures += step.failures;
            grad_norms = block_norms(&step.g, &blocks);
            n_grads = 1;
            natural_alpha = step.alpha;
        }
        let epochs = match s.optimizer {
            Optimizer::Adam => s.epochs,
            Optimizer::Natural => 0,
        };
        'epochs: for epoch in 0..epochs {
            idx.shuffle(&mut seeds::rng(
                self.cfg.seed,
                Purpose::Ppo,
                i as u64,
                epoch as u64,
            ));
            for chunk in idx.chunks(s.minibatch) {
                let batch: Vec<&Sample> = chunk.iter().map(|&j| &samples[j]).collect();
                let cur_ls = match s.sigma_mode {
                    SigmaMode::Schedule => log_std.clone(),
                    SigmaMode::Learned => ls.clone(),
                };
                let r = ppo::ppo_loss(&ctx, &params, &cur_ls, &batch, s.clip, true)?;
                mpc_failures += r.failures;
                clip_fracs.push(r.clip_fraction);
                kls.push(r.approx_kl);
                ppo_losses.push(r.loss);
                for (gn, b) in grad_norms.iter_mut().zip(block_norms(&r.d_theta, &blocks)) {
                    *gn += b;
                }
                n_grads += 1;
                let mut g_theta: Vec<f64> = r.d_theta.iter().map(|g| s.beta * g).collect();
                if s.beta < 1.0 {
                    let (_, g_vio) =
                        lcs::violation_loss_and_grad(&params, &vio_data, &self.cfg.vio)?;
                    for (g, gv) in g_theta.iter_mut().zip(g_vio) {
                        *g += (1.0 - s.beta) * gv;
                    }
                }
                let mut g_ls: Vec<f64> = match s.sigma_mode {
                    SigmaMode::Schedule => vec![0.0; ls.len()],
                    SigmaMode::Learned => r.d_log_std.iter().map(|g| s.beta * g).collect(),
                };
                ppo::clip_grad_norm(&mut [&mut g_theta, &mut g_ls], s.max_grad_norm);
                self.theta_adam.step_with(&mut theta, &g_theta, &lr_theta)?;
                params.set_theta(&theta)?;
                if s.sigma_mode == SigmaMode::Learned {
                    self.log_std_adam.step(&mut ls, &g_ls)?;
                    let floor = s.sigma_floor.ln();
                    for l in &mut ls {
                        *l = l.max(floor);
                    }
                }
                if s.target_kl > 0.0 && r.approx_kl > s.target_kl {
                    break 'epochs;
                }
            }
        }
        // The same batch after the update: has the surrogate improved, and how far did π move?
        let after_ls = match s.sigma_mode {
            SigmaMode::Schedule => log_std.clone(),
            SigmaMode::Learned => ls.clone(),
        };
        let after = ppo::ppo_loss(&ctx, &params, &after_ls, &all, s.clip, false)?;
        if s.optimizer == Optimizer::Natural {
            ppo_losses.push(after.loss);
            clip_fracs.push(after.clip_fraction);
            kls.push(after.approx_kl);
        }
        let explained_variance = explained_variance(&returns, &values_old);
        self.theta = theta;
        self.params = Some(params);
        self.log_std = ls;

        // Algorithm 2 lines 8–9: fit V_φ by MSE to R_t.
        let value_loss = self.value.fit(
            &feats,
            &returns,
            s.value_epochs,
            s.value_minibatch,
            seeds::derive(self.cfg.seed, Purpose::Value, i as u64, 0),
        )?;
        if s.reuse_iters > 0 {
            self.replay.push(kept);
            let excess = self.replay.len().saturating_sub(s.reuse_iters);
            self.replay.drain(..excess);
        }
        let lcs_new = self.params().to_lcs();
        let train_loss = lcs::violation_loss(&lcs_new, &vio_data, &self.cfg.vio)?;
        self.iter += 1;
        self.main_iter += 1;

        // Evaluate on the fixed goals with the updated model (the mean action, no noise).
        let last = self.is_done();
        let eval = scheduled_evaluation(task, &lcs_new, &self.cfg, &bounds, self.iter, last)?;
        if let Some(e) = &eval {
            mpc_failures += e.mpc_failures;
            sim_failures += e.sim_failures;
        }
        self.wall_s += started.elapsed().as_secs_f64();
        let mean = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let n_last = samples.len().div_ceil(s.minibatch).min(clip_fracs.len());
        let tail = |v: &[f64]| mean(&v[v.len() - n_last..]);
        let mut diagnostics = BTreeMap::new();
        let mut put = |k: &str, v: f64| {
            // Only finite values: JSON has no NaN (an empty batch leaves a key out).
            if v.is_finite() {
                diagnostics.insert(k.to_string(), v);
            }
        };
        put("episode_return", episode_return);
        put("ppo_samples", samples.len() as f64);
        put("reused_samples", n_reused as f64);
        put("grad_norm_vio", grad_norm_vio);
        put("surrogate_before", before.loss);
        put("surrogate_after", after.loss);
        put("kl_before", before.approx_kl);
        put("kl_after", after.approx_kl);
        put("clip_fraction_after", after.clip_fraction);
        put("mu_gap_before", before.mu_gap);
        put("mu_gap_after", after.mu_gap);
        put("kl_gauss_after", after.kl_gauss);
        put("natural_alpha", natural_alpha);
        put("pinned_fraction", before.pinned_fraction);
        put(
            "ppo_solve_failures",
            (before.failures + after.failures + reuse_failures) as f64,
        );
        put("explained_variance", explained_variance);
        for ((name, _), gn) in blocks.iter().zip(&grad_norms) {
            put(&format!("grad_norm_{name}"), gn / n_grads.max(1) as f64);
        }
        let m = IterMetrics {
            iter: i,
            env_steps: self.env_steps,
            minutes_of_data: self.clock.minutes(self.env_steps),
            success_rate: eval.as_ref().map(|e| e.success_rate),
            ci95: eval.as_ref().map(|e| e.ci95),
            mean_pos_err: eval.as_ref().map(|e| e.mean_pos_err),
            mean_yaw_err: eval.as_ref().map(|e| e.mean_yaw_err),
            train_loss,
            mpc_failures,
            sim_failures,
            rollout_success,
            wall_s: self.wall_s,
            ppo_loss: Some(tail(&ppo_losses)),
            clip_fraction: Some(tail(&clip_fracs)),
            approx_kl: Some(tail(&kls)),
            value_loss: Some(value_loss),
            sigma: Some(mean(&log_std.iter().map(|l| l.exp()).collect::<Vec<_>>())),
            iter_wall_s: started.elapsed().as_secs_f64(),
            diagnostics,
        };
        self.metrics.push(m.clone());
        Ok(m)
    }

    /// Serialises the whole run state (JSON) for a checkpoint.
    pub fn to_checkpoint(&self) -> String {
        serde_json::to_string(self).expect("run state serialises")
    }

    /// Restores a run from [`RlRun::to_checkpoint`]'s output.
    pub fn from_checkpoint(text: &str) -> Result<Self, LearnError> {
        let run: RlRun = serde_json::from_str(text)
            .map_err(|e| LearnError::Checkpoint(format!("malformed checkpoint: {e}")))?;
        let expect = run.cfg.lcs.zeros().n_params();
        if run.theta.len() != expect || run.theta_adam.m.len() != expect {
            return Err(LearnError::Checkpoint(format!(
                "checkpoint Θ has {} entries, the configuration needs {expect}",
                run.theta.len()
            )));
        }
        if run.log_std.len() != trifinger::NU {
            return Err(LearnError::Checkpoint(format!(
                "checkpoint log σ has {} entries, expected {}",
                run.log_std.len(),
                trifinger::NU
            )));
        }
        Ok(run)
    }
}

/// The keys of [`IterMetrics::diagnostics`] written by a main-phase iteration: the mean
/// episode return of its rollouts; the clipped surrogate (eq. 4), approximate KL and clip
/// fraction on its whole batch before and after its update (`mu_gap_*`: RMS distance of the
/// re-solved μ from the rollout's, in σ); the fraction of first-action components pinned at
/// a bound; failed PPO re-solves; the value function's explained variance before its fit; the
/// mean gradient norm of L_PPO per block of Θ over the minibatches (`grad_norm_A` ...;
/// `grad_norm_c` only when c is learned); `ppo_samples` of which `reused_samples` from
/// earlier iterations (`ppo.reuse_iters`; the before/after keys are over the new ones only);
/// the norm of L_vio's gradient at Θ_k on the iteration's transitions (`grad_norm_vio`).
pub const DIAGNOSTICS: [&str; 23] = [
    "episode_return",
    "ppo_samples",
    "reused_samples",
    "grad_norm_vio",
    "surrogate_before",
    "surrogate_after",
    "kl_before",
    "kl_after",
    "clip_fraction_after",
    "mu_gap_before",
    "mu_gap_after",
    "pinned_fraction",
    "ppo_solve_failures",
    "explained_variance",
    "grad_norm_A",
    "grad_norm_B",
    "grad_norm_C",
    "grad_norm_d",
    "grad_norm_D",
    "grad_norm_E",
    "grad_norm_G",
    "grad_norm_H",
    "grad_norm_c",
];

/// 1 − Var(R − V) / Var(R): the share of the returns' variance the value function explains
/// (NaN when the returns do not vary).
pub fn explained_variance(returns: &[f64], values: &[f64]) -> f64 {
    let n = returns.len() as f64;
    let var = |v: &mut dyn Iterator<Item = f64>| {
        let xs: Vec<f64> = v.collect();
        let m = xs.iter().sum::<f64>() / n;
        xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
    };
    let vr = var(&mut returns.iter().copied());
    if vr.is_nan() || vr <= 0.0 {
        return f64::NAN;
    }
    1.0 - var(&mut returns.iter().zip(values).map(|(r, v)| r - v)) / vr
}

/// The norm of `g` (laid out like Θ) over each block of `blocks` ([`LcsParams::block_lens`]).
fn block_norms(g: &[f64], blocks: &[(&str, usize)]) -> Vec<f64> {
    let mut at = 0;
    blocks
        .iter()
        .map(|&(_, len)| {
            let n = g[at..at + len].iter().map(|v| v * v).sum::<f64>().sqrt();
            at += len;
            n
        })
        .collect()
}

/// What one natural step did: the accepted fraction α of Δ (0: none), the surrogate's
/// gradient at Θ_k, and the failed solves.
struct NaturalStep {
    alpha: f64,
    g: Vec<f64>,
    failures: usize,
}

/// `optimizer = "natural"`: one natural step (NPG/TRPO) instead of the epochs — Δ with
/// ½ΔᵀFΔ = δ, halved until L_PPO falls below `loss_k` (its value at Θ_k) and the batch's KL
/// stays within 1.5 δ; `params` and `theta` move to the accepted point.
fn natural_update(
    ctx: &MpcContext<'_>,
    params: &mut LcsParams,
    theta: &mut Vec<f64>,
    log_std: &[f64],
    samples: &[&Sample],
    loss_k: f64,
    s: &PpoSettings,
) -> Result<NaturalStep, LearnError> {
    let fisher = ppo::fisher(ctx, params, log_std, samples, s.clip)?;
    let mut out = NaturalStep {
        alpha: 0.0,
        failures: fisher.failures,
        g: fisher.g.clone(),
    };
    let Some(delta) = ppo::natural_step(&fisher, s.natural_kl, s.natural_damping) else {
        return Ok(out);
    };
    let mut trial = params.clone();
    let mut alpha = 1.0;
    for _ in 0..NATURAL_BACKTRACKS {
        let th: Vec<f64> = theta
            .iter()
            .zip(&delta)
            .map(|(t, d)| t + alpha * d)
            .collect();
        trial.set_theta(&th)?;
        let r = ppo::ppo_loss(ctx, &trial, log_std, samples, s.clip, false)?;
        out.failures += r.failures;
        if r.loss < loss_k && r.kl_gauss <= 1.5 * s.natural_kl && r.failures == 0 {
            *theta = th;
            *params = trial;
            out.alpha = alpha;
            break;
        }
        alpha *= 0.5;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explained_variance_of_known_cases() {
        let r = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(explained_variance(&r, &r), 1.0);
        // V = mean(R): explains nothing.
        assert!(explained_variance(&r, &[2.5; 4]).abs() < 1e-12);
        // R − V = [0.5, −0.5, 0.5, −0.5]: Var 0.25 against Var(R) 1.25 → 0.8.
        let v = [0.5, 2.5, 2.5, 4.5];
        assert!((explained_variance(&r, &v) - 0.8).abs() < 1e-12);
        assert!(explained_variance(&[1.0, 1.0], &[0.0, 0.0]).is_nan());
    }

    #[test]
    fn diagnostics_keys_cover_every_block() {
        for b in lcs::BLOCKS {
            assert!(
                DIAGNOSTICS.contains(&format!("grad_norm_{b}").as_str()),
                "{b}"
            );
        }
    }
}
