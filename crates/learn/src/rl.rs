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
use crate::collect::{Behaviour, EpisodeSpec};
use crate::config::{Method, MpcSettings, TrainConfig};
use crate::eval::scheduled_evaluation;
use crate::gaussian::{self, SigmaMode};
use crate::policy::{solver_for, Bounds};
use crate::ppo::{self, Advantage, MpcContext, Optimizer, PpoSettings, Resolve, Sample};
use crate::run::{IterMetrics, Tally};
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
    /// `ppo.learn_bounds`: Adam's state for the bounds [u_lo; u_hi] (which `main_bounds`
    /// holds), from the main phase's first update.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bounds_adam: Option<Adam>,
    /// `ppo.learn_cost`: the MPC's cost weights PPO trained, from its first update (`None`:
    /// the configuration's, [`MpcSettings::plan_cost`] on the task's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_cost: Option<trifinger::CostWeights>,
    /// `ppo.learn_cost`: Adam's state for the learned weights' logarithms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost_adam: Option<Adam>,
    #[serde(skip)]
    params: Option<LcsParams>,
    /// The hand-over's diagnostics ([`RlRun::handover_model`]), for the first main-phase
    /// iteration's metrics (a resume before it redoes the hand-over, seeded alike).
    #[serde(skip)]
    handover_diag: BTreeMap<String, f64>,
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
    /// The horizon the action was planned with (`Sample::horizon`); absent in checkpoints
    /// written before `mpc.shrink_horizon`, whose horizon was H.
    #[serde(default)]
    pub horizon: Option<usize>,
}

/// Algorithm 2 line 2's rollouts of one iteration (complete episodes only).
struct Rollouts {
    episodes: Vec<crate::buffer::Episode>,
    /// Each episode's rollout group (`ppo.group_size`).
    groups: Vec<usize>,
    sim_failures: usize,
    mpc_failures: usize,
    /// The rollouts' CPU: the planner's and the environment's.
    cpu: crate::collect::StepCpu,
}

impl Rollouts {
    fn mean_return(&self) -> f64 {
        self.episodes
            .iter()
            .map(|e| e.rewards.iter().sum::<f64>())
            .sum::<f64>()
            / self.episodes.len().max(1) as f64
    }
    fn success_rate(&self) -> f64 {
        self.episodes.iter().filter(|e| e.success).count() as f64
            / self.episodes.len().max(1) as f64
    }
}

/// Algorithm 2 line 3's samples of this iteration's rollouts.
struct Fresh {
    samples: Vec<Sample>,
    /// V_φ's inputs and targets R_t, and V_φ(x_t) before its fit.
    feats: Vec<Vec<f64>>,
    returns: Vec<f64>,
    values_old: Vec<f64>,
    /// The episodes kept for reuse (`ppo.reuse_iters`).
    kept: Vec<ReplayEpisode>,
    /// Failed cold re-solves of μ_old.
    failures: usize,
}

/// What `ppo.mirror_samples` added.
struct Mirrored {
    added: usize,
    failures: usize,
    /// Mean over the added samples of the RMS of (μ_Θk(Mx) − M μ_rollout(x)) / σ: how far the
    /// model is from planning the mirror image of what it planned.
    gap: f64,
}

/// What the policy-improvement steps did.
struct Update {
    theta: Vec<f64>,
    log_std: Vec<f64>,
    clip_fracs: Vec<f64>,
    kls: Vec<f64>,
    ppo_losses: Vec<f64>,
    /// Mean gradient norm per block of Θ.
    grad_norms: Vec<(String, f64)>,
    natural_alpha: f64,
    failures: usize,
    /// `ppo.learn_bounds`: the bounds after the update.
    bounds: Option<Bounds>,
    /// `ppo.learn_cost`: the MPC's cost weights after the update.
    cost: Option<trifinger::CostWeights>,
}

/// The mean, NaN for none.
fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// One main-phase iteration's batch (Algorithm 2 line 3).
struct Batch {
    /// This iteration's samples (the first `n_fresh`, reflections included), then the
    /// `n_reused` kept ones.
    samples: Vec<Sample>,
    n_fresh: usize,
    n_reused: usize,
    /// V_φ's inputs and targets R_t, and V_φ(x_t) before its fit.
    feats: Vec<Vec<f64>>,
    returns: Vec<f64>,
    values_old: Vec<f64>,
    /// The episodes kept for reuse (`ppo.reuse_iters`).
    kept: Vec<ReplayEpisode>,
    /// Failed cold re-solves of μ_old (MPC failures).
    failures: usize,
    /// Failed re-solves of reused and reflected samples (dropped from the batch).
    ppo_failures: usize,
    mirrored: Option<Mirrored>,
    vio_data: lcs::Dataset,
    grad_norm_vio: f64,
    /// L_PPO and its figures on the fresh samples at Θ_k.
    before: ppo::PpoLoss,
}

/// The main-phase keys of [`IterMetrics::diagnostics`] ([`DIAGNOSTICS`]); only finite values
/// (JSON has no NaN: an empty batch leaves a key out).
fn diagnostics(
    rollouts: &Rollouts,
    batch: &Batch,
    update: &Update,
    after: &ppo::PpoLoss,
) -> BTreeMap<String, f64> {
    let before = &batch.before;
    let mut diagnostics = BTreeMap::new();
    let mut put = |k: &str, v: f64| {
        if v.is_finite() {
            diagnostics.insert(k.to_string(), v);
        }
    };
    put("episode_return", rollouts.mean_return());
    put("ppo_samples", batch.samples.len() as f64);
    put("reused_samples", batch.n_reused as f64);
    if let Some(m) = &batch.mirrored {
        put("mirrored_samples", m.added as f64);
        put("mirror_gap", m.gap);
    }
    put("grad_norm_vio", batch.grad_norm_vio);
    put("surrogate_before", before.loss);
    put("surrogate_after", after.loss);
    put("kl_before", before.approx_kl);
    put("kl_after", after.approx_kl);
    put("clip_fraction_after", after.clip_fraction);
    put("mu_gap_before", before.mu_gap);
    put("mu_gap_after", after.mu_gap);
    put("kl_gauss_after", after.kl_gauss);
    put("natural_alpha", update.natural_alpha);
    put("pinned_fraction", before.pinned_fraction);
    put(
        "ppo_solve_failures",
        (before.failures + after.failures + batch.ppo_failures) as f64,
    );
    put(
        "explained_variance",
        explained_variance(&batch.returns, &batch.values_old),
    );
    for (name, gn) in &update.grad_norms {
        put(&format!("grad_norm_{name}"), *gn);
    }
    if let Some(b) = &update.bounds {
        // `ppo.learn_bounds`: the mean width hi − lo of the bounds PPO moved (m).
        let w: Vec<f64> = b.hi.iter().zip(&b.lo).map(|(h, l)| h - l).collect();
        put("bounds_width", mean(&w));
    }
    if let Some(w) = &update.cost {
        // `ppo.learn_cost`: the weights PPO moved.
        for key in crate::cost::WEIGHT_KEYS {
            if let Some(v) = crate::cost::weight(w, key) {
                put(&format!("plan_cost_{key}"), v);
            }
        }
    }
    diagnostics
}

impl RlRun {
    /// A new run of `cfg` on `task`.
    pub fn new(mut cfg: TrainConfig, task: &Task) -> Result<Self, LearnError> {
        cfg.resolve_for(task);
        if !matches!(cfg.method, Method::LcsRl | Method::Ppo) {
            return Err(LearnError::Config(format!(
                "method {} is not an RL method (lcs-rl, ppo)",
                cfg.method
            )));
        }
        // VioRun draws the same initial Θ from the seed for both methods.
        let vio = VioRun::new(cfg.clone(), task)?;
        let start = cfg.mpc.plan_cost.apply(&task.cost);
        for key in &cfg.ppo.learn_cost {
            match crate::cost::weight(&start, key) {
                Some(w) if w > 0.0 => {}
                _ => {
                    return Err(LearnError::Config(format!(
                        "ppo.learn_cost: the planner's weight {key} is 0 (the task's [cost] or \
                         [mpc.plan_cost]); it is learned in log space and must start above 0"
                    )))
                }
            }
        }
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
            bounds_adam: None,
            plan_cost: None,
            cost_adam: None,
            params: None,
            handover_diag: BTreeMap::new(),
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
        crate::run::params_of(&mut self.params, &self.cfg, &self.theta)
    }

    /// The weights the MPC plans with (eq. 13 in eq. 3): those PPO trained (`ppo.learn_cost`),
    /// else the configuration's `[mpc.plan_cost]` on the task's.
    pub fn planner_weights(&self, task: &Task) -> trifinger::CostWeights {
        self.plan_cost
            .clone()
            .unwrap_or_else(|| self.cfg.mpc.plan_cost.apply(&task.cost))
    }

    /// The MPC settings the policy plans with: the configuration's, with the weights PPO
    /// trained as its `plan_cost`.
    pub fn mpc_settings(&self) -> MpcSettings {
        let mut m = self.cfg.mpc.clone();
        if let Some(w) = &self.plan_cost {
            m.plan_cost = crate::config::PlanCost::from_weights(w);
        }
        m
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
                let (params, diag) = self.handover_model(task, &mut v, &b)?;
                self.theta = params.theta();
                self.params = Some(params);
                self.handover_diag = diag;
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

    /// Θ_M, the model the main phase starts from: the warm-up's, or with `ppo.handover_fits`
    /// = K the best on the fixed goals (within the main phase's `bounds`) of the warm-up's and
    /// K refits of its buffer from other initial Θ (no new data). Also the diagnostics: each
    /// candidate's success (`handover_success_k`, k = 0 the warm-up's) and the one chosen.
    fn handover_model(
        &self,
        task: &Task,
        v: &mut VioRun,
        bounds: &Bounds,
    ) -> Result<(LcsParams, BTreeMap<String, f64>), LearnError> {
        let own = v.params().clone();
        let k = self.cfg.ppo.handover_fits;
        let mut diag = BTreeMap::new();
        if k == 0 {
            return Ok((own, diag));
        }
        let w = &self.cfg.warmup;
        // As many epochs as the warm-up's fits had in all.
        let epochs = w.random_epochs + v.iter.saturating_sub(1) * w.epochs_per_iter;
        let data = lcs::Dataset::new(
            trifinger::NX,
            trifinger::NU,
            &v.buffer.transitions(w.mirrored()),
        )?;
        let dims = self.cfg.lcs.dims();
        let tie = self.cfg.lcs.tie();
        let mut candidates = vec![own];
        for j in 1..=k as u64 {
            let mut p = LcsParams::random(
                dims,
                self.cfg.lcs.s,
                self.cfg.lcs.learn_c,
                self.cfg.lcs.init_scale,
                seeds::derive(self.cfg.seed, Purpose::Init, 1, j),
            );
            if let Some(m) = &tie {
                m.symmetrize(&mut p)?;
            }
            lcs::train_tied(
                &mut p,
                &data,
                epochs,
                &self.cfg.vio,
                seeds::derive(self.cfg.seed, Purpose::Train, v.iter as u64, j),
                tie.as_ref(),
            )?;
            candidates.push(p);
        }
        let settings = self.mpc_settings();
        let (mut best, mut best_s) = (0, f64::NEG_INFINITY);
        for (j, p) in candidates.iter().enumerate() {
            let r = crate::eval::evaluate(
                task,
                &p.to_lcs(),
                &settings,
                bounds,
                self.cfg.eval.seed,
                self.cfg.eval.n_goals,
            )?;
            diag.insert(format!("handover_success_{j}"), r.success_rate);
            if r.success_rate > best_s {
                (best, best_s) = (j, r.success_rate);
            }
        }
        diag.insert("handover_chosen".into(), best as f64);
        Ok((candidates.swap_remove(best), diag))
    }

    /// One main-phase iteration (Algorithm 2): rollouts of π_θk, advantages, the
    /// policy-improvement steps on Θ (and log σ), V_φ's fit, the scheduled evaluation.
    fn main_step(&mut self, task: &Task) -> Result<IterMetrics, LearnError> {
        let started = Instant::now();
        let s = self.cfg.ppo.clone();
        let bounds = self.main_phase_bounds(task, self.main_iter + 1);
        let mut params = self.params().clone();
        let log_std = self.current_log_std();
        let lr_theta = self.learning_rates(&params);

        // Algorithm 2 line 2: N̄ new rollouts of π_θk (eq. 6).
        let lcs_now = params.to_lcs();
        let rollouts = self.rollouts(task, &lcs_now, &bounds, &log_std)?;
        self.env_steps += rollouts.episodes.iter().map(|e| e.len()).sum::<usize>();

        // μ_old and the improvement steps' μ_Θ: re-solves warm from the rollout's own
        // solution (`resolve = "rollout"`) or cold (`"cold"`).
        let mut settings = self.cfg.mpc.clone();
        if s.resolve == Resolve::Rollout && s.resolve_mu_warm > 0.0 {
            settings.native_mu_warm = s.resolve_mu_warm;
        }
        // The solutions PPO differentiates are converged at least to `ppo.resolve_tol`.
        settings.native_tol = settings.native_tol.min(s.resolve_tol);
        solver_for(&settings)?; // an unknown name fails here, not in a worker
        let make = move || solver_for(&settings).expect("checked above");
        let ctx = MpcContext {
            weights: self.planner_weights(task),
            horizon: self.cfg.mpc.horizon,
            eps: self.cfg.mpc.epsilon,
            bounds: &bounds,
            make_solver: &make,
            grad_barrier: s.grad_barrier,
            grad_bounds: s.learn_bounds,
            grad_cost: &s.learn_cost,
        };

        // Algorithm 2 line 3: A_t by GAE (eq. 5; or a group estimator), R_t = GAE's A_t + V(x_t).
        let mut batch = self.batch(task, &rollouts, &ctx, &params, &log_std)?;

        // Algorithm 2 lines 4–7: N̄_p policy-improvement steps on L_c (eq. 7).
        let mut update = self.improve(
            &ctx,
            &mut params,
            &log_std,
            &batch.samples,
            batch.n_fresh,
            batch.before.loss,
            &lr_theta,
            &batch.vio_data,
            task.action_bound,
        )?;
        // The same batch after the update: has the surrogate improved, and how far did π move?
        let after_ls = match s.sigma_mode {
            SigmaMode::Schedule => log_std.clone(),
            SigmaMode::Learned => update.log_std.clone(),
        };
        let fresh: Vec<&Sample> = batch.samples[..batch.n_fresh].iter().collect();
        // `learn_bounds`: the policy after the update plans within its new bounds.
        let bounds = update.bounds.clone().unwrap_or_else(|| bounds.clone());
        let ctx = MpcContext {
            bounds: &bounds,
            // `learn_cost`: and with its new weights.
            weights: update.cost.clone().unwrap_or_else(|| ctx.weights.clone()),
            ..ctx
        };
        let after = ppo::ppo_loss(&ctx, &params, &after_ls, &fresh, s.clip, false)?;
        if s.optimizer == Optimizer::Natural {
            update.ppo_losses.push(after.loss);
            update.clip_fracs.push(after.clip_fraction);
            update.kls.push(after.approx_kl);
        }
        self.theta = std::mem::take(&mut update.theta);
        self.params = Some(params);
        self.log_std = std::mem::take(&mut update.log_std);
        if update.bounds.is_some() {
            self.main_bounds = update.bounds.clone();
        }
        if update.cost.is_some() {
            self.plan_cost = update.cost.clone();
        }

        // Algorithm 2 lines 8–9: fit V_φ by MSE to R_t.
        let value_loss = self.value.fit(
            &batch.feats,
            &batch.returns,
            s.value_epochs,
            s.value_minibatch,
            seeds::derive(self.cfg.seed, Purpose::Value, self.iter as u64, 0),
        )?;
        if s.reuse_iters > 0 {
            self.replay.push(std::mem::take(&mut batch.kept));
            let excess = self.replay.len().saturating_sub(s.reuse_iters);
            self.replay.drain(..excess);
        }
        let lcs_new = self.params().to_lcs();
        let train_loss = lcs::violation_loss(&lcs_new, &batch.vio_data, &self.cfg.vio)?;
        let i = self.iter;
        self.iter += 1;
        self.main_iter += 1;

        // Evaluate on the fixed goals with the updated model (the mean action, no noise).
        let last = self.is_done();
        let eval_cfg = TrainConfig {
            mpc: self.mpc_settings(),
            ..self.cfg.clone()
        };
        let eval = scheduled_evaluation(task, &lcs_new, &eval_cfg, &bounds, self.iter, last)?;
        let n_last = batch
            .samples
            .len()
            .div_ceil(s.minibatch)
            .min(update.clip_fracs.len());
        let tail = |v: &[f64]| mean(&v[v.len() - n_last..]);
        let tally = Tally {
            started,
            train_loss,
            mpc_failures: rollouts.mpc_failures + batch.failures + update.failures,
            sim_failures: rollouts.sim_failures,
            rollout_success: rollouts.success_rate(),
            cpu: rollouts.cpu,
        };
        let m = IterMetrics {
            ppo_loss: Some(tail(&update.ppo_losses)),
            clip_fraction: Some(tail(&update.clip_fracs)),
            approx_kl: Some(tail(&update.kls)),
            value_loss: Some(value_loss),
            sigma: Some(mean(&log_std.iter().map(|l| l.exp()).collect::<Vec<_>>())),
            diagnostics: {
                let mut d = diagnostics(&rollouts, &batch, &update, &after);
                d.append(&mut self.handover_diag);
                d
            },
            ..tally.metrics(i, &self.clock, self.env_steps, eval, &mut self.wall_s)
        };
        self.metrics.push(m.clone());
        Ok(m)
    }

    /// Algorithm 2 line 3's batch: the rollouts' samples (their reflections with
    /// `mirror_samples`), the kept iterations' (`reuse_iters`), advantages normalised
    /// (`norm_adv`); L_vio's data; the diagnostics at Θ_k.
    fn batch(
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

    /// Adam's rate per entry of Θ: `lr`, or the block's `lr_blocks` entry, times the fraction
    /// of the main phase's data still to come (`lr_anneal`), from before this iteration's
    /// rollouts.
    fn learning_rates(&self, params: &LcsParams) -> Vec<f64> {
        let s = &self.cfg.ppo;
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
        params
            .block_lens()
            .into_iter()
            .flat_map(|(name, len)| {
                let lr = s.lr_blocks.get(name).copied().unwrap_or(s.lr);
                std::iter::repeat_n(anneal * lr, len)
            })
            .collect()
    }

    /// Algorithm 2 line 2: this iteration's rollouts of the Gaussian LCS-MPC policy; rollout
    /// groups of `group_size` share the episode seed (start and goal), not the noise.
    fn rollouts(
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

    /// The PPO samples of this iteration's rollouts (μ_old from the rollout's solution, or a
    /// cold re-solve at Θ_k), V_φ's inputs and targets, and the episodes to keep for reuse.
    fn fresh_samples(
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
            let points: Vec<(Vec<f64>, [f64; 3])> = episodes
                .iter()
                .flat_map(|e| (0..e.len()).map(|t| (e.states[t].clone(), e.goal)))
                .collect();
            ctx.means(lcs_now, &points)
        };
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
                    steps.push(Some(ReplayStep {
                        x: sample.x.clone(),
                        u: sample.u.clone(),
                        logp_old: sample.logp_old,
                        mu_rollout: sample.mu_rollout.clone(),
                        warm: sample.warm.clone(),
                        horizon: Some(sample.horizon),
                    }));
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

    /// `ppo.mirror_samples`: appends each sample's reflection (state, goal and action
    /// mirrored, the same advantage), its log π_old and warm start from a cold solve at Θ_k at
    /// the reflected state; a failed solve drops it.
    fn add_mirrored_samples(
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
        let at_k = ppo::ppo_loss_with(ctx, params, log_std, &refs, self.cfg.ppo.clip, false, true)?;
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

    /// GePPO: appends the kept iterations' samples, their advantages by GAE with the current
    /// V_φ; a reused sample's clip is centred at π_θk/π_old, its log π_θk by a re-solve at Θ_k
    /// (warm from its latest solution, which the kept copy then follows); a failed re-solve
    /// drops the sample. Returns the failed re-solves.
    fn add_reused_samples(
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
        let at_k = ppo::ppo_loss_with(ctx, params, log_std, &old, s.clip, false, true)?;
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

    /// Algorithm 2 lines 4–7: the policy-improvement steps on L_c (eq. 7) — Adam's epochs over
    /// minibatches of `samples`, or one natural step on this iteration's own (the first
    /// `n_fresh`, whose surrogate at Θ_k is `before_loss`). Moves `params`; returns θ and the
    /// figures.
    #[allow(clippy::too_many_arguments)]
    fn improve(
        &mut self,
        ctx: &MpcContext<'_>,
        params: &mut LcsParams,
        log_std: &[f64],
        samples: &[Sample],
        n_fresh: usize,
        before_loss: f64,
        lr_theta: &[f64],
        vio_data: &lcs::Dataset,
        action_bound: f64,
    ) -> Result<Update, LearnError> {
        let s = self.cfg.ppo.clone();
        let tie = self.cfg.lcs.tie();
        let i = self.iter as u64;
        let blocks = params.block_lens();
        let mut grad_norms = vec![0.0; blocks.len()];
        let mut n_grads = 0usize;
        let mut up = Update {
            theta: params.theta(),
            log_std: self.log_std.clone(),
            clip_fracs: Vec::new(),
            kls: Vec::new(),
            ppo_losses: Vec::new(),
            grad_norms: Vec::new(),
            natural_alpha: f64::NAN,
            failures: 0,
            bounds: None,
            cost: None,
        };
        // `learn_bounds`: the bounds the minibatches plan with, moved by each update.
        let mut cur_bounds = ctx.bounds.clone();
        if s.learn_bounds && self.bounds_adam.is_none() {
            self.bounds_adam = Some(Adam::new(2 * cur_bounds.lo.len(), s.bounds_lr));
        }
        // `learn_cost`: likewise the cost weights.
        let mut cur_weights = ctx.weights.clone();
        if !s.learn_cost.is_empty() && self.cost_adam.is_none() {
            self.cost_adam = Some(Adam::new(s.learn_cost.len(), s.cost_lr));
        }
        if s.optimizer == Optimizer::Natural {
            let fresh: Vec<&Sample> = samples[..n_fresh].iter().collect();
            let step =
                natural_update(ctx, params, &mut up.theta, log_std, &fresh, before_loss, &s)?;
            up.failures += step.failures;
            if let Some(m) = &tie {
                m.symmetrize(params)?;
                up.theta = params.theta();
            }
            grad_norms = block_norms(&step.g, &blocks);
            n_grads = 1;
            up.natural_alpha = step.alpha;
        }
        let epochs = match s.optimizer {
            Optimizer::Adam => s.epochs,
            Optimizer::Natural => 0,
        };
        let mut idx: Vec<usize> = (0..samples.len()).collect();
        'epochs: for epoch in 0..epochs {
            idx.shuffle(&mut seeds::rng(
                self.cfg.seed,
                Purpose::Ppo,
                i,
                epoch as u64,
            ));
            for chunk in idx.chunks(s.minibatch) {
                let batch: Vec<&Sample> = chunk.iter().map(|&j| &samples[j]).collect();
                let cur_ls = match s.sigma_mode {
                    SigmaMode::Schedule => log_std.to_vec(),
                    SigmaMode::Learned => up.log_std.clone(),
                };
                let ctx_now = MpcContext {
                    weights: cur_weights.clone(),
                    bounds: &cur_bounds,
                    ..*ctx
                };
                let r = ppo::ppo_loss(&ctx_now, params, &cur_ls, &batch, s.clip, true)?;
                up.failures += r.failures;
                up.clip_fracs.push(r.clip_fraction);
                up.kls.push(r.approx_kl);
                up.ppo_losses.push(r.loss);
                for (gn, b) in grad_norms.iter_mut().zip(block_norms(&r.d_theta, &blocks)) {
                    *gn += b;
                }
                n_grads += 1;
                let mut g_theta: Vec<f64> = r.d_theta.iter().map(|g| s.beta * g).collect();
                if s.beta < 1.0 {
                    let (_, g_vio) = lcs::violation_loss_and_grad(params, vio_data, &self.cfg.vio)?;
                    for (g, gv) in g_theta.iter_mut().zip(g_vio) {
                        *g += (1.0 - s.beta) * gv;
                    }
                }
                let mut g_ls: Vec<f64> = match s.sigma_mode {
                    SigmaMode::Schedule => vec![0.0; up.log_std.len()],
                    SigmaMode::Learned => r.d_log_std.iter().map(|g| s.beta * g).collect(),
                };
                ppo::clip_grad_norm(&mut [&mut g_theta, &mut g_ls], s.max_grad_norm);
                self.theta_adam
                    .step_with(&mut up.theta, &g_theta, lr_theta)?;
                params.set_theta(&up.theta)?;
                if let Some(m) = &tie {
                    m.symmetrize(params)?;
                    up.theta = params.theta();
                }
                if let (true, Some(adam)) = (s.learn_bounds, self.bounds_adam.as_mut()) {
                    let mut b: Vec<f64> = cur_bounds
                        .lo
                        .iter()
                        .chain(&cur_bounds.hi)
                        .copied()
                        .collect();
                    let g: Vec<f64> = r.d_lo.iter().chain(&r.d_hi).map(|g| s.beta * g).collect();
                    adam.step(&mut b, &g)?;
                    let nu = cur_bounds.lo.len();
                    cur_bounds = admissible_bounds(&b[..nu], &b[nu..], action_bound, tie.is_some());
                    up.bounds = Some(cur_bounds.clone());
                }
                if let (false, Some(adam)) = (s.learn_cost.is_empty(), self.cost_adam.as_mut()) {
                    // In log space: dL/d log w = w dL/dw.
                    let mut logw: Vec<f64> = s
                        .learn_cost
                        .iter()
                        .map(|k| crate::cost::weight(&cur_weights, k).expect("checked").ln())
                        .collect();
                    let g: Vec<f64> = r
                        .d_cost
                        .iter()
                        .zip(&logw)
                        .map(|(g, l)| s.beta * g * l.exp())
                        .collect();
                    adam.step(&mut logw, &g)?;
                    for (k, l) in s.learn_cost.iter().zip(&logw) {
                        *crate::cost::weight_mut(&mut cur_weights, k).expect("checked") =
                            l.clamp(MIN_LOG_WEIGHT, MAX_LOG_WEIGHT).exp();
                    }
                    up.cost = Some(cur_weights.clone());
                }
                if s.sigma_mode == SigmaMode::Learned {
                    self.log_std_adam.step(&mut up.log_std, &g_ls)?;
                    let floor = s.sigma_floor.ln();
                    for l in &mut up.log_std {
                        *l = l.max(floor);
                    }
                }
                if s.target_kl > 0.0 && r.approx_kl > s.target_kl {
                    break 'epochs;
                }
            }
        }
        up.grad_norms = blocks
            .iter()
            .zip(grad_norms)
            .map(|((name, _), gn)| (name.to_string(), gn / n_grads.max(1) as f64))
            .collect();
        Ok(up)
    }
}

impl crate::run::Checkpoint for RlRun {
    fn check_restored(&self) -> Result<(), String> {
        crate::run::check_theta_len(&self.cfg, self.theta.len())?;
        crate::run::check_theta_len(&self.cfg, self.theta_adam.m.len())
            .map_err(|e| format!("{e} (Adam's moments of Θ)"))?;
        if self.log_std.len() != trifinger::NU {
            return Err(format!(
                "checkpoint log σ has {} entries, expected {}",
                self.log_std.len(),
                trifinger::NU
            ));
        }
        Ok(())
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
/// Optional keys beside these: `bounds_width` (`ppo.learn_bounds`: the mean width of the
/// bounds after the update, m) and `plan_cost_<key>` for each weight of eq. 13
/// (`ppo.learn_cost`: the planner's weights after the update); on the first main-phase
/// iteration with `ppo.handover_fits`, `handover_success_k` (each candidate's success on the
/// fixed goals, k = 0 the warm-up's model) and `handover_chosen` (the k chosen).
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

/// `ppo.learn_cost` keeps each learned weight within [e^MIN_LOG_WEIGHT, e^MAX_LOG_WEIGHT].
const MIN_LOG_WEIGHT: f64 = -20.0;
const MAX_LOG_WEIGHT: f64 = 20.0;

/// The narrowest bounds `ppo.learn_bounds` keeps (m): hi − lo at least this.
pub const MIN_BOUNDS_WIDTH: f64 = 1e-3;

/// `ppo.learn_bounds`: bounds after a step, made admissible: within the robot's
/// ±`action_bound`, hi − lo ≥ [`MIN_BOUNDS_WIDTH`] (about the midpoint), and with `mirror`
/// the average of the box and its reflection (`trifinger::symmetry::mirror_action`), as the
/// tied model's warm-up's trust region is.
pub fn admissible_bounds(lo: &[f64], hi: &[f64], action_bound: f64, mirror: bool) -> Bounds {
    let (mut lo, mut hi) = (lo.to_vec(), hi.to_vec());
    if mirror {
        // The reflection maps component i to ±component π(i); a sign flip swaps lo and hi.
        let n = lo.len();
        let (mut mlo, mut mhi) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n {
            let mut e = [0.0; trifinger::NU];
            e[i] = 1.0;
            let m = trifinger::symmetry::mirror_action(&e);
            let j = (0..n).find(|&j| m[j] != 0.0).expect("a signed permutation");
            if m[j] > 0.0 {
                (mlo[j], mhi[j]) = (lo[i], hi[i]);
            } else {
                (mlo[j], mhi[j]) = (-hi[i], -lo[i]);
            }
        }
        for i in 0..n {
            lo[i] = 0.5 * (lo[i] + mlo[i]);
            hi[i] = 0.5 * (hi[i] + mhi[i]);
        }
    }
    for i in 0..lo.len() {
        let (l, h) = (lo[i].max(-action_bound), hi[i].min(action_bound));
        if h - l >= MIN_BOUNDS_WIDTH {
            (lo[i], hi[i]) = (l, h);
        } else {
            let c = (0.5 * (l + h)).clamp(
                -action_bound + 0.5 * MIN_BOUNDS_WIDTH,
                action_bound - 0.5 * MIN_BOUNDS_WIDTH,
            );
            (lo[i], hi[i]) = (c - 0.5 * MIN_BOUNDS_WIDTH, c + 0.5 * MIN_BOUNDS_WIDTH);
        }
    }
    Bounds { lo, hi }
}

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
    fn admissible_bounds_clamp_keep_a_width_and_are_mirror_symmetric() {
        let b = admissible_bounds(
            &[-0.02, -0.004, 0.001, -0.003, -0.005, -0.002],
            &[0.01, 0.006, 0.0012, 0.004, 0.002, 0.003],
            0.015,
            false,
        );
        assert_eq!(b.lo[0], -0.015); // clamped to the robot's bound
        assert_eq!(b.hi[0], 0.01);
        // a too narrow interval widened about its midpoint
        assert!((b.hi[2] - b.lo[2] - MIN_BOUNDS_WIDTH).abs() < 1e-15);
        assert!((b.hi[2] + b.lo[2] - 0.0022).abs() < 1e-15);
        let m = admissible_bounds(&b.lo, &b.hi, 0.015, true);
        // the reflection of every admissible point of the symmetric box is admissible
        for corner in 0..64u32 {
            let u: Vec<f64> = (0..6)
                .map(|i| {
                    if corner >> i & 1 == 1 {
                        m.hi[i]
                    } else {
                        m.lo[i]
                    }
                })
                .collect();
            let r = trifinger::symmetry::mirror_action(&u);
            for (i, ri) in r.iter().enumerate() {
                assert!(*ri >= m.lo[i] - 1e-15 && *ri <= m.hi[i] + 1e-15, "{i}");
            }
        }
        // and symmetric bounds stay as they are
        assert_eq!(admissible_bounds(&m.lo, &m.hi, 0.015, true), m);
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
