//! Rollouts on the task: the uniform random policy, and the LCS-MPC policy with Gaussian
//! exploration noise. A batch of rollouts runs in parallel (rayon), each with its own
//! seeded generator and environment, so results do not depend on the thread count.

use rand::{Rng, SeedableRng};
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

/// Runs one episode of `task.episode_len` steps.
pub fn run_episode(
    env: &mut Env,
    behaviour: Behaviour<'_>,
    policy: Option<&mut MpcPolicy>,
    spec: EpisodeSpec,
) -> Result<Episode, LearnError> {
    let task = env.task().clone();
    // The policy's own stream, apart from the environment's use of the same seed.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
        spec.noise_seed.unwrap_or(spec.seed ^ 0xA5A5_5A5A_F00D_BEEF),
    );
    let mut x = env.reset(spec.seed, spec.goal);
    let goal = env.goal();
    let mut policy = policy;
    if let Some(p) = policy.as_deref_mut() {
        p.reset();
    }
    let failures_before = policy.as_deref().map(|p| p.failures).unwrap_or(0);
    let mut ep = Episode {
        goal: [goal.pos[0], goal.pos[1], goal.yaw],
        states: vec![x.to_vec()],
        actions: Vec::with_capacity(task.episode_len),
        rewards: Vec::with_capacity(task.episode_len),
        success: false,
        final_pos_err: f64::NAN,
        final_yaw_err: f64::NAN,
        mpc_failures: 0,
        sampled: matches!(behaviour, Behaviour::Gaussian { .. }).then(Vec::new),
        plans: matches!(behaviour, Behaviour::Gaussian { .. }).then(Vec::new),
        sim_failed: false,
    };
    let b = task.action_bound;
    for _ in 0..task.episode_len {
        let mut u: Vec<f64> = match behaviour {
            Behaviour::Random => (0..trifinger::NU)
                .map(|_| rng.random_range(-b..=b))
                .collect(),
            Behaviour::Mpc { explore_std, .. } => {
                let p = policy
                    .as_deref_mut()
                    .expect("an MPC behaviour has a policy");
                let mut u = p.act(&x, &goal);
                if explore_std > 0.0 {
                    let n = Normal::new(0.0, explore_std).expect("finite std");
                    for ui in &mut u {
                        *ui += n.sample(&mut rng);
                    }
                }
                u
            }
            Behaviour::Gaussian { log_std, .. } => {
                let p = policy
                    .as_deref_mut()
                    .expect("a Gaussian behaviour has a policy");
                let (mu, plan) = p.act_with_plan(&x, &goal);
                let u = crate::gaussian::sample(&mu, log_std, &mut rng);
                if let Some(s) = ep.sampled.as_mut() {
                    s.push(u.clone());
                }
                if let Some(s) = ep.plans.as_mut() {
                    s.push(plan);
                }
                u
            }
        };
        for ui in &mut u {
            *ui = ui.clamp(-b, b);
        }
        let step = match env.step(&u) {
            Ok(step) => step,
            Err(trifinger::TaskError::Simulation(_)) => {
                if let Some(s) = ep.sampled.as_mut() {
                    s.pop();
                }
                if let Some(s) = ep.plans.as_mut() {
                    s.pop();
                }
                ep.stop_at_sim_failure(&x, &goal);
                break;
            }
            Err(e) => return Err(e.into()),
        };
        ep.actions.push(u);
        ep.rewards.push(step.reward);
        ep.states.push(step.state.to_vec());
        x = step.state;
        if step.done {
            ep.success = step.info.success;
            ep.final_pos_err = step.info.pos_err;
            ep.final_yaw_err = step.info.yaw_err;
            break;
        }
    }
    ep.mpc_failures = policy.as_deref().map(|p| p.failures).unwrap_or(0) - failures_before;
    Ok(ep)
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
    specs
        .par_iter()
        .map_init(
            || -> Result<(Env, Option<MpcPolicy>), LearnError> {
                let env = Env::new(task)?;
                let policy = match behaviour {
                    Behaviour::Random => None,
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
                    } => Some(MpcPolicy::new(lcs.clone(), &task.cost, settings, bounds)?),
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
        .collect()
}
