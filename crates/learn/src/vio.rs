//! Learning an LCS for the task by the violation-based loss: the paper's Algorithm 1
//! (LCS-RL's warm-up phase) and the whole method of its main baseline (Jin & Posa).
//!
//! ```text
//! iteration 0:  collect `random_rollouts` random rollouts; fit L_vio for `random_epochs`
//! iteration i:  collect N MPC rollouts (trust-region bounds, exploration noise);
//!               keep the latest `buffer_rollouts`; fit L_vio for N_p epochs;
//!               evaluate on the fixed goal set
//! ```
//!
//! Every random draw of iteration i comes from generators seeded by (seed, i), and the
//! state between iterations is exactly [`VioRun`]'s fields, so a run resumed from a
//! checkpoint continues with the same numbers as one that was never interrupted.

use serde::{Deserialize, Serialize};

use lcs::LcsParams;
use trifinger::Task;

use crate::buffer::Buffer;
use crate::clock::TaskClock;
use crate::collect::{drop_sim_failures, Behaviour, EpisodeSpec};
use crate::config::TrainConfig;
use crate::eval::scheduled_evaluation;
use crate::policy::Bounds;
use crate::run::{IterMetrics, Tally};
use crate::seeds::{self, Purpose};
use crate::LearnError;

/// The whole state of a violation-loss run between iterations.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct VioRun {
    pub cfg: TrainConfig,
    /// Completed iterations (0 before the random phase).
    pub iter: usize,
    pub theta: Vec<f64>,
    pub buffer: Buffer,
    pub env_steps: usize,
    pub metrics: Vec<IterMetrics>,
    /// Wall and CPU time spent so far (`wall_s`, `cpu_s` in the checkpoint).
    #[serde(flatten)]
    pub spent: crate::run::Spent,
    /// The task's control step and episode length, from the task the run was made for.
    #[serde(flatten)]
    pub clock: TaskClock,
    #[serde(skip)]
    params: Option<LcsParams>,
}

impl VioRun {
    /// A new run of `cfg` on `task`.
    pub fn new(mut cfg: TrainConfig, task: &Task) -> Result<Self, LearnError> {
        cfg.resolve_for(task);
        cfg.check_task(task)?;
        Self::with_clock(cfg, TaskClock::of(task))
    }

    /// A new run of `cfg` on a task with this clock (its checks against the task already
    /// made).
    pub(crate) fn with_clock(cfg: TrainConfig, clock: TaskClock) -> Result<Self, LearnError> {
        cfg.validate()?;
        let dims = cfg.lcs.dims();
        let mut params = LcsParams::random(
            dims,
            cfg.lcs.s,
            cfg.lcs.learn_c,
            cfg.lcs.init_scale,
            seeds::derive(cfg.seed, Purpose::Init, 0, 0),
        );
        if let Some(m) = cfg.lcs.tie() {
            m.symmetrize(&mut params)?;
        }
        Ok(Self {
            iter: 0,
            theta: params.theta(),
            buffer: Buffer::new(cfg.warmup.buffer_rollouts),
            env_steps: 0,
            metrics: Vec::new(),
            spent: crate::run::Spent::default(),
            clock,
            params: Some(params),
            cfg,
        })
    }

    /// Starts from a given model (transfer: `--init-model`) instead of the random one.
    pub fn with_initial_model(mut self, mut params: LcsParams) -> Result<Self, LearnError> {
        if params.dims() != self.cfg.lcs.dims() {
            return Err(LearnError::Config(format!(
                "initial model has dims {:?}, the task needs nx={}, nu={}, nλ={} (lcs.n_lambda)",
                params.dims(),
                trifinger::NX,
                trifinger::NU,
                self.cfg.lcs.n_lambda
            )));
        }
        // A run keeps Θ and rebuilds its model from it with the configuration's s and learn_c
        // (a checkpoint holds Θ only): a model of another s or learn_c would change at the
        // first resume.
        let (s, learn_c) = (self.cfg.lcs.s, self.cfg.lcs.learn_c);
        if (params.s - s).abs() > 1e-12 * s.abs().max(1.0) || params.learn_c != learn_c {
            return Err(LearnError::Config(format!(
                "initial model has s = {} and learn_c = {}, the configuration lcs.s = {s} and \
                 lcs.learn_c = {learn_c}; a run rebuilds its model from Θ with the \
                 configuration's, so set [lcs] s = {} and learn_c = {} in the configuration",
                params.s, params.learn_c, params.s, params.learn_c
            )));
        }
        if let Some(m) = self.cfg.lcs.tie() {
            m.symmetrize(&mut params)?; // the nearest tied model
        }
        self.theta = params.theta();
        self.params = Some(params);
        Ok(self)
    }

    /// Total iterations: the random phase plus `warmup.iterations`.
    pub fn total_iterations(&self) -> usize {
        1 + self.cfg.warmup.iterations
    }

    pub fn is_done(&self) -> bool {
        self.iter >= self.total_iterations()
    }

    /// The current model.
    pub fn params(&mut self) -> &LcsParams {
        crate::run::params_of(&mut self.params, &self.cfg, &self.theta)
    }

    /// The MPC's input bounds at iteration `iter`: the trust region around the buffer's
    /// actions, mean ± k·growth^iter·std, intersected with the robot's bounds (docs/reference.md §3);
    /// the robot's alone after `warmup.trust_until_iter`.
    pub fn bounds(&self, task: &Task) -> Bounds {
        let nu = trifinger::NU;
        let b = task.action_bound;
        let w = &self.cfg.warmup;
        let past_trust = w.trust_until_iter > 0 && self.iter > w.trust_until_iter;
        if !w.trust_region || past_trust || self.buffer.episodes.is_empty() {
            return Bounds::symmetric(nu, b);
        }
        let (mean, std) = self.buffer.action_stats(nu, w.mirrored());
        let k = w.trust_k_std * w.trust_growth.powi(self.iter as i32);
        let mut out = Bounds::symmetric(nu, b);
        for i in 0..nu {
            let (mut lo, mut hi) = (mean[i] - k * std[i], mean[i] + k * std[i]);
            if w.trust_include_zero {
                (lo, hi) = (lo.min(0.0), hi.max(0.0));
            }
            let (lo, hi) = (lo.max(-b), hi.min(b));
            if lo < hi {
                out.lo[i] = lo;
                out.hi[i] = hi;
            }
        }
        out
    }

    /// Runs the next iteration and returns its metrics.
    pub fn step(&mut self, task: &Task) -> Result<IterMetrics, LearnError> {
        self.clock.check(task)?;
        let started = crate::run::Started::now();
        let i = self.iter;
        let w = self.cfg.warmup.clone();
        let lcs_now = self.params().to_lcs();
        let bounds = self.bounds(task);

        // Collect: random rollouts first, MPC rollouts after.
        let (n_roll, epochs) = if i == 0 {
            (w.random_rollouts, w.random_epochs)
        } else {
            (w.rollouts_per_iter, w.epochs_per_iter)
        };
        let specs: Vec<EpisodeSpec> = (0..n_roll)
            .map(|k| EpisodeSpec {
                seed: seeds::derive(self.cfg.seed, Purpose::Rollout, i as u64, k as u64),
                goal: None,
                noise_seed: None,
            })
            .collect();
        // The collecting planner's yaw weights (warmup.collect_yaw_scale; none: the planner's).
        let collect_mpc = (w.collect_yaw_scale != 1.0)
            .then(|| collect_settings(&self.cfg.mpc, task, w.collect_yaw_scale));
        let behaviour = if i == 0 {
            match w.random_policy {
                crate::config::RandomPolicy::Uniform => Behaviour::Random,
                crate::config::RandomPolicy::Push => Behaviour::RandomPush,
            }
        } else {
            Behaviour::Mpc {
                lcs: &lcs_now,
                settings: collect_mpc.as_ref().unwrap_or(&self.cfg.mpc),
                bounds: &bounds,
                explore_std: w.explore_std,
            }
        };
        let (eps, cpu) = crate::collect::collect_timed(task, behaviour, &specs)?;
        let (episodes, sim_failures) = drop_sim_failures(eps);
        let mut tally = Tally::of(&episodes, sim_failures, started);
        tally.cpu = cpu;
        self.env_steps += episodes.iter().map(|e| e.len()).sum::<usize>();
        self.buffer.extend(episodes);

        // Fit: the violation loss on the whole buffer (Adam reset at every call, docs/reference.md §2).
        let data = lcs::Dataset::new(
            trifinger::NX,
            trifinger::NU,
            &self.buffer.transitions(w.mirrored()),
        )?;
        let mut params = self.params().clone();
        let report = lcs::train_tied(
            &mut params,
            &data,
            epochs,
            &self.cfg.vio,
            seeds::derive(self.cfg.seed, Purpose::Train, i as u64, 0),
            self.cfg.lcs.tie().as_ref(),
        )?;
        let train_loss = report.final_loss();
        self.theta = params.theta();
        self.params = Some(params);
        self.iter += 1;

        // Evaluate on the fixed goals with the updated model.
        let last = self.iter == self.total_iterations();
        let lcs_new = self.params().to_lcs();
        let eval = scheduled_evaluation(
            task,
            &lcs_new,
            &self.cfg,
            &self.bounds(task),
            self.iter,
            last,
        )?;
        tally.train_loss = train_loss;
        let m = tally.metrics(i, &self.clock, self.env_steps, eval, &mut self.spent);
        self.metrics.push(m.clone());
        Ok(m)
    }
}

impl crate::run::Checkpoint for VioRun {
    fn check_restored(&self) -> Result<(), String> {
        crate::run::check_theta_len(&self.cfg, self.theta.len())
    }
}

/// `mpc` with the planner's yaw weights (`[mpc.plan_cost]` on the task's) times `scale`.
fn collect_settings(
    mpc: &crate::config::MpcSettings,
    task: &Task,
    scale: f64,
) -> crate::config::MpcSettings {
    let mut m = mpc.clone();
    let w = m.plan_cost.apply(&task.cost);
    m.plan_cost.obj_yaw = Some(w.obj_yaw * scale);
    m.plan_cost.final_obj_yaw = Some(w.final_obj_yaw * scale);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collecting_planner_scales_the_yaw_weights_alone() {
        let task = Task::builtin("wrench").unwrap();
        let mut mpc = crate::config::MpcSettings::default();
        mpc.plan_cost.obj_yaw = Some(0.5);
        let base = mpc.plan_cost.apply(&task.cost);
        let scaled = collect_settings(&mpc, &task, 3.0)
            .plan_cost
            .apply(&task.cost);
        assert_eq!(scaled.obj_yaw, 1.5);
        assert_eq!(scaled.final_obj_yaw, 3.0 * task.cost.final_obj_yaw);
        let unyaw = |w: &trifinger::CostWeights| {
            [w.tip_obj, w.obj_pos, w.u, w.final_tip_obj, w.final_obj_pos]
        };
        assert_eq!(unyaw(&scaled), unyaw(&base));
    }
}
