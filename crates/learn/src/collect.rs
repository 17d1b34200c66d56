//! Rollouts on the task: the uniform random policy, and the LCS-MPC policy with Gaussian
//! exploration noise. A batch of rollouts runs in parallel (rayon), each with its own
//! seeded generator and environment, so results do not depend on the thread count.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use trifinger::{Env, Goal, Task};

use crate::buffer::Episode;
use crate::config::MpcSettings;
use crate::policy::{Bounds, MpcPolicy};
use crate::LearnError;

/// Who acts during a rollout.
#[derive(Clone, Copy)]
pub enum Behaviour<'a> {
    /// Each action uniform in ±action_bound.
    Random,
    /// Pushes toward a random point of the goal range (`trifinger::policy::PushPolicy`; the
    /// point drawn at the episode's first step, independent of its goal) plus uniform noise
    /// in ±action_bound/2 on each component.
    RandomPush,
    /// The LCS-MPC policy plus N(0, explore_std²) noise per component (0: none).
    Mpc {
        lcs: &'a lcs::Lcs,
        settings: &'a MpcSettings,
        bounds: &'a Bounds,
        explore_std: f64,
    },
    /// The LCS-MPC stochastic policy (eq. 6): u ~ N(μ_Θ(x), diag(exp(log_std))²); the episode
    /// records the sampled action in `sampled`, the executed one is clipped to the bounds.
    Gaussian {
        lcs: &'a lcs::Lcs,
        settings: &'a MpcSettings,
        bounds: &'a Bounds,
        log_std: &'a [f64],
    },
}

/// One rollout specification: the episode's seed (initial noise, goal when `goal` is None,
/// exploration noise unless `noise_seed` is given) and optionally a fixed goal.
#[derive(Clone, Copy, Debug)]
pub struct EpisodeSpec {
    pub seed: u64,
    pub goal: Option<Goal>,
    /// The policy's own noise stream; `None`: derived from `seed`. (Episodes of one seed and
    /// different noise seeds start alike and act differently: PPO's rollout groups.)
    pub noise_seed: Option<u64>,
}

/// The seed of a policy's own random stream, from the episode's seed: apart from the
/// environment's use of the same seed (the one place this mixing constant is written).
pub fn policy_stream_seed(episode_seed: u64) -> u64 {
    episode_seed ^ 0xA5A5_5A5A_F00D_BEEF
}

/// What acted at one step: the action, and for the Gaussian policy the sampled action and
/// the MPC solution behind its mean (recorded in the episode).
pub struct Act {
    pub u: Vec<f64>,
    pub record: Option<(Vec<f64>, Option<mpc::MpcSolution>)>,
}

use serde::Serialize;

/// The process's CPU time, seconds (`CLOCK_PROCESS_CPUTIME_ID`: every thread's, user and
/// system).
pub fn process_cpu_s() -> f64 {
    clock_s(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// The calling thread's CPU time, seconds (`CLOCK_THREAD_CPUTIME_ID`): what a step costs this
/// thread, whatever else the machine runs (the wall clock counts the other rollouts too).
pub fn thread_cpu_s() -> f64 {
    clock_s(libc::CLOCK_THREAD_CPUTIME_ID)
}

fn clock_s(clock: libc::clockid_t) -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec it is given; the clock id is a constant.
    let rc = unsafe { libc::clock_gettime(clock, &mut t) };
    if rc != 0 {
        return f64::NAN;
    }
    t.tv_sec as f64 + 1e-9 * t.tv_nsec as f64
}

/// The CPU time of a closed loop's steps (per-thread, [`thread_cpu_s`]), split into the
/// planner's (the actor: LCS-MPC, MPPI, a scripted policy) and the environment's (MuJoCo and
/// the controller).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StepCpu {
    pub steps: usize,
    pub plan_s: f64,
    pub env_s: f64,
}

impl StepCpu {
    pub fn add(&mut self, o: &StepCpu) {
        self.steps += o.steps;
        self.plan_s += o.plan_s;
        self.env_s += o.env_s;
    }
    /// The planner's CPU per step, ms (None without steps).
    pub fn plan_ms(&self) -> Option<f64> {
        (self.steps > 0).then(|| 1e3 * self.plan_s / self.steps as f64)
    }
    /// The environment's CPU per step, ms (None without steps).
    pub fn env_ms(&self) -> Option<f64> {
        (self.steps > 0).then(|| 1e3 * self.env_s / self.steps as f64)
    }
}

/// What one episode's loop timed: each step's `act` wall time (s), and the CPU split.
#[derive(Clone, Debug, Default)]
pub struct Timing {
    pub plan_wall_s: Vec<f64>,
    pub cpu: StepCpu,
}

/// A controller that the one episode loop ([`run_episode_with`]) drives.
pub trait Actor {
    /// Called once before the episode's first step.
    fn reset(&mut self) {}
    /// u_t for x_t (clipped to the action bound by the loop), drawing any noise from `rng`.
    fn act(&mut self, x: &[f64; trifinger::NX], goal: &Goal, rng: &mut ChaCha8Rng) -> Act;
    /// Failed solves so far (MPC fallbacks, degenerate MPPI weights).
    fn failures(&self) -> usize {
        0
    }
    /// Whether the episode records the sampled actions and plans (`Episode::sampled`,
    /// `Episode::plans`).
    fn records(&self) -> bool {
        false
    }
}

/// The one episode loop: reset with the spec's seed and goal, act, clip to ±action_bound, step;
/// a simulation failure ends the episode there ([`Episode::stop_at_sim_failure`]). Also
/// returns what it timed ([`Timing`]).
pub fn run_episode_with(
    env: &mut Env,
    actor: &mut dyn Actor,
    spec: EpisodeSpec,
) -> Result<(Episode, Timing), LearnError> {
    let task = env.task().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(
        spec.noise_seed
            .unwrap_or_else(|| policy_stream_seed(spec.seed)),
    );
    let mut x = env.reset(spec.seed, spec.goal);
    let goal = env.goal();
    actor.reset();
    let failures_before = actor.failures();
    let records = actor.records();
    let mut ep = Episode {
        goal: goal.to_array(),
        states: vec![x.to_vec()],
        actions: Vec::with_capacity(task.episode_len),
        rewards: Vec::with_capacity(task.episode_len),
        success: false,
        final_pos_err: f64::NAN,
        final_yaw_err: f64::NAN,
        max_tilt: 0.0,
        mpc_failures: 0,
        sampled: records.then(Vec::new),
        plans: records.then(Vec::new),
        sim_failed: false,
    };
    let mut times = Timing {
        plan_wall_s: Vec::with_capacity(task.episode_len),
        cpu: StepCpu::default(),
    };
    let b = task.action_bound;
    for _ in 0..task.episode_len {
        let t0 = Instant::now();
        let c0 = thread_cpu_s();
        let Act { mut u, record } = actor.act(&x, &goal, &mut rng);
        let c1 = thread_cpu_s();
        times.plan_wall_s.push(t0.elapsed().as_secs_f64());
        for ui in &mut u {
            *ui = ui.clamp(-b, b);
        }
        let stepped = env.step(&u);
        times.cpu.steps += 1;
        times.cpu.plan_s += c1 - c0;
        times.cpu.env_s += thread_cpu_s() - c1;
        let step = match stepped {
            Ok(step) => step,
            Err(trifinger::TaskError::Simulation(_)) => {
                ep.stop_at_sim_failure(&x, &goal);
                break;
            }
            Err(e) => return Err(e.into()),
        };
        if let Some((sampled, plan)) = record {
            ep.sampled.get_or_insert_with(Vec::new).push(sampled);
            ep.plans.get_or_insert_with(Vec::new).push(plan);
        }
        ep.actions.push(u);
        ep.rewards.push(step.reward);
        ep.states.push(step.state.to_vec());
        ep.max_tilt = ep.max_tilt.max(step.info.tilt);
        x = step.state;
        if step.done {
            ep.success = step.info.success;
            ep.final_pos_err = step.info.pos_err;
            ep.final_yaw_err = step.info.yaw_err;
            break;
        }
    }
    ep.mpc_failures = actor.failures() - failures_before;
    Ok((ep, times))
}

/// Each action uniform in ±action_bound (trifinger's random policy on the loop's stream).
struct RandomActor {
    bound: f64,
}

impl Actor for RandomActor {
    fn act(&mut self, _x: &[f64; trifinger::NX], _goal: &Goal, rng: &mut ChaCha8Rng) -> Act {
        Act {
            u: trifinger::policy::random_action(self.bound, rng).to_vec(),
            record: None,
        }
    }
}

/// [`Behaviour::RandomPush`].
struct PushActor {
    policy: trifinger::policy::PushPolicy,
    target: Option<Goal>,
    /// The task's goal range (the targets are drawn from it).
    range: trifinger::GoalRange,
    bound: f64,
}

impl Actor for PushActor {
    fn reset(&mut self) {
        self.policy.reset();
        self.target = None;
    }
    fn act(&mut self, x: &[f64; trifinger::NX], _goal: &Goal, rng: &mut ChaCha8Rng) -> Act {
        let range = &self.range;
        let target = *self
            .target
            .get_or_insert_with(|| Goal::sample_in(range, rng));
        let push = self.policy.act(x, &target);
        let noise = trifinger::policy::random_action(0.5 * self.bound, rng);
        Act {
            u: push.iter().zip(noise).map(|(p, n)| p + n).collect(),
            record: None,
        }
    }
}

/// The LCS-MPC policy plus N(0, explore_std²) noise per component.
struct MpcActor<'p> {
    policy: &'p mut MpcPolicy,
    explore_std: f64,
}

impl Actor for MpcActor<'_> {
    fn reset(&mut self) {
        self.policy.reset();
    }
    fn act(&mut self, x: &[f64; trifinger::NX], goal: &Goal, rng: &mut ChaCha8Rng) -> Act {
        let mut u = self.policy.act(x, goal);
        if self.explore_std > 0.0 {
            let n = Normal::new(0.0, self.explore_std).expect("finite std");
            for ui in &mut u {
                *ui += n.sample(rng);
            }
        }
        Act { u, record: None }
    }
    fn failures(&self) -> usize {
        self.policy.failures()
    }
}

/// The LCS-MPC stochastic policy (eq. 6).
struct GaussianActor<'p> {
    policy: &'p mut MpcPolicy,
    log_std: &'p [f64],
}

impl Actor for GaussianActor<'_> {
    fn reset(&mut self) {
        self.policy.reset();
    }
    fn act(&mut self, x: &[f64; trifinger::NX], goal: &Goal, rng: &mut ChaCha8Rng) -> Act {
        let (mu, plan) = self.policy.act_with_plan(x, goal);
        let u = crate::gaussian::sample(&mu, self.log_std, rng);
        Act {
            u: u.clone(),
            record: Some((u, plan)),
        }
    }
    fn failures(&self) -> usize {
        self.policy.failures()
    }
    fn records(&self) -> bool {
        true
    }
}

/// Runs one episode of `task.episode_len` steps; also what it timed.
pub fn run_episode(
    env: &mut Env,
    behaviour: Behaviour<'_>,
    policy: Option<&mut MpcPolicy>,
    spec: EpisodeSpec,
) -> Result<(Episode, Timing), LearnError> {
    let bound = env.task().action_bound;
    let mut actor: Box<dyn Actor + '_> = match (behaviour, policy) {
        (Behaviour::Random, _) => Box::new(RandomActor { bound }),
        (Behaviour::RandomPush, _) => Box::new(PushActor {
            policy: trifinger::policy::PushPolicy::new(env.task()),
            target: None,
            range: env.task().goal.clone(),
            bound,
        }),
        (Behaviour::Mpc { explore_std, .. }, Some(policy)) => Box::new(MpcActor {
            policy,
            explore_std,
        }),
        (Behaviour::Gaussian { log_std, .. }, Some(policy)) => {
            Box::new(GaussianActor { policy, log_std })
        }
        _ => {
            return Err(LearnError::Config(
                "an MPC behaviour needs its policy".into(),
            ))
        }
    };
    run_episode_with(env, actor.as_mut(), spec)
}

/// The episodes whose simulation stayed stable, and how many did not (training data holds
/// complete episodes only).
pub fn drop_sim_failures(episodes: Vec<Episode>) -> (Vec<Episode>, usize) {
    let n = episodes.len();
    let kept: Vec<Episode> = episodes.into_iter().filter(|e| !e.sim_failed).collect();
    let dropped = n - kept.len();
    (kept, dropped)
}

/// Runs every episode of `specs` in parallel; results in the order of `specs`.
pub fn collect(
    task: &Task,
    behaviour: Behaviour<'_>,
    specs: &[EpisodeSpec],
) -> Result<Vec<Episode>, LearnError> {
    Ok(collect_timed(task, behaviour, specs)?.0)
}

/// [`collect`], also the CPU of the episodes' steps summed ([`StepCpu`]).
pub fn collect_timed(
    task: &Task,
    behaviour: Behaviour<'_>,
    specs: &[EpisodeSpec],
) -> Result<(Vec<Episode>, StepCpu), LearnError> {
    let out: Vec<(Episode, Timing)> = specs
        .par_iter()
        .map_init(
            || -> Result<(Env, Option<MpcPolicy>), LearnError> {
                let env = Env::new(task)?;
                let policy = match behaviour {
                    Behaviour::Random | Behaviour::RandomPush => None,
                    Behaviour::Mpc {
                        lcs,
                        settings,
                        bounds,
                        ..
                    }
                    | Behaviour::Gaussian {
                        lcs,
                        settings,
                        bounds,
                        ..
                    } => Some(
                        MpcPolicy::new(lcs.clone(), &task.cost, settings, bounds)?
                            .for_episodes(task.episode_len),
                    ),
                };
                Ok((env, policy))
            },
            |state, spec| match state {
                Ok((env, policy)) => run_episode(env, behaviour, policy.as_mut(), *spec),
                Err(e) => Err(LearnError::Config(format!(
                    "setting up a rollout worker: {e}"
                ))),
            },
        )
        .collect::<Result<_, _>>()?;
    let mut cpu = StepCpu::default();
    for (_, t) in &out {
        cpu.add(&t.cpu);
    }
    Ok((out.into_iter().map(|(e, _)| e).collect(), cpu))
}
