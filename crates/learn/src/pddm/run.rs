//! The PDDM training run ([`PddmRun`]): rollouts with filtered MPPI through the ensemble,
//! fits on all data, evaluation on the fixed goal set.

use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use trifinger::{Env, Goal, Task};

use super::ensemble::{Ensemble, Sample};
use super::mppi::{BatchDynamics, Mppi, Objective};
use super::PddmSettings;
use crate::buffer::{Buffer, Episode};
use crate::clock::TaskClock;
use crate::collect::{
    collect_timed, drop_sim_failures, run_episode_with, Act, Actor, Behaviour, EpisodeSpec,
};
use crate::config::{Method, TrainConfig};
use crate::eval::{eval_specs, summarise, EvalResult};
use crate::run::{IterMetrics, Tally};
use crate::seeds::{self, Purpose};
use crate::LearnError;

/// Every transition (x_t, u_t, x_{t+1}) of these episodes, in order.
pub fn samples_of(episodes: &[Episode]) -> Vec<Sample<'_>> {
    episodes
        .iter()
        .flat_map(|e| {
            (0..e.len()).map(move |t| Sample {
                x: &e.states[t],
                u: &e.actions[t],
                x_next: &e.states[t + 1],
            })
        })
        .collect()
}

/// The ensemble as the planner's batched dynamics.
pub struct EnsembleDynamics<'a> {
    pub ensemble: &'a Ensemble,
    /// candle (true) or the plain-Rust loop for the forward pass.
    pub candle: bool,
}

impl BatchDynamics for EnsembleDynamics<'_> {
    fn n_models(&self) -> usize {
        self.ensemble.members.len()
    }
    fn nx(&self) -> usize {
        self.ensemble.nx
    }
    fn nu(&self) -> usize {
        self.ensemble.nu
    }
    fn predict(&self, xs: &[&[f64]], u: &[f64], n: usize) -> Vec<Vec<f64>> {
        self.ensemble.predict_members(xs, u, n, self.candle)
    }
}

/// The task's reward (eq. 14 without the non-smooth failure penalty): r = −C(x, u), and the
/// terminal −C_f(x_H) (eq. 13).
pub struct TaskObjective {
    pub weights: trifinger::CostWeights,
    pub goal: Goal,
}

impl Objective for TaskObjective {
    fn reward(&self, x: &[f64], u: &[f64]) -> f64 {
        let x: &[f64; trifinger::NX] = x.try_into().expect("state of length NX");
        let u: &[f64; trifinger::NU] = u.try_into().expect("action of length NU");
        -trifinger::stage_cost(&self.weights, x, u, &self.goal)
    }
    fn terminal(&self, x: &[f64]) -> f64 {
        let x: &[f64; trifinger::NX] = x.try_into().expect("state of length NX");
        -trifinger::final_cost(&self.weights, x, &self.goal)
    }
}

/// One episode of the MPPI planner through `ensemble` (planning noise seeded by `spec`).
/// Also returns the planning time of every step (s).
pub fn run_mppi_episode(
    env: &mut Env,
    ensemble: &Ensemble,
    s: &PddmSettings,
    spec: EpisodeSpec,
) -> Result<(Episode, crate::collect::Timing), LearnError> {
    let task = env.task();
    let mut actor = MppiActor {
        planner: Mppi::new(s.mppi(), trifinger::NU, task.action_bound),
        dynamics: EnsembleDynamics {
            ensemble,
            candle: s.candle_forward(),
        },
        weights: task.cost.clone(),
    };
    run_episode_with(env, &mut actor, spec)
}

/// PDDM's controller: MPPI on the ensemble's predictions of the task's cost.
struct MppiActor<'a> {
    planner: Mppi,
    dynamics: EnsembleDynamics<'a>,
    weights: trifinger::CostWeights,
}

impl Actor for MppiActor<'_> {
    fn act(&mut self, x: &[f64; trifinger::NX], goal: &Goal, rng: &mut ChaCha8Rng) -> Act {
        let objective = TaskObjective {
            weights: self.weights.clone(),
            goal: *goal,
        };
        Act {
            u: self.planner.act(&self.dynamics, &objective, x, rng),
            record: None,
        }
    }
    fn failures(&self) -> usize {
        self.planner.degenerate
    }
}

/// Runs every episode of `specs` with the MPPI planner in parallel (results in the order of
/// `specs`, independent of the thread count); also every step's planning time (wall) and the
/// steps' CPU split.
pub fn collect_mppi(
    task: &Task,
    ensemble: &Ensemble,
    s: &PddmSettings,
    specs: &[EpisodeSpec],
) -> Result<(Vec<Episode>, Vec<f64>, crate::collect::StepCpu), LearnError> {
    let out: Vec<(Episode, crate::collect::Timing)> = specs
        .par_iter()
        .map_init(
            || Env::new(task).map_err(LearnError::from),
            |env, spec| match env {
                Ok(env) => run_mppi_episode(env, ensemble, s, *spec),
                Err(e) => Err(LearnError::Config(format!(
                    "setting up a rollout worker: {e}"
                ))),
            },
        )
        .collect::<Result<_, _>>()?;
    let times = out
        .iter()
        .flat_map(|(_, t)| t.plan_wall_s.iter().copied())
        .collect();
    let mut cpu = crate::collect::StepCpu::default();
    for (_, t) in &out {
        cpu.add(&t.cpu);
    }
    Ok((out.into_iter().map(|(e, _)| e).collect(), times, cpu))
}

/// The MPPI planner (its own seeded noise, no other exploration) on the run's fixed goal set.
pub fn evaluate_pddm(
    task: &Task,
    ensemble: &Ensemble,
    s: &PddmSettings,
    seed: u64,
    n_goals: usize,
) -> Result<EvalResult, LearnError> {
    let (eps, _, _) = collect_mppi(task, ensemble, s, &eval_specs(seed, n_goals, &task.goal))?;
    Ok(summarise(&eps))
}

/// The whole state of a PDDM run between iterations.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PddmRun {
    pub cfg: TrainConfig,
    /// Completed iterations (0 before the random phase).
    pub iter: usize,
    pub ensemble: Ensemble,
    /// All rollouts so far.
    pub data: Buffer,
    pub env_steps: usize,
    pub metrics: Vec<IterMetrics>,
    /// Wall and CPU time spent so far (`wall_s`, `cpu_s` in the checkpoint).
    #[serde(flatten)]
    pub spent: crate::run::Spent,
    /// Seconds of the last iteration's fit.
    pub last_fit_s: Option<f64>,
    /// Median planning time per step of the last iteration's rollouts (s; none for random).
    pub last_plan_s: Option<f64>,
    /// The task's control step and episode length, from the task the run was made for.
    #[serde(flatten)]
    pub clock: TaskClock,
}

impl PddmRun {
    /// A new run of `cfg` on `task`.
    pub fn new(mut cfg: TrainConfig, task: &Task) -> Result<Self, LearnError> {
        cfg.resolve_for(task);
        cfg.validate()?;
        cfg.check_task(task)?;
        if cfg.method != Method::Pddm {
            return Err(LearnError::Config(format!(
                "method {} is not pddm",
                cfg.method
            )));
        }
        let p = &cfg.pddm;
        let ensemble = Ensemble::new(
            trifinger::NX,
            trifinger::NU,
            &p.hidden,
            p.ensemble,
            seeds::derive(cfg.seed, Purpose::Init, 0, 2),
        );
        Ok(Self {
            iter: 0,
            ensemble,
            data: Buffer::new(usize::MAX),
            env_steps: 0,
            metrics: Vec::new(),
            spent: crate::run::Spent::default(),
            last_fit_s: None,
            last_plan_s: None,
            clock: TaskClock::of(task),
            cfg,
        })
    }

    /// The random phase plus `warmup.iterations` (the violation-loss run's schedule).
    pub fn total_iterations(&self) -> usize {
        1 + self.cfg.warmup.iterations
    }

    pub fn is_done(&self) -> bool {
        self.iter >= self.total_iterations()
    }

    /// Runs the next iteration and returns its metrics.
    pub fn step(&mut self, task: &Task) -> Result<IterMetrics, LearnError> {
        self.clock.check(task)?;
        let started = crate::run::Started::now();
        let i = self.iter;
        let w = self.cfg.warmup.clone();
        let p = self.cfg.pddm.clone();
        let n_roll = if i == 0 {
            w.random_rollouts
        } else {
            w.rollouts_per_iter
        };
        let specs: Vec<EpisodeSpec> = (0..n_roll)
            .map(|k| EpisodeSpec {
                seed: seeds::derive(self.cfg.seed, Purpose::Rollout, i as u64, k as u64),
                goal: None,
                noise_seed: None,
            })
            .collect();
        let (eps, cpu) = if i == 0 {
            self.last_plan_s = None;
            collect_timed(task, Behaviour::Random, &specs)?
        } else {
            let (eps, mut times, cpu) = collect_mppi(task, &self.ensemble, &p, &specs)?;
            self.last_plan_s = Some(crate::stats::median(&mut times));
            (eps, cpu)
        };
        let (episodes, sim_failures) = drop_sim_failures(eps);
        let mut tally = Tally::of(&episodes, sim_failures, started);
        tally.cpu = cpu;
        self.env_steps += episodes.iter().map(|e| e.len()).sum::<usize>();
        self.data.extend(episodes);

        // Fit every member on all data.
        let t_fit = Instant::now();
        let samples = samples_of(&self.data.episodes);
        let mut ensemble = self.ensemble.clone();
        let train_loss = ensemble.fit(
            &samples,
            p.fit(),
            seeds::derive(self.cfg.seed, Purpose::Train, i as u64, 0),
        )?;
        self.ensemble = ensemble;
        self.last_fit_s = Some(t_fit.elapsed().as_secs_f64());
        self.iter += 1;

        // Evaluate with the planner on the fixed goals, on the other methods' schedule.
        let last = self.is_done();
        let eval = if last || (self.iter - 1).is_multiple_of(self.cfg.eval.every) {
            Some(evaluate_pddm(
                task,
                &self.ensemble,
                &p,
                self.cfg.eval.seed,
                self.cfg.eval.n_goals,
            )?)
        } else {
            None
        };
        tally.train_loss = train_loss;
        let m = tally.metrics(i, &self.clock, self.env_steps, eval, &mut self.spent);
        self.metrics.push(m.clone());
        Ok(m)
    }
}

impl crate::run::Checkpoint for PddmRun {
    fn check_restored(&self) -> Result<(), String> {
        self.ensemble
            .validate()
            .map_err(|e| format!("ensemble: {e}"))?;
        if self.ensemble.members.len() != self.cfg.pddm.ensemble {
            return Err(format!(
                "checkpoint has {} ensemble members, the configuration needs {}",
                self.ensemble.members.len(),
                self.cfg.pddm.ensemble
            ));
        }
        Ok(())
    }
}
