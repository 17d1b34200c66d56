//! The mechanism of LCS-RL's main phase: PPO through the LCS-MPC (paper §III-D, eq. 4–8)
//! raises the return of a policy whose model plans badly.
//!
//! No MuJoCo: the environment is a known "true" LCS, a TriFinger-shaped one
//! (`pusher_params(0.02, 11)`: x = [p_obj (2), α, p_tips (6)], u = Δp_tips, bounds
//! ±0.015 m) stepped exactly by its LCP (`Lcs::predict`). The model is the truth with a
//! structured error: its drift d believes the untouched object slides 3 mm per step towards
//! +x, −y, so its MPC plans pushes that are off. The reward is minus the MPC's own cost (eq. 13,
//! `learn::cost::goal_cost` with the paper's weights): r_t = −C(x_t, u_t) and, at the last step,
//! also −C_f(x_T), so the return is the MPC objective over the episode and MPC and reward agree.
//!
//! The test checks, on a fixed evaluation set of 16 initial states and goals (drawn apart from
//! the training draws) and the deterministic policy u = μ_Θ(x) (first MPC action, cold solves):
//!
//! 1. the problem is real: the model's policy has a clearly lower return than the truth's own
//!    MPC policy;
//! 2. each of 10 PPO iterations (16 episodes × 10 steps of u ~ N(μ_Θ(x), σ²), σ = 3 mm, on the
//!    truth; advantages by `ppo::gae` with γ = ζ = 1 and a leave-one-out baseline: the mean
//!    return-to-go at the same step of the other episodes from the same initial state and goal
//!    (4 groups of 4), then `ppo::normalise`; then 4 epochs of minibatch `ppo_loss` gradients,
//!    `clip_grad_norm` and Adam (lr 1e-4) on Θ) lowers the clipped surrogate on its own batch
//!    (`ppo_loss` re-solved at the new Θ, no gradient);
//! 3. afterwards the policy's return on the evaluation set is higher, by at least half of the
//!    gap to the truth's policy (the evaluation is deterministic and the solver converges to
//!    1e-9, so returns carry no noise at that scale).
//!
//! Every random draw is seeded (ChaCha8), rollouts are seeded per episode and `ppo_loss`
//! reduces in sample order, so the result does not depend on the thread count.
//!
//! Tuning notes (these settings, release build): over truth seeds {11, 3, 7} × test seeds
//! {0, 1, 2} every run closed 72–91% of the gap (here: −0.7572 → −0.7119, truth −0.7013),
//! with the surrogate lower after every iteration. With the advantages negated the return
//! instead fell to −1.130 and the drift error grew (3 → 5 mm), so the improvement is PPO's
//! signal, not a drift of Θ. PPO does not undo the error so much as compensate for it: d[0..2]
//! only moves from ±3 to about ±2.3 mm. Adam's learning rate matters on this problem (its
//! drift d is ~1e-4, its contact offsets c ~4e-2, and Adam moves every entry by ~lr): at 3e-3
//! one iteration moved μ by many σ (approx. KL ≈ 5, the surrogate rose) and the return fell;
//! at 2e-4 (8 iterations) the nine runs closed only 46–79%, and at 3e-4 one of ten runs did
//! not improve (its first iteration raised the surrogate). Misjudging B (B × 0.3) gives a
//! smaller gap that PPO closed less reliably.

use lcs::Adam;
use lcs::{Lcs, LcsParams};
use learn::gaussian;
use learn::policy::Bounds;
use learn::ppo::{self, clip_grad_norm, ppo_loss, MpcContext, Sample};
use mpc::instances::{pusher_initial_state, pusher_params};
use mpc::MpcSolver;
use nalgebra::{DMatrix, DVector};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::time::Instant;

/// Input bound (m per step), the robot's.
const U_MAX: f64 = 0.015;
/// The model's error: d[0] += D_BIAS, d[1] −= D_BIAS (m per step).
const D_BIAS: f64 = 0.003;
const EPISODE_LEN: usize = 10;
/// Goals uniform in ±GOAL_POS m × ±GOAL_YAW rad.
const GOAL_POS: f64 = 0.02;
const GOAL_YAW: f64 = 0.3;
const N_EVAL: usize = 16;
/// PPO: iterations, groups of episodes sharing an initial state and goal, episodes per group.
const ITERS: usize = 10;
const GROUPS: usize = 4;
const PER_GROUP: usize = 4;
const EPOCHS: usize = 4;
const MINIBATCH: usize = 40;
const SIGMA: f64 = 0.003;
const LR: f64 = 1e-4;
const CLIP: f64 = 0.2;
const MAX_GRAD_NORM: f64 = 0.5;
const SEED: u64 = 0;
const TRUTH_SEED: u64 = 11;

fn make_solver() -> Box<dyn MpcSolver> {
    learn::policy::make_solver("native").expect("the native solver exists")
}

/// An initial state and a goal [x, y, yaw].
type Task = (DVector<f64>, [f64; 3]);

fn draw_task(rng: &mut ChaCha8Rng) -> Task {
    let x = pusher_initial_state(rng);
    let goal = [
        rng.random_range(-GOAL_POS..=GOAL_POS),
        rng.random_range(-GOAL_POS..=GOAL_POS),
        rng.random_range(-GOAL_YAW..=GOAL_YAW),
    ];
    (x, goal)
}

fn quad(m: &DMatrix<f64>, e: &DVector<f64>) -> f64 {
    e.dot(&(m * e))
}

struct Episode {
    x: Vec<Vec<f64>>,
    /// The sampled (unclipped) actions.
    u: Vec<Vec<f64>>,
    /// μ_Θ(x_t), the mean the action was sampled around.
    mu: Vec<Vec<f64>>,
    r: Vec<f64>,
}

impl Episode {
    fn ret(&self) -> f64 {
        self.r.iter().sum()
    }
}

/// One episode on the truth with the model's MPC: the mean action, or with `noise` = (log σ,
/// seed) an action sampled around it. The truth applies the clipped action.
fn rollout(
    ctx: &MpcContext<'_>,
    truth: &Lcs,
    model: &Lcs,
    (x0, goal): &Task,
    noise: Option<(&[f64], u64)>,
) -> Episode {
    let cost = learn::cost::goal_cost(&ctx.weights, goal);
    let mut solver = make_solver();
    let mut rng = noise.map(|(_, seed)| ChaCha8Rng::seed_from_u64(seed));
    let mut x = x0.clone();
    let mut ep = Episode {
        x: Vec::new(),
        u: Vec::new(),
        mu: Vec::new(),
        r: Vec::new(),
    };
    for t in 0..EPISODE_LEN {
        let (_, sol) = ctx
            .solve(
                solver.as_mut(),
                model,
                x.as_slice(),
                goal,
                ctx.horizon,
                None,
            )
            .unwrap_or_else(|e| panic!("MPC solve failed at step {t}: {e}"));
        let mu = sol.u[0].as_slice().to_vec();
        let u = match (noise, rng.as_mut()) {
            (Some((log_std, _)), Some(rng)) => gaussian::sample(&mu, log_std, rng),
            _ => mu.clone(),
        };
        let uc = DVector::from_iterator(6, u.iter().map(|v| v.clamp(-U_MAX, U_MAX)));
        // r = −C(x_t, u_t) (eq. 13), and −C_f(x_T) at the end: the MPC's own objective.
        let mut r = -(quad(&cost.q, &(&x - &cost.x_ref)) + quad(&cost.r, &uc));
        let (x_next, _) = truth.predict(&x, &uc).expect("the truth's LCP is solvable");
        if t + 1 == EPISODE_LEN {
            r -= quad(&cost.q_f, &(&x_next - &cost.x_ref));
        }
        ep.x.push(x.as_slice().to_vec());
        ep.u.push(u);
        ep.mu.push(mu);
        ep.r.push(r);
        x = x_next;
    }
    ep
}

/// Mean return of the deterministic policy μ_Θ on `tasks`.
fn mean_return(ctx: &MpcContext<'_>, truth: &Lcs, model: &Lcs, tasks: &[Task]) -> f64 {
    let returns: Vec<f64> = tasks
        .par_iter()
        .map(|task| rollout(ctx, truth, model, task, None).ret())
        .collect();
    returns.iter().sum::<f64>() / returns.len() as f64
}

#[test]
fn ppo_through_the_mpc_raises_the_return_of_a_misspecified_model() {
    let start = Instant::now();
    let truth_params = pusher_params(0.02, TRUTH_SEED);
    let truth = truth_params.to_lcs();
    let mut params: LcsParams = truth_params.clone();
    params.d[0] += D_BIAS;
    params.d[1] -= D_BIAS;

    let bounds = Bounds::symmetric(6, U_MAX);
    let make = make_solver;
    let ctx = MpcContext {
        weights: trifinger::CostWeights::default(),
        horizon: 5,
        eps: 1e-5,
        bounds: &bounds,
        make_solver: &make,
        grad_barrier: 0.0,
        grad_bounds: false,
        grad_cost: &[],
    };

    // 1. The problem is real.
    let mut eval_rng = ChaCha8Rng::seed_from_u64(1000 + SEED);
    let eval: Vec<Task> = (0..N_EVAL).map(|_| draw_task(&mut eval_rng)).collect();
    let r_truth = mean_return(&ctx, &truth, &truth, &eval);
    let r_before = mean_return(&ctx, &truth, &params.to_lcs(), &eval);
    let gap = r_truth - r_before;
    eprintln!("return: truth's MPC {r_truth:.5}, model's MPC {r_before:.5}");
    assert!(
        gap > 0.03,
        "the misspecified model should plan clearly worse than the truth: return {r_before:.5} \
         vs the truth's {r_truth:.5}"
    );

    // 2. PPO iterations.
    let log_std = vec![SIGMA.ln(); 6];
    let mut theta = params.theta();
    let mut adam = Adam::new(theta.len(), LR);
    let mut rng = ChaCha8Rng::seed_from_u64(2000 + SEED);
    for it in 0..ITERS {
        let model = params.to_lcs();
        let tasks: Vec<Task> = (0..GROUPS).map(|_| draw_task(&mut rng)).collect();
        let jobs: Vec<(usize, u64)> = (0..GROUPS * PER_GROUP)
            .map(|i| (i / PER_GROUP, rng.random()))
            .collect();
        let episodes: Vec<Episode> = jobs
            .par_iter()
            .map(|&(g, seed)| rollout(&ctx, &truth, &model, &tasks[g], Some((&log_std, seed))))
            .collect();
        let batch_return = episodes.iter().map(Episode::ret).sum::<f64>() / episodes.len() as f64;
        // Returns-to-go; the baseline of episode i at step t is the mean return-to-go at t of
        // the other episodes of its group (independent of episode i's actions).
        let to_go: Vec<Vec<f64>> = episodes
            .iter()
            .map(|e| {
                let mut acc = 0.0;
                let mut v: Vec<f64> =
                    e.r.iter()
                        .rev()
                        .map(|r| {
                            acc += r;
                            acc
                        })
                        .collect();
                v.reverse();
                v
            })
            .collect();
        let mut samples = Vec::new();
        let mut advs = Vec::new();
        for (i, e) in episodes.iter().enumerate() {
            let g = jobs[i].0;
            let others: Vec<usize> = (0..episodes.len())
                .filter(|&o| o != i && jobs[o].0 == g)
                .collect();
            let mut values: Vec<f64> = (0..EPISODE_LEN)
                .map(|t| others.iter().map(|&o| to_go[o][t]).sum::<f64>() / others.len() as f64)
                .collect();
            values.push(0.0);
            advs.extend(ppo::gae(&e.r, &values, 1.0, 1.0));
            for t in 0..EPISODE_LEN {
                samples.push(Sample {
                    x: e.x[t].clone(),
                    goal: tasks[g].1,
                    u: e.u[t].clone(),
                    logp_old: gaussian::log_density(&e.u[t], &e.mu[t], &log_std),
                    logp_k: None,
                    adv: 0.0,
                    mu_rollout: e.mu[t].clone(),
                    warm: None,
                    horizon: ctx.horizon,
                });
            }
        }
        ppo::normalise(&mut advs);
        for (s, a) in samples.iter_mut().zip(&advs) {
            s.adv = *a;
        }
        let batch: Vec<&Sample> = samples.iter().collect();
        let before = ppo_loss(&ctx, &params, &log_std, &batch, CLIP, false).unwrap();
        assert_eq!(
            before.failures, 0,
            "iteration {it}: MPC re-solves failed at Θ_k"
        );
        let mut order: Vec<usize> = (0..samples.len()).collect();
        for _ in 0..EPOCHS {
            order.shuffle(&mut rng);
            for chunk in order.chunks(MINIBATCH) {
                let mb: Vec<&Sample> = chunk.iter().map(|&i| &samples[i]).collect();
                let mut r = ppo_loss(&ctx, &params, &log_std, &mb, CLIP, true).unwrap();
                clip_grad_norm(&mut [&mut r.d_theta], MAX_GRAD_NORM);
                adam.step(&mut theta, &r.d_theta).unwrap();
                params.set_theta(&theta).unwrap();
            }
        }
        let after = ppo_loss(&ctx, &params, &log_std, &batch, CLIP, false).unwrap();
        eprintln!(
            "iteration {it}: batch return {batch_return:.5}, surrogate {:.5} -> {:.5} \
             (approx. KL {:.4}, clipped {:.2}) [{:.1} s]",
            before.loss,
            after.loss,
            after.approx_kl,
            after.clip_fraction,
            start.elapsed().as_secs_f64()
        );
        assert_eq!(
            after.failures, 0,
            "iteration {it}: MPC re-solves failed at Θ_k+1"
        );
        assert!(
            after.loss < before.loss,
            "iteration {it}: the update did not lower the surrogate on its batch: \
             {:.6} -> {:.6}",
            before.loss,
            after.loss
        );
    }

    // 3. The deterministic policy plans better.
    let r_after = mean_return(&ctx, &truth, &params.to_lcs(), &eval);
    eprintln!(
        "return: truth's MPC {r_truth:.5}, model's MPC before {r_before:.5}, after {r_after:.5} \
         (gap closed {:.0}%); d[0..2] {:.5} {:.5} (truth {:.5} {:.5}) [{:.1} s]",
        100.0 * (r_after - r_before) / gap,
        params.d[0],
        params.d[1],
        truth_params.d[0],
        truth_params.d[1],
        start.elapsed().as_secs_f64()
    );
    assert!(
        r_after - r_before > 0.5 * gap,
        "PPO should raise the return by at least half of the gap to the truth's MPC: before \
         {r_before:.5}, after {r_after:.5}, truth's {r_truth:.5}"
    );
}
