//! What every training method is to the command line and the experiment engine: one
//! iteration at a time ([`TrainingRun::step`]) returning one line of `metrics.jsonl`
//! ([`IterMetrics`]), until done, with a checkpoint between iterations. The methods:
//! [`VioRun`] (the violation loss, Algorithm 1), [`RlRun`] (LCS-RL, Algorithm 2, and PPO
//! only), [`PddmRun`]; [`Run`] holds one of them, made from a configuration or restored from
//! its checkpoint.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::{de::DeserializeOwned, Deserialize, Serialize};

use lcs::LcsParams;
use trifinger::Task;

use crate::buffer::Episode;
use crate::clock::TaskClock;
use crate::config::{Method, TrainConfig};
use crate::eval::EvalResult;
use crate::pddm::PddmRun;
use crate::policy::Bounds;
use crate::rl::RlRun;
use crate::vio::VioRun;
use crate::LearnError;

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterMetrics {
    pub iter: usize,
    pub env_steps: usize,
    pub minutes_of_data: f64,
    /// On the fixed goal set; `null` where this iteration was not evaluated.
    pub success_rate: Option<f64>,
    pub ci95: Option<[f64; 2]>,
    pub mean_pos_err: Option<f64>,
    pub mean_yaw_err: Option<f64>,
    /// Mean violation loss over the last training epoch.
    pub train_loss: f64,
    /// Failed MPC solves during this iteration's collection and evaluation.
    pub mpc_failures: usize,
    /// Episodes in which MuJoCo became unstable during this iteration's collection (dropped
    /// from the data) and evaluation (counted as failures); absent when none.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub sim_failures: usize,
    /// Success of this iteration's training rollouts (with exploration noise).
    pub rollout_success: f64,
    /// Wall time since the run started (summed over resumed sessions), seconds.
    pub wall_s: f64,
    /// The process's CPU time (every thread) spent on the run so far, its evaluations
    /// included, summed over resumed sessions, seconds (absent in runs made before it was
    /// recorded). Like the wall times, it varies from run to run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
    /// PPO's own figures (main phase of `lcs-rl`/`ppo`; absent otherwise), over the last
    /// epoch's minibatches: the loss of eq. 4, the fraction of clipped ratios, the mean
    /// approximate KL; the value network's MSE after fitting; the policy's mean σ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ppo_loss: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip_fraction: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approx_kl: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_loss: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    /// Wall time of this iteration alone, seconds (0 in runs made before it was recorded).
    #[serde(default)]
    pub iter_wall_s: f64,
    /// This iteration's rollouts: the planner's and the environment's CPU per step, ms
    /// (per-thread CPU time, measured in the loop; absent in runs made before they were
    /// recorded). Like the wall times, they vary from run to run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_cpu_ms: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_cpu_ms: Option<f64>,
    /// The main phase's per-iteration diagnostics (keys in [`crate::rl::DIAGNOSTICS`]), one
    /// key of metrics.jsonl each; empty otherwise.
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub diagnostics: BTreeMap<String, f64>,
}

impl IterMetrics {
    /// Iteration `iter`'s metrics after `env_steps` steps (`minutes` of data) with the
    /// fixed-goal evaluation's figures (`None` where it was not evaluated); everything else
    /// zero or absent, for the method to set.
    pub fn new(iter: usize, env_steps: usize, minutes: f64, eval: Option<&EvalResult>) -> Self {
        Self {
            iter,
            env_steps,
            minutes_of_data: minutes,
            success_rate: eval.map(|e| e.success_rate),
            ci95: eval.map(|e| e.ci95),
            mean_pos_err: eval.map(|e| e.mean_pos_err),
            mean_yaw_err: eval.map(|e| e.mean_yaw_err),
            train_loss: 0.0,
            mpc_failures: 0,
            sim_failures: 0,
            rollout_success: 0.0,
            wall_s: 0.0,
            cpu_s: None,
            ppo_loss: None,
            clip_fraction: None,
            approx_kl: None,
            value_loss: None,
            sigma: None,
            iter_wall_s: 0.0,
            plan_cpu_ms: None,
            env_cpu_ms: None,
            diagnostics: BTreeMap::new(),
        }
    }
}

/// What a run has spent so far, summed over its resumed sessions: wall and process CPU time
/// (a run's checkpoint keeps both; one made before the CPU was recorded has 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Spent {
    pub wall_s: f64,
    #[serde(default)]
    pub cpu_s: f64,
}

/// When an iteration started: the wall clock and the process's CPU time.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Started {
    pub at: Instant,
    pub cpu_s: f64,
}

impl Started {
    pub(crate) fn now() -> Self {
        Self {
            at: Instant::now(),
            cpu_s: crate::collect::process_cpu_s(),
        }
    }
}

/// What an iteration tallies for its metrics, the same way for every method
/// ([`Tally::metrics`]).
pub(crate) struct Tally {
    /// When the iteration started.
    pub started: Started,
    /// The method's training loss (the violation loss's last epoch, L_vio at the new Θ, the
    /// ensemble's fit).
    pub train_loss: f64,
    /// Failed MPC solves (the collection's, and PPO's re-solves for LCS-RL).
    pub mpc_failures: usize,
    /// Episodes dropped because MuJoCo became unstable.
    pub sim_failures: usize,
    /// Success of the collected episodes.
    pub rollout_success: f64,
    /// The collected episodes' CPU, the planner's and the environment's.
    pub cpu: crate::collect::StepCpu,
}

impl Tally {
    /// The collected `episodes` (their simulation failures already dropped, `sim_failures`
    /// of them): their failed solves and success rate (NaN when none is left).
    pub(crate) fn of(episodes: &[Episode], sim_failures: usize, started: Started) -> Self {
        let rollout_success = if episodes.is_empty() {
            f64::NAN
        } else {
            episodes.iter().filter(|e| e.success).count() as f64 / episodes.len() as f64
        };
        Self {
            started,
            train_loss: 0.0,
            mpc_failures: episodes.iter().map(|e| e.mpc_failures).sum(),
            sim_failures,
            rollout_success,
            cpu: crate::collect::StepCpu::default(),
        }
    }

    /// The end of every method's iteration: iteration `iter`'s metrics after `env_steps`
    /// steps, this tally with the fixed-goal evaluation's failures added, and the wall times
    /// and CPU times (this iteration's, added to the run's `spent`). PPO's own figures are
    /// set by LCS-RL.
    pub(crate) fn metrics(
        self,
        iter: usize,
        clock: &TaskClock,
        env_steps: usize,
        eval: Option<EvalResult>,
        spent: &mut Spent,
    ) -> IterMetrics {
        let (eval_mpc, eval_sim) = eval
            .as_ref()
            .map_or((0, 0), |e| (e.mpc_failures, e.sim_failures));
        let iter_wall_s = self.started.at.elapsed().as_secs_f64();
        spent.wall_s += iter_wall_s;
        spent.cpu_s += crate::collect::process_cpu_s() - self.started.cpu_s;
        IterMetrics {
            train_loss: self.train_loss,
            mpc_failures: self.mpc_failures + eval_mpc,
            sim_failures: self.sim_failures + eval_sim,
            rollout_success: self.rollout_success,
            wall_s: spent.wall_s,
            cpu_s: Some(spent.cpu_s),
            iter_wall_s,
            plan_cpu_ms: self.cpu.plan_ms(),
            env_cpu_ms: self.cpu.env_ms(),
            ..IterMetrics::new(iter, env_steps, clock.minutes(env_steps), eval.as_ref())
        }
    }
}

/// A method's whole run state as a checkpoint. Every method's checkpoint is one format: the
/// JSON of its run (configuration, iteration, metrics, clock, model, optimiser state, data),
/// written by [`Checkpoint::to_checkpoint`] between iterations and restored by
/// [`Checkpoint::from_checkpoint`], which also checks what the configuration implies;
/// [`Run::from_checkpoint`] reads the method from the configuration.
pub trait Checkpoint: Serialize + DeserializeOwned {
    /// Why the restored state does not fit its own configuration (sizes), or `Ok`.
    fn check_restored(&self) -> Result<(), String>;

    /// Serialises the whole run state (JSON).
    fn to_checkpoint(&self) -> String {
        serde_json::to_string(self).expect("run state serialises")
    }

    /// Restores a run from [`Checkpoint::to_checkpoint`]'s output.
    fn from_checkpoint(text: &str) -> Result<Self, LearnError> {
        // A checkpoint from before `[mpc.native]`: its configuration's keys moved.
        let upgraded = crate::config::legacy::upgrade_checkpoint(text)?;
        let text = upgraded.as_deref().unwrap_or(text);
        let run: Self = serde_json::from_str(text)
            .map_err(|e| LearnError::Checkpoint(format!("malformed checkpoint: {e}")))?;
        run.check_restored().map_err(LearnError::Checkpoint)?;
        Ok(run)
    }
}

/// The model of Θ, built once into `cache` (a run keeps Θ and rebuilds its [`LcsParams`]
/// after a restore).
pub(crate) fn params_of<'a>(
    cache: &'a mut Option<LcsParams>,
    cfg: &TrainConfig,
    theta: &[f64],
) -> &'a LcsParams {
    cache.get_or_insert_with(|| {
        let mut p = cfg.lcs.zeros();
        p.set_theta(theta)
            .expect("checkpoint Θ has the configured length");
        p
    })
}

/// A restored Θ (or its optimiser's moments) has the length the configuration's LCS needs.
pub(crate) fn check_theta_len(cfg: &TrainConfig, len: usize) -> Result<(), String> {
    let expect = cfg.lcs.zeros().n_params();
    if len == expect {
        Ok(())
    } else {
        Err(format!(
            "checkpoint Θ has {len} entries, the configuration needs {expect}"
        ))
    }
}

/// One training method's run, between iterations.
pub trait TrainingRun {
    fn cfg(&self) -> &TrainConfig;
    /// Completed iterations.
    fn iter(&self) -> usize;
    fn metrics(&self) -> &[IterMetrics];
    /// Iterations of the whole run (estimated where the data per iteration decides).
    fn total_iterations(&self) -> usize;
    fn is_done(&self) -> bool;
    /// Runs the next iteration on `task` (the one the run was made for) and returns its
    /// metrics.
    fn step(&mut self, task: &Task) -> Result<IterMetrics, LearnError>;
    /// The current LCS; `None` for a method that learns none.
    fn lcs_params(&mut self) -> Option<&LcsParams>;
    /// The MPC's input bounds the current model plans with.
    fn bounds(&self, task: &Task) -> Bounds;
    /// The whole run state (JSON).
    fn to_checkpoint(&self) -> String;
}

macro_rules! training_run {
    ($t:ty, $params:path, $bounds:path) => {
        impl TrainingRun for $t {
            fn cfg(&self) -> &TrainConfig {
                &self.cfg
            }
            fn iter(&self) -> usize {
                self.iter
            }
            fn metrics(&self) -> &[IterMetrics] {
                &self.metrics
            }
            fn total_iterations(&self) -> usize {
                <$t>::total_iterations(self)
            }
            fn is_done(&self) -> bool {
                <$t>::is_done(self)
            }
            fn step(&mut self, task: &Task) -> Result<IterMetrics, LearnError> {
                <$t>::step(self, task)
            }
            fn lcs_params(&mut self) -> Option<&LcsParams> {
                $params(self)
            }
            fn bounds(&self, task: &Task) -> Bounds {
                $bounds(self, task)
            }
            fn to_checkpoint(&self) -> String {
                Checkpoint::to_checkpoint(self)
            }
        }
    };
}

fn vio_lcs(r: &mut VioRun) -> Option<&LcsParams> {
    Some(r.params())
}
fn rl_lcs(r: &mut RlRun) -> Option<&LcsParams> {
    Some(r.params())
}
fn no_lcs(_: &mut PddmRun) -> Option<&LcsParams> {
    None
}
/// PDDM plans within the robot's bounds.
fn robot_bounds(_: &PddmRun, task: &Task) -> Bounds {
    Bounds::symmetric(trifinger::NU, task.action_bound)
}

training_run!(VioRun, vio_lcs, VioRun::bounds);
training_run!(RlRun, rl_lcs, RlRun::bounds);
training_run!(PddmRun, no_lcs, robot_bounds);

/// A run of any method behind one interface ([`TrainingRun`], through `Deref`), for the
/// command line and the experiment engine.
#[derive(Clone, Debug)]
pub enum Run {
    Vio(Box<VioRun>),
    Rl(Box<RlRun>),
    Pddm(Box<PddmRun>),
}

impl Run {
    /// The MPC cost weights PPO trained (`ppo.learn_cost`), if any: the policy plans with them.
    pub fn learned_plan_cost(&self) -> Option<trifinger::CostWeights> {
        match self {
            Run::Rl(r) => r.plan_cost.clone(),
            _ => None,
        }
    }
}

impl std::ops::Deref for Run {
    type Target = dyn TrainingRun;
    fn deref(&self) -> &Self::Target {
        match self {
            Run::Vio(v) => v.as_ref(),
            Run::Rl(r) => r.as_ref(),
            Run::Pddm(p) => p.as_ref(),
        }
    }
}

impl std::ops::DerefMut for Run {
    fn deref_mut(&mut self) -> &mut Self::Target {
        match self {
            Run::Vio(v) => v.as_mut(),
            Run::Rl(r) => r.as_mut(),
            Run::Pddm(p) => p.as_mut(),
        }
    }
}

impl Run {
    /// A new run of `cfg` on `task`.
    pub fn new(cfg: TrainConfig, task: &Task) -> Result<Self, LearnError> {
        Ok(match cfg.method {
            Method::Vio => Run::Vio(Box::new(VioRun::new(cfg, task)?)),
            Method::LcsRl | Method::Ppo => Run::Rl(Box::new(RlRun::new(cfg, task)?)),
            Method::Pddm => Run::Pddm(Box::new(PddmRun::new(cfg, task)?)),
        })
    }

    /// Starts from a given LCS (transfer: `--init-model`) instead of the random one.
    pub fn with_initial_model(self, params: LcsParams) -> Result<Self, LearnError> {
        Ok(match self {
            Run::Vio(v) => Run::Vio(Box::new(v.with_initial_model(params)?)),
            Run::Rl(r) => Run::Rl(Box::new(r.with_initial_model(params)?)),
            Run::Pddm(_) => {
                return Err(LearnError::Config(
                    "an initial LCS model: method pddm learns no LCS".into(),
                ))
            }
        })
    }

    /// The PDDM run, when this is one.
    pub fn pddm(&self) -> Option<&PddmRun> {
        match self {
            Run::Pddm(p) => Some(p),
            _ => None,
        }
    }

    /// Restores any method's run from its checkpoint (the method recorded in its
    /// configuration).
    pub fn from_checkpoint(text: &str) -> Result<Self, LearnError> {
        #[derive(Deserialize)]
        struct Probe {
            cfg: ProbeCfg,
        }
        #[derive(Deserialize)]
        struct ProbeCfg {
            method: Method,
        }
        let probe: Probe = serde_json::from_str(text)
            .map_err(|e| LearnError::Checkpoint(format!("malformed checkpoint: {e}")))?;
        Ok(match probe.cfg.method {
            Method::Vio => Run::Vio(Box::new(VioRun::from_checkpoint(text)?)),
            Method::LcsRl | Method::Ppo => Run::Rl(Box::new(RlRun::from_checkpoint(text)?)),
            Method::Pddm => Run::Pddm(Box::new(PddmRun::from_checkpoint(text)?)),
        })
    }
}
