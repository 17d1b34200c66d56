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
//!
//! The run's parts, one file each: `rollouts` (Algorithm 2 line 2), `samples` (line 3:
//! PPO samples and advantages), `mirror` and `replay` (reflected and reused samples),
//! `update` (lines 4–7: the policy-improvement steps), `optimizer` (one Adam over the
//! policy's parameter groups), `natural` (the natural step),
//! `iteration` (one main-phase iteration, end to end), `handover` (from the warm-up to
//! the main phase), `diagnostics` (what an iteration records), `bounds` (learned bounds).

mod bounds;
mod diagnostics;
mod handover;
mod iteration;
mod mirror;
mod natural;
mod optimizer;
mod replay;
mod rollouts;
mod samples;
mod update;

pub use bounds::{admissible_bounds, MIN_BOUNDS_WIDTH};
pub use diagnostics::{explained_variance, DIAGNOSTICS};
pub use replay::{ReplayEpisode, ReplayStep};

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use lcs::LcsParams;
use trifinger::Task;

use crate::clock::TaskClock;
use crate::config::{Method, MpcSettings, TrainConfig};
use crate::gaussian::{self, SigmaMode};
use crate::policy::Bounds;
use crate::ppo::{self};
use crate::run::IterMetrics;
use crate::seeds::{self, Purpose};
use crate::value::{value_features, ValueNet};
use crate::vio::VioRun;
use crate::LearnError;
use optimizer::PolicyOptimizer;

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
    /// Adam's state for each parameter group of the policy (Θ, log σ, and the bounds and
    /// cost weights where PPO trains them).
    #[serde(flatten)]
    pub opt: PolicyOptimizer,
    pub value: ValueNet,
    /// The MPC's input bounds at the start of the main phase (set at its first iteration):
    /// the robot's, or the warm-up's trust region (`keep_warmup_bounds`, `bounds_widen_iters`).
    pub main_bounds: Option<Bounds>,
    pub env_steps: usize,
    /// The task's control step and episode length, from the task the run was made for.
    #[serde(flatten)]
    pub clock: TaskClock,
    pub metrics: Vec<IterMetrics>,
    /// Wall and CPU time spent so far (`wall_s`, `cpu_s` in the checkpoint).
    #[serde(flatten)]
    pub spent: crate::run::Spent,
    /// The last `ppo.reuse_iters` main-phase iterations' episodes, oldest first.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub replay: Vec<Vec<ReplayEpisode>>,
    /// `ppo.learn_cost`: the MPC's cost weights PPO trained, from its first update (`None`:
    /// the configuration's, [`MpcSettings::plan_cost`] on the task's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_cost: Option<trifinger::CostWeights>,
    /// `ppo.handover_best`: the warm-up's Θ at each of its evaluations, with the iteration,
    /// candidates for the hand-over.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warmup_snapshots: Vec<(usize, Vec<f64>)>,
    #[serde(skip)]
    params: Option<LcsParams>,
    /// The hand-over's diagnostics ([`RlRun::handover_model`]), for the first main-phase
    /// iteration's metrics (a resume before it redoes the hand-over, seeded alike).
    #[serde(skip)]
    handover_diag: BTreeMap<String, f64>,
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
        for &key in &cfg.ppo.learn_cost {
            if crate::cost::weight(&start, key) <= 0.0 {
                return Err(LearnError::Config(format!(
                    "ppo.learn_cost: the planner's weight {} is 0 (the task's [cost] or \
                     [mpc.plan_cost]); it is learned in log space and must start above 0",
                    key.key()
                )));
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
            opt: PolicyOptimizer::new(n_theta, nu, s),
            value: ValueNet::new(
                trifinger::NX + 1,
                s.value_lr,
                seeds::derive(cfg.seed, Purpose::Init, 0, 1),
            ),
            main_bounds: None,
            env_steps: 0,
            clock,
            metrics: Vec::new(),
            spent: crate::run::Spent::default(),
            replay: Vec::new(),
            warmup_snapshots: Vec::new(),
            plan_cost: None,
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
            self.spent = v.spent;
            if self.cfg.ppo.handover_best && m.success_rate.is_some() {
                self.warmup_snapshots.push((m.iter, v.theta.clone()));
            }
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
}

impl crate::run::Checkpoint for RlRun {
    fn check_restored(&self) -> Result<(), String> {
        crate::run::check_theta_len(&self.cfg, self.theta.len())?;
        crate::run::check_theta_len(&self.cfg, self.opt.theta.m.len())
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
