//! PPO through the LCS-MPC (paper §III-D, §IV; docs/reference.md §4–5): generalised advantages (eq. 5),
//! the clipped surrogate (eq. 4) and its gradient with respect to θ = [Θ, log σ] (eq. 8),
//! where dμ/dΘ is the MPC's vector–Jacobian product (implicit function theorem, `mpc::sens`).
//!
//! Every evaluation of the loss re-solves the MPC of every sample at the current Θ, from the
//! sample's own warm start or cold (never from what a thread solved before, so a sample's μ
//! does not depend on the thread count); samples are processed in parallel and reduced in
//! their order, so results are thread-count free. Samples of earlier iterations can join an
//! update (GePPO's sample reuse, `ppo.reuse_iters`), their clip range centred at π_θk/π_old.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use lcs::{Lcs, LcsParams};
use mpc::{MpcProblem, MpcSolution, MpcSolver};

use crate::gaussian::{self, SigmaMode};
use crate::policy::Bounds;
use crate::LearnError;

/// The `[ppo]` section: Algorithm 2's settings (PPO's own hyper-parameters are not
/// published; the common continuous-control defaults, with the changes issue 14 measured —
/// 25 rollouts per iteration, σ0 6 mm, rollout-consistent warm re-solves: docs/reference.md
/// §5, docs/results.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoSettings {
    /// `lcs-rl`: the warm-up (Algorithm 1) runs up to this much data.
    pub warmup_minutes: f64,
    /// The run stops after this much data (warm-up included).
    pub total_minutes: f64,
    /// N̄: rollouts collected per main-phase iteration.
    pub rollouts_per_iter: usize,
    /// N̄_p is `epochs` passes over the batch in minibatches of `minibatch` samples.
    pub epochs: usize,
    pub minibatch: usize,
    /// Adam's learning rate η̄ for Θ (entries of the LCS are ~1e-2..1).
    pub lr: f64,
    /// Per-block learning rates overriding `lr` for the named blocks of Θ (A, B, C, d, D, E,
    /// G, H, c), e.g. `{ d = 1e-4 }`: Adam moves every entry by about its rate per step,
    /// whatever the block's scale (d ~1e-2, the others ~0.2–0.8).
    pub lr_blocks: std::collections::BTreeMap<String, f64>,
    /// Anneal the learning rates of Θ linearly to 0 over the main phase (by data: the rate at
    /// an iteration is lr × the fraction of the main phase's data still to come).
    pub lr_anneal: bool,
    /// Adam's learning rate for log σ (`sigma_mode = "learned"`).
    pub log_std_lr: f64,
    /// γ and ζ (GAE λ) of eq. 5.
    pub gamma: f64,
    pub gae_lambda: f64,
    /// ε of eq. 4.
    pub clip: f64,
    /// The gradient of L_c is rescaled to at most this norm.
    pub max_grad_norm: f64,
    /// β of eq. 7 (the paper's main phase: 1, PPO only).
    pub beta: f64,
    /// Normalise advantages over the batch (zero mean, unit std).
    pub norm_adv: bool,
    /// Stop the epochs of an iteration once a minibatch's approximate KL exceeds this (0: off).
    pub target_kl: f64,
    pub sigma_mode: SigmaMode,
    /// σ0, decay per main-phase iteration, floor (m).
    pub sigma0: f64,
    pub sigma_decay: f64,
    pub sigma_floor: f64,
    /// The value network's Adam learning rate, epochs and minibatch per iteration.
    pub value_lr: f64,
    pub value_epochs: usize,
    pub value_minibatch: usize,
    /// `lcs-rl`: before the first main-phase iteration, fit V_φ for this many epochs to the
    /// discounted returns-to-go of the warm-up's buffered rollouts (0: V_φ starts untrained).
    pub value_pretrain_epochs: usize,
    /// `lcs-rl`: at the hand-over to the main phase, fit the violation loss to the warm-up's
    /// buffer this many more times, each from another initial Θ and for as many epochs as the
    /// warm-up's fits summed, and start the main phase from whichever of these models and the
    /// warm-up's own succeeds most often on the fixed goals (`[eval]`) within the main phase's
    /// bounds (the warm-up's on a tie). No new data: evaluation episodes are not training
    /// data. 0 (default): the warm-up's model.
    pub handover_fits: usize,
    /// Main phase: keep the warm-up's final trust-region bounds for the MPC (`lcs-rl`);
    /// `false` (default) uses the robot's bounds. The PPO-only baseline always uses the
    /// robot's. (On `cube`, seed 1, the trust region pinned many MPC actions to its narrow
    /// bounds, where dμ/dΘ = 0, and success drifted 62% → 55% by 9 min; with the robot's
    /// bounds it rose 62% → 74%. On `cube-jp`, whose ‖u‖² weight of 0.001 lets the MPC plan
    /// the largest moves allowed, the robot's bounds drop it from 80% to 22%: set `true`
    /// there, docs/results.md.)
    pub keep_warmup_bounds: bool,
    /// `lcs-rl`: widen the MPC's bounds from the warm-up's last trust region to the robot's
    /// linearly over this many main-phase iterations (0: the robot's at once). Iteration k
    /// (from 0) plans with the fraction min(1, (k + 1)/n) of the way.
    pub bounds_widen_iters: usize,
    /// `lcs-rl`: the MPC's input bounds become parameters of the policy that PPO trains beside
    /// Θ, from the main phase's starting bounds (the robot's, or the trust region with
    /// `keep_warmup_bounds`), within the robot's ±action_bound. A first action held on a
    /// bound has zero sensitivity to Θ but sensitivity one (plus the plan's coupling) to the
    /// bound itself (`mpc::vjp_theta_bounds`), so PPO can move a trust region that pins most
    /// actions. Off by default.
    pub learn_bounds: bool,
    /// `learn_bounds`: Adam's rate for the bounds (m per update).
    pub bounds_lr: f64,
    /// `lcs-rl`: weights of the MPC's cost (eq. 13; keys of a task's `[cost]`, e.g.
    /// `["obj_yaw", "final_obj_yaw"]`) that PPO trains beside Θ, in log space, from the
    /// planner's weights at the main phase's start (the task's, or `[mpc.plan_cost]`'s). The
    /// reward keeps the task's weights: PPO tunes what the planner optimises for the return it
    /// is judged by (`mpc::VjpParts::q`). Empty by default.
    pub learn_cost: Vec<String>,
    /// `learn_cost`: Adam's rate for the log-weights (per update).
    pub cost_lr: f64,
    /// How μ_Θ(x_t) is re-solved for PPO's ratio and gradient (see [`Resolve`]).
    pub resolve: Resolve,
    /// The barrier parameter at which the native solver re-enters a `resolve = "rollout"`
    /// warm start (0: the MPC's own `mpc.native_mu_warm`).
    pub resolve_mu_warm: f64,
    /// The native solver's convergence test for those re-solves, whose solutions PPO
    /// differentiates: the tighter of this and `mpc.native_tol` (which the rollouts and the
    /// evaluations plan with).
    pub resolve_tol: f64,
    /// M: the samples of the last M main-phase iterations join each update beside the new
    /// ones (GePPO's sample reuse, Queeney et al. 2021): their advantages by GAE with the
    /// current V_φ, their ratio against the policy that acted, their clip range centred at
    /// π_θk/π_old. 0: PPO's own, the samples of this iteration only.
    pub reuse_iters: usize,
    /// K: the iteration's rollouts come in groups of K that share initial state and goal and
    /// differ in their exploration noise (1: every rollout its own goal).
    pub group_size: usize,
    /// How A_t is estimated (see [`Advantage`]).
    pub advantage: Advantage,
    /// μ_s > 0: take PPO's gradient through the barrier problem at μ_s (the bounds as a
    /// log-barrier, solved from each sample's MPC solution) instead of the exact MPC, whose
    /// first-action components at an active bound have zero sensitivity. 0: off.
    pub grad_barrier: f64,
    /// How Θ is updated from L_PPO's gradient (see [`Optimizer`]).
    pub optimizer: Optimizer,
    /// `optimizer = "natural"`: δ, the KL(π_θk ‖ π_θ) of one step (mean over the batch).
    pub natural_kl: f64,
    /// `optimizer = "natural"`: the Fisher matrix's damping, relative to the mean of its
    /// diagonal.
    pub natural_damping: f64,
    /// Each of the iteration's samples also joins the update reflected (x, goal, u → their
    /// mirror images, `trifinger::symmetry`; the same advantage), its π_old the Gaussian
    /// around μ_Θk at the reflected state (a cold solve): what the policy learns in one
    /// direction it is taught in the mirrored one. Only for mirror-symmetric tasks. Adds the
    /// diagnostics `mirrored_samples` and `mirror_gap` (the RMS of (μ_Θk(Mx) − M μ(x)) / σ).
    pub mirror_samples: bool,
}

/// How the main phase updates Θ.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Optimizer {
    /// PPO's own: `epochs` passes of Adam over minibatches of the clipped surrogate.
    Adam,
    /// One natural-gradient step per iteration (NPG/TRPO): Δ = −F⁻¹g scaled to
    /// ½ΔᵀFΔ = `natural_kl`, F the Fisher matrix of π_Θ at Θ_k, E[Jᵀ Σ⁻¹ J] with J = dμ/dΘ
    /// (the MPC's Jacobian), g the surrogate's gradient; halved until the surrogate improves
    /// and the batch's KL stays within 1.5 δ. Invariant to how Θ's blocks are scaled.
    Natural,
}

/// The advantage estimator of the main phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Advantage {
    /// GAE with the value function V_φ (eq. 5).
    Gae,
    /// Leave-one-out over the rollout's group (`group_size` ≥ 2): A_t = G_t − the mean of the
    /// other members' discounted returns-to-go G_t at the same t (RLOO; the baseline depends
    /// on the goal and the start, not on the member's own actions). V_φ is still fitted, for
    /// `explained_variance`.
    Rloo,
    /// GAE, then centred per group: the mean of the other members' A_t at the same t is
    /// subtracted (V_φ's error common to a goal cancels).
    GaeCentred,
}

/// The largest `ppo.reuse_iters`.
pub const MAX_REUSE_ITERS: usize = 20;

/// How PPO re-solves the MPC of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Resolve {
    /// A cold solve at every evaluation; π_old's mean is the cold solve at Θ_k. The
    /// rollout's own μ (warm-started along its episode) can be another local optimum.
    Cold,
    /// Warm-started from the rollout's own solution at that step; π_old's mean is the
    /// rollout's μ, the one the action was sampled around. The re-solve follows that
    /// solution's branch as Θ changes, so ratio and gradient belong to the policy that acted.
    Rollout,
}

/// The defaults of `--method lcs-rl` (and of `ppo`), chosen on `cube` by issue 14's
/// experiments (docs/results.md, "LCS-RL's main phase"; 3 seeds each, 1000 goals): 25 rollouts
/// per iteration (5: 58.9%, the cells' spread ±20 points), π_old the rollout's own μ with warm
/// re-solves at μ = 1e-7 (cold: approximate KL up to 1e18 after an update from solutions that
/// jump; 2.5× the time), σ0 = 6 mm (4 mm: 68.2%, 8 mm: 69.1%; 6 mm: 79.1% over 5 seeds), lr
/// 3e-4 since the tenth round (with Θ tied to the reflection, 5 seeds each: the sugar box
/// 86.7% against 82.1% at 1e-4, its main phase still climbing at 30 minutes; the cube 93.2
/// against 92.4%; untied, before the seventh round, 3e-4 had given 74.5% on the cube with one
/// seed collapsing and 1e-3 44.7%).
impl Default for PpoSettings {
    fn default() -> Self {
        Self {
            warmup_minutes: 6.0,
            total_minutes: 30.0,
            rollouts_per_iter: 25,
            epochs: 10,
            minibatch: 50,
            lr: 3e-4,
            lr_blocks: Default::default(),
            lr_anneal: false,
            log_std_lr: 3e-3,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            max_grad_norm: 0.5,
            beta: 1.0,
            norm_adv: true,
            target_kl: 0.0,
            sigma_mode: SigmaMode::Schedule,
            sigma0: 0.006,
            sigma_decay: 0.99,
            sigma_floor: 0.001,
            value_lr: 1e-3,
            value_epochs: 20,
            value_minibatch: 50,
            value_pretrain_epochs: 0,
            handover_fits: 0,
            keep_warmup_bounds: false,
            bounds_widen_iters: 0,
            learn_bounds: false,
            bounds_lr: 1e-5,
            learn_cost: Vec::new(),
            cost_lr: 0.02,
            resolve: Resolve::Rollout,
            resolve_mu_warm: 1e-7,
            resolve_tol: 1e-9,
            reuse_iters: 0,
            group_size: 1,
            advantage: Advantage::Gae,
            grad_barrier: 0.0,
            optimizer: Optimizer::Adam,
            natural_kl: 0.02,
            natural_damping: 1e-3,
            mirror_samples: false,
        }
    }
}

impl PpoSettings {
    /// Checks every value's range, naming the key and the allowed range.
    pub fn validate(&self) -> Result<(), LearnError> {
        self.validate_ranges()?;
        self.validate_combinations()
    }

    /// Each value within its range (docs/validation.md).
    fn validate_ranges(&self) -> Result<(), LearnError> {
        use crate::config::{check_int, check_real, Range, MAX_COUNT};
        let bad = |key: &str, why: &str| Err(LearnError::Config(format!("ppo.{key}: {why}")));
        // A run of more than a week of simulated data is a typo.
        const MAX_MINUTES: f64 = 1e4;
        check_real(
            "ppo.warmup_minutes",
            self.warmup_minutes,
            Range::closed(0.0, MAX_MINUTES),
        )?;
        check_real(
            "ppo.total_minutes",
            self.total_minutes,
            Range::closed(self.warmup_minutes, MAX_MINUTES),
        )?;
        check_int(
            "ppo.rollouts_per_iter",
            self.rollouts_per_iter,
            1,
            MAX_COUNT,
        )?;
        check_int("ppo.epochs", self.epochs, 1, MAX_COUNT)?;
        check_int("ppo.minibatch", self.minibatch, 1, 10 * MAX_COUNT)?;
        check_int("ppo.value_epochs", self.value_epochs, 0, MAX_COUNT)?;
        check_int(
            "ppo.value_pretrain_epochs",
            self.value_pretrain_epochs,
            0,
            MAX_COUNT,
        )?;
        check_int("ppo.handover_fits", self.handover_fits, 0, 64)?;
        check_int(
            "ppo.value_minibatch",
            self.value_minibatch,
            1,
            10 * MAX_COUNT,
        )?;
        check_int(
            "ppo.bounds_widen_iters",
            self.bounds_widen_iters,
            0,
            MAX_COUNT,
        )?;
        for (k, v, hi) in [
            ("ppo.lr", self.lr, 1.0),
            ("ppo.log_std_lr", self.log_std_lr, 1.0),
            ("ppo.value_lr", self.value_lr, 1.0),
            ("ppo.clip", self.clip, 10.0),
            ("ppo.max_grad_norm", self.max_grad_norm, 1e6),
            // σ in metres of fingertip motion per step (the robot's bound is 0.015 m).
            ("ppo.sigma0", self.sigma0, 1.0),
            ("ppo.sigma_decay", self.sigma_decay, 1.0),
            ("ppo.sigma_floor", self.sigma_floor, 1.0),
            ("ppo.bounds_lr", self.bounds_lr, 1e-2),
            ("ppo.cost_lr", self.cost_lr, 1.0),
        ] {
            check_real(k, v, Range::open_closed(0.0, hi))?;
        }
        for (name, &v) in &self.lr_blocks {
            if !lcs::BLOCKS.contains(&name.as_str()) {
                return bad(
                    "lr_blocks",
                    &format!(
                        "unknown block {name:?}; the blocks of Θ are {}",
                        lcs::BLOCKS.join(", ")
                    ),
                );
            }
            check_real(
                &format!("ppo.lr_blocks.{name}"),
                v,
                Range::open_closed(0.0, 1.0),
            )?;
        }
        for (k, v) in [
            ("ppo.gamma", self.gamma),
            ("ppo.gae_lambda", self.gae_lambda),
            ("ppo.beta", self.beta),
        ] {
            check_real(k, v, Range::closed(0.0, 1.0))?;
        }
        // 0: mpc.native_mu_warm.
        check_real(
            "ppo.resolve_mu_warm",
            self.resolve_mu_warm,
            Range::closed(0.0, 1e3),
        )?;
        check_real(
            "ppo.resolve_tol",
            self.resolve_tol,
            Range::closed(1e-14, 1e-6),
        )?;
        check_real(
            "ppo.grad_barrier",
            self.grad_barrier,
            Range::closed(0.0, 1.0),
        )?;
        // 0: off.
        check_real("ppo.target_kl", self.target_kl, Range::closed(0.0, 1e6))?;
        check_real(
            "ppo.natural_kl",
            self.natural_kl,
            Range::open_closed(0.0, 10.0),
        )?;
        check_real(
            "ppo.natural_damping",
            self.natural_damping,
            Range::open_closed(0.0, 1e3),
        )?;
        Ok(())
    }

    /// Settings that contradict each other.
    fn validate_combinations(&self) -> Result<(), LearnError> {
        use crate::config::check_int;
        let bad = |key: &str, why: &str| Err(LearnError::Config(format!("ppo.{key}: {why}")));
        if self.keep_warmup_bounds && self.bounds_widen_iters > 0 {
            return bad(
                "bounds_widen_iters",
                "widens the trust region to the robot's bounds: it contradicts keep_warmup_bounds = true",
            );
        }
        if self.learn_bounds {
            let why = |what: &str| format!("learn_bounds = true needs {what}");
            if self.bounds_widen_iters > 0 {
                return bad(
                    "bounds_widen_iters",
                    &why("bounds_widen_iters = 0 (PPO moves the bounds)"),
                );
            }
            if self.grad_barrier != 0.0 {
                return bad(
                    "grad_barrier",
                    &why("grad_barrier = 0 (the bounds' gradient is the exact MPC's)"),
                );
            }
            if self.optimizer != Optimizer::Adam {
                return bad("optimizer", &why("optimizer = \"adam\""));
            }
        }
        for (i, key) in self.learn_cost.iter().enumerate() {
            if !crate::cost::WEIGHT_KEYS.contains(&key.as_str()) {
                return bad(
                    "learn_cost",
                    &format!(
                        "unknown cost weight {key:?} (known: {})",
                        crate::cost::WEIGHT_KEYS.join(", ")
                    ),
                );
            }
            if self.learn_cost[..i].contains(key) {
                return bad("learn_cost", &format!("{key:?} is listed twice"));
            }
        }
        if !self.learn_cost.is_empty() {
            let why = |what: &str| format!("learn_cost needs {what}");
            if self.grad_barrier != 0.0 {
                return bad(
                    "grad_barrier",
                    &why("grad_barrier = 0 (the weights' gradient is the exact MPC's)"),
                );
            }
            if self.optimizer != Optimizer::Adam {
                return bad("optimizer", &why("optimizer = \"adam\""));
            }
        }
        check_int("ppo.group_size", self.group_size, 1, self.rollouts_per_iter)?;
        if !self.rollouts_per_iter.is_multiple_of(self.group_size) {
            return bad(
                "group_size",
                &format!(
                    "must be at least 1 and divide rollouts_per_iter ({})",
                    self.rollouts_per_iter
                ),
            );
        }
        if self.advantage != Advantage::Gae && self.group_size < 2 {
            return bad(
                "advantage",
                "a group estimator (\"rloo\", \"gae-centred\") needs group_size of at least 2",
            );
        }
        if self.reuse_iters > MAX_REUSE_ITERS {
            return bad(
                "reuse_iters",
                &format!("must be at most {MAX_REUSE_ITERS} (each kept iteration is re-solved at every update)"),
            );
        }
        if self.optimizer == Optimizer::Natural {
            // The natural step is L_PPO's alone, on this iteration's samples, Σ fixed.
            let why = |what: &str| format!("optimizer = \"natural\" needs {what}");
            if self.beta != 1.0 {
                return bad("beta", &why("beta = 1"));
            }
            if self.reuse_iters != 0 {
                return bad("reuse_iters", &why("reuse_iters = 0"));
            }
            if self.sigma_mode != SigmaMode::Schedule {
                return bad("sigma_mode", &why("sigma_mode = \"schedule\""));
            }
            if self.grad_barrier != 0.0 {
                return bad("grad_barrier", &why("grad_barrier = 0"));
            }
        }
        Ok(())
    }
}

/// Generalised advantages of one finished episode (eq. 5): δ_t = r_t + γV(x_{t+1}) − V(x_t),
/// A_t = Σ_l (γζ)^l δ_{t+l}. `values` holds V(x_0..x_T) with V(x_T) = 0 for a terminal end.
pub fn gae(rewards: &[f64], values: &[f64], gamma: f64, lambda: f64) -> Vec<f64> {
    assert_eq!(values.len(), rewards.len() + 1, "GAE: need V(x_0..x_T)");
    let mut adv = vec![0.0; rewards.len()];
    let mut acc = 0.0;
    for t in (0..rewards.len()).rev() {
        let delta = rewards[t] + gamma * values[t + 1] - values[t];
        acc = delta + gamma * lambda * acc;
        adv[t] = acc;
    }
    adv
}

/// Leave-one-out baselines over a group's members: for each member j and step t, the mean
/// of the other members' `values[i][t]` (members shorter than t + 1 do not count). `None`
/// where no other member reaches t.
pub fn leave_one_out(values: &[&[f64]]) -> Vec<Vec<Option<f64>>> {
    values
        .iter()
        .enumerate()
        .map(|(j, vj)| {
            (0..vj.len())
                .map(|t| {
                    let others: Vec<f64> = values
                        .iter()
                        .enumerate()
                        .filter(|&(i, vi)| i != j && vi.len() > t)
                        .map(|(_, vi)| vi[t])
                        .collect();
                    (!others.is_empty()).then(|| others.iter().sum::<f64>() / others.len() as f64)
                })
                .collect()
        })
        .collect()
}

/// Discounted returns-to-go G_t = Σ_l γ^l r_{t+l} of one episode.
pub fn returns_to_go(rewards: &[f64], gamma: f64) -> Vec<f64> {
    let mut g = vec![0.0; rewards.len()];
    let mut acc = 0.0;
    for t in (0..rewards.len()).rev() {
        acc = rewards[t] + gamma * acc;
        g[t] = acc;
    }
    g
}

/// Zero mean, unit (population) std; unchanged when fewer than two values.
pub fn normalise(v: &mut [f64]) {
    if v.len() < 2 {
        return;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let std = (v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n).sqrt();
    for a in v.iter_mut() {
        *a = (*a - mean) / (std + 1e-8);
    }
}

/// One PPO sample: state, goal [x, y, yaw], the sampled (unclipped) action, log π_old (the
/// policy that acted), A_t; the rollout's μ and, for `resolve = "rollout"`, its solution (the
/// re-solves' warm start).
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub x: Vec<f64>,
    pub goal: [f64; 3],
    pub u: Vec<f64>,
    pub logp_old: f64,
    /// A sample reused from an earlier iteration (`ppo.reuse_iters`): log π_θk(u|x) at this
    /// iteration's start, the centre c = π_θk/π_old of its clip range (GePPO); `None` for a
    /// sample of this iteration (c = 1, eq. 4).
    pub logp_k: Option<f64>,
    pub adv: f64,
    pub mu_rollout: Vec<f64>,
    pub warm: Option<MpcSolution>,
    /// The horizon the action was planned with (H, or fewer with `mpc.shrink_horizon`): the
    /// re-solves plan as many steps ahead.
    pub horizon: usize,
}

/// How μ_Θ(x) is computed: the MPC's cost weights, horizon, ε, input bounds and solver.
pub struct MpcContext<'a> {
    pub weights: trifinger::CostWeights,
    pub horizon: usize,
    pub eps: f64,
    pub bounds: &'a Bounds,
    pub make_solver: &'a (dyn Fn() -> Box<dyn MpcSolver> + Sync),
    /// μ_s > 0: PPO's gradient dμ/dΘ is that of the barrier problem at μ_s, solved from each
    /// sample's MPC solution (`ppo.grad_barrier`); 0: the exact MPC's, pinned at active bounds.
    pub grad_barrier: f64,
    /// Also differentiate L_PPO with respect to the input bounds (`ppo.learn_bounds`;
    /// [`PpoLoss::d_lo`], [`PpoLoss::d_hi`]); needs `grad_barrier = 0`.
    pub grad_bounds: bool,
    /// Also differentiate L_PPO with respect to these weights of the MPC's cost
    /// (`ppo.learn_cost`; [`PpoLoss::d_cost`]); needs `grad_barrier = 0`.
    pub grad_cost: &'a [String],
}

impl MpcContext<'_> {
    /// The LCS-MPC problem (eq. 3) at state x for goal [x, y, yaw], planned `horizon` steps
    /// ahead.
    pub fn problem(
        &self,
        lcs: &Lcs,
        x: &[f64],
        goal: &[f64; 3],
        horizon: usize,
    ) -> Result<MpcProblem, LearnError> {
        Ok(MpcProblem::new(
            lcs.clone(),
            crate::cost::goal_cost(&self.weights, goal),
            horizon,
            DVector::from_column_slice(x),
            DVector::from_column_slice(&self.bounds.lo),
            DVector::from_column_slice(&self.bounds.hi),
            self.eps,
        )?)
    }

    /// μ_Θ(x) planned `horizon` steps ahead by a solve from `warm` (cold when `None`), with
    /// the problem and solution for the VJP.
    pub fn solve(
        &self,
        solver: &mut dyn MpcSolver,
        lcs: &Lcs,
        x: &[f64],
        goal: &[f64; 3],
        horizon: usize,
        warm: Option<&MpcSolution>,
    ) -> Result<(MpcProblem, MpcSolution), LearnError> {
        let p = self.problem(lcs, x, goal, horizon)?;
        let sol = solver.solve(&p, warm)?;
        Ok((p, sol))
    }

    /// μ_Θ(x_i) for every sample (None where the solve failed), in parallel, in order.
    pub fn means(&self, lcs: &Lcs, samples: &[(Vec<f64>, [f64; 3])]) -> Vec<Option<Vec<f64>>> {
        samples
            .par_iter()
            .map_init(
                || (self.make_solver)(),
                |solver, (x, g)| {
                    self.solve(solver.as_mut(), lcs, x, g, self.horizon, None)
                        .ok()
                        .map(|(_, s)| s.u[0].as_slice().to_vec())
                },
            )
            .collect()
    }
}

/// The PPO loss (eq. 4) of a batch at θ = [Θ, log σ] and its gradient (eq. 8).
#[derive(Clone, Debug, PartialEq)]
pub struct PpoLoss {
    /// −(1/n) Σ min(h A, clip(h, c ± ε) A), c = 1 but for reused samples.
    pub loss: f64,
    /// dL/dΘ (layout of [`LcsParams::theta`]); empty when not requested.
    pub d_theta: Vec<f64>,
    /// dL/d log σ.
    pub d_log_std: Vec<f64>,
    /// dL/du_lo and dL/du_hi, the MPC's input bounds (with the gradient and
    /// [`MpcContext::grad_bounds`]; empty otherwise).
    pub d_lo: Vec<f64>,
    pub d_hi: Vec<f64>,
    /// dL/dw for the weights [`MpcContext::grad_cost`] names, in its order (with the gradient;
    /// empty otherwise).
    pub d_cost: Vec<f64>,
    /// Fraction of samples with |h − c| > ε.
    pub clip_fraction: f64,
    /// Mean of (r − 1) − log r, r = h / c (an estimate of KL(π_θk ‖ π)).
    pub approx_kl: f64,
    /// Samples whose MPC solve or sensitivity failed (they contribute nothing).
    pub failures: usize,
    /// Of the solved samples' first-action components, the fraction at an input bound
    /// (pinned: dμ/dΘ = 0 there).
    pub pinned_fraction: f64,
    /// Mean over solved samples of the RMS of (μ_Θ(x) − μ_rollout) / σ per component: how far
    /// the re-solved mean is from the one the action was sampled around.
    pub mu_gap: f64,
    /// Mean over solved samples of KL(N(μ_rollout, Σ) ‖ N(μ_Θ(x), Σ)) = ½ Σ_i ((μ_Θ(x) −
    /// μ_rollout)_i / σ_i)²: the exact KL from the policy that acted (Σ unchanged).
    pub kl_gauss: f64,
    /// Per sample, in order: log π_θ(u|x) and the solution it was computed from (`None`
    /// where the solve failed); only when requested.
    pub per_sample: Vec<Option<(f64, MpcSolution)>>,
}

struct PerSample {
    logp: f64,
    sol: Option<MpcSolution>,
    loss: f64,
    d_theta: Option<Vec<f64>>,
    d_bounds: Option<(Vec<f64>, Vec<f64>)>,
    d_cost: Option<Vec<f64>>,
    d_log_std: Vec<f64>,
    clipped: bool,
    kl: f64,
    pinned: f64,
    gap: f64,
    kl_gauss: f64,
}

/// An input component within this distance (m) of its bound counts as pinned.
const PINNED_TOL: f64 = 1e-5;

/// L_PPO and (if `with_grad`) its gradient, re-solving the MPC of every sample at `params`.
pub fn ppo_loss(
    ctx: &MpcContext<'_>,
    params: &LcsParams,
    log_std: &[f64],
    samples: &[&Sample],
    clip: f64,
    with_grad: bool,
) -> Result<PpoLoss, LearnError> {
    ppo_loss_with(ctx, params, log_std, samples, clip, with_grad, false)
}

/// [`ppo_loss`], and with `keep_samples` each sample's log π_θ(u|x) and solution
/// ([`PpoLoss::per_sample`]).
pub fn ppo_loss_with(
    ctx: &MpcContext<'_>,
    params: &LcsParams,
    log_std: &[f64],
    samples: &[&Sample],
    clip: f64,
    with_grad: bool,
    keep_samples: bool,
) -> Result<PpoLoss, LearnError> {
    let lcs = params.to_lcs();
    let nu = log_std.len();
    let per: Vec<Option<PerSample>> = samples
        .par_iter()
        .map_init(
            || (ctx.make_solver)(),
            |solver, s| {
                per_sample(
                    ctx,
                    solver.as_mut(),
                    &lcs,
                    params,
                    log_std,
                    s,
                    clip,
                    with_grad,
                    keep_samples,
                )
            },
        )
        .collect();
    let sizes = GradSizes {
        theta: if with_grad { params.n_params() } else { 0 },
        bounds: if with_grad && ctx.grad_bounds { nu } else { 0 },
        cost: if with_grad { ctx.grad_cost.len() } else { 0 },
    };
    Ok(reduce(per, samples.len(), nu, sizes, keep_samples))
}

/// One sample's part of L_PPO (eq. 4) and its gradient (eq. 8); `None` where its MPC solve
/// or sensitivity failed.
#[allow(clippy::too_many_arguments)]
fn per_sample(
    ctx: &MpcContext<'_>,
    solver: &mut dyn MpcSolver,
    lcs: &Lcs,
    params: &LcsParams,
    log_std: &[f64],
    s: &Sample,
    clip: f64,
    with_grad: bool,
    keep_samples: bool,
) -> Option<PerSample> {
    let nu = log_std.len();
    let (p, sol) = ctx
        .solve(solver, lcs, &s.x, &s.goal, s.horizon, s.warm.as_ref())
        .ok()?;
    let mu = sol.u[0].as_slice();
    let (lo, hi) = (&ctx.bounds.lo, &ctx.bounds.hi);
    let pinned = (0..nu)
        .filter(|&i| mu[i] <= lo[i] + PINNED_TOL || mu[i] >= hi[i] - PINNED_TOL)
        .count() as f64
        / nu as f64;
    let z2 = if s.mu_rollout.len() == nu {
        (0..nu)
            .map(|i| ((mu[i] - s.mu_rollout[i]) / log_std[i].exp()).powi(2))
            .sum::<f64>()
    } else {
        0.0
    };
    let gap = (z2 / nu as f64).sqrt();
    // h = π_θ(u|x) / π_θold(u|x) (eq. 4, 6)
    // (log h clamped to ±50: a μ that jumps to another contact mode can make
    // log h ~ 100, and an infinite h would turn the clipped gradient into NaN.)
    let logp = gaussian::log_density(&s.u, mu, log_std);
    let log_h = logp - s.logp_old;
    let h = log_h.clamp(-50.0, 50.0).exp();
    // The clip's centre: 1, or π_θk/π_old for a reused sample (GePPO).
    let c = s
        .logp_k
        .map_or(1.0, |lk| (lk - s.logp_old).clamp(-50.0, 50.0).exp());
    let a = s.adv;
    let h_clip = h.clamp(c - clip, c + clip);
    let loss = -(h * a).min(h_clip * a);
    // eq. 8: the gradient flows only where the unclipped term is the active one.
    let active = if a >= 0.0 {
        h <= c + clip
    } else {
        h >= c - clip
    };
    let dl_dlogp = if active { -a * h } else { 0.0 };
    let (dlogp_dmu, dlogp_dls) = gaussian::log_density_grads(&s.u, mu, log_std);
    let d_log_std: Vec<f64> = dlogp_dls.iter().map(|g| dl_dlogp * g).collect();
    let (d_theta, d_bounds, d_cost) = if with_grad && dl_dlogp != 0.0 {
        // dL/dΘ = (dL/dμ)ᵀ dμ/dΘ: one VJP through the MPC's KKT system.
        let w = DVector::from_iterator(nu, dlogp_dmu.iter().map(|g| dl_dlogp * g));
        if ctx.grad_barrier > 0.0 {
            let bar = mpc::NativeSolver::default()
                .solve_barrier(&p, &sol, ctx.grad_barrier)
                .ok()?;
            (
                Some(mpc::vjp_theta_barrier(&p, &bar, params, &w).ok()?),
                None,
                None,
            )
        } else if ctx.grad_bounds || !ctx.grad_cost.is_empty() {
            // The same adjoint gives dL/d(u_lo, u_hi) (pinned actions move with their bound)
            // and dL/d(the cost's matrices), chained to the learned weights.
            let parts = mpc::sens::Sensitivity::new(&p, &sol)
                .ok()?
                .vjp_parts(&w)
                .ok()?;
            let bounds = ctx.grad_bounds.then(|| {
                (
                    parts.u_lo.as_slice().to_vec(),
                    parts.u_hi.as_slice().to_vec(),
                )
            });
            let cost = (!ctx.grad_cost.is_empty())
                .then(|| crate::cost::weight_grads(&parts, ctx.grad_cost));
            (Some(params.pullback(&parts.lcs)), bounds, cost)
        } else {
            (Some(mpc::vjp_theta(&p, &sol, params, &w).ok()?), None, None)
        }
    } else {
        (None, None, None)
    };
    let r = h / c;
    Some(PerSample {
        logp,
        sol: keep_samples.then(|| sol.clone()),
        loss,
        d_theta,
        d_bounds,
        d_cost,
        d_log_std,
        clipped: (h - c).abs() > clip,
        kl: (r - 1.0) - r.ln(),
        pinned,
        gap,
        kl_gauss: 0.5 * z2,
    })
}

/// The lengths of the gradient's parts a loss is asked for (0: not requested).
struct GradSizes {
    theta: usize,
    bounds: usize,
    cost: usize,
}

/// The batch's means of the per-sample parts, summed in order: the same sums whatever the
/// thread count.
fn reduce(
    per: Vec<Option<PerSample>>,
    n_samples: usize,
    nu: usize,
    sizes: GradSizes,
    keep_samples: bool,
) -> PpoLoss {
    let n = n_samples.max(1) as f64;
    let mut out = PpoLoss {
        loss: 0.0,
        d_theta: vec![0.0; sizes.theta],
        d_log_std: vec![0.0; nu],
        d_lo: vec![0.0; sizes.bounds],
        d_hi: vec![0.0; sizes.bounds],
        d_cost: vec![0.0; sizes.cost],
        clip_fraction: 0.0,
        approx_kl: 0.0,
        failures: 0,
        pinned_fraction: 0.0,
        mu_gap: 0.0,
        kl_gauss: 0.0,
        per_sample: Vec::new(),
    };
    let solved = per.iter().filter(|r| r.is_some()).count().max(1) as f64;
    for r in per {
        let Some(mut r) = r else {
            out.failures += 1;
            if keep_samples {
                out.per_sample.push(None);
            }
            continue;
        };
        if let Some(sol) = r.sol.take() {
            out.per_sample.push(Some((r.logp, sol)));
        }
        out.pinned_fraction += r.pinned / solved;
        out.mu_gap += r.gap / solved;
        out.kl_gauss += r.kl_gauss / solved;
        out.loss += r.loss / n;
        if let Some(g) = r.d_theta {
            for (o, gi) in out.d_theta.iter_mut().zip(&g) {
                *o += gi / n;
            }
        }
        if let Some((lo, hi)) = r.d_bounds {
            for (o, gi) in out.d_lo.iter_mut().zip(&lo) {
                *o += gi / n;
            }
            for (o, gi) in out.d_hi.iter_mut().zip(&hi) {
                *o += gi / n;
            }
        }
        if let Some(c) = r.d_cost {
            for (o, gi) in out.d_cost.iter_mut().zip(&c) {
                *o += gi / n;
            }
        }
        for (o, gi) in out.d_log_std.iter_mut().zip(&r.d_log_std) {
            *o += gi / n;
        }
        out.clip_fraction += r.clipped as u8 as f64 / n;
        out.approx_kl += r.kl / n;
    }
    out
}

/// Rescales `g` (all parts together) to norm at most `max_norm`; returns the norm before.
pub fn clip_grad_norm(parts: &mut [&mut [f64]], max_norm: f64) -> f64 {
    let norm = parts
        .iter()
        .flat_map(|p| p.iter())
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt();
    if norm > max_norm {
        let k = max_norm / (norm + 1e-12);
        for p in parts.iter_mut() {
            for v in p.iter_mut() {
                *v *= k;
            }
        }
    }
    norm
}

/// The Fisher matrix of π_Θ and the surrogate's gradient at Θ (for the natural step).
#[derive(Clone, Debug, PartialEq)]
pub struct Fisher {
    /// F = (1/n) Σ_s J_sᵀ Σ⁻¹ J_s, J_s = dμ_Θ(x_s)/dΘ (nθ × nθ), over the solved samples.
    pub f: DMatrix<f64>,
    /// dL_PPO/dΘ (eq. 8), the same as [`ppo_loss`]'s.
    pub g: Vec<f64>,
    /// Samples whose solve or Jacobian failed (they contribute to neither).
    pub failures: usize,
}

/// [`Fisher`] at `params`: every sample's MPC re-solved (from its warm start) and its full
/// Jacobian dμ/dΘ (one factorisation, nu back-substitutions), in parallel, reduced in order.
pub fn fisher(
    ctx: &MpcContext<'_>,
    params: &LcsParams,
    log_std: &[f64],
    samples: &[&Sample],
    clip: f64,
) -> Result<Fisher, LearnError> {
    let lcs = params.to_lcs();
    let nu = log_std.len();
    let n_theta = params.n_params();
    let inv_var: Vec<f64> = log_std.iter().map(|l| (-2.0 * l).exp()).collect();
    let per: Vec<Option<(DMatrix<f64>, Vec<f64>)>> = samples
        .par_iter()
        .map_init(
            || (ctx.make_solver)(),
            |solver, s| {
                let (p, sol) = ctx
                    .solve(
                        solver.as_mut(),
                        &lcs,
                        &s.x,
                        &s.goal,
                        s.horizon,
                        s.warm.as_ref(),
                    )
                    .ok()?;
                let j = mpc::jacobian_theta(&p, &sol, params).ok()?;
                let mu = sol.u[0].as_slice();
                // The gradient as in `ppo_loss`: −A h dlogπ/dμ · J where the clip is inactive.
                let logp = gaussian::log_density(&s.u, mu, log_std);
                let h = (logp - s.logp_old).clamp(-50.0, 50.0).exp();
                let c = s
                    .logp_k
                    .map_or(1.0, |lk| (lk - s.logp_old).clamp(-50.0, 50.0).exp());
                let active = if s.adv >= 0.0 {
                    h <= c + clip
                } else {
                    h >= c - clip
                };
                let (dlogp_dmu, _) = gaussian::log_density_grads(&s.u, mu, log_std);
                let mut g = vec![0.0; n_theta];
                if active {
                    for (i, d) in dlogp_dmu.iter().enumerate() {
                        let w = -s.adv * h * d;
                        for (gk, jk) in g.iter_mut().zip(j.row(i).iter()) {
                            *gk += w * jk;
                        }
                    }
                }
                Some((j, g))
            },
        )
        .collect();
    let n = samples.len().max(1) as f64;
    let solved = per.iter().filter(|r| r.is_some()).count();
    let mut out = Fisher {
        f: DMatrix::zeros(n_theta, n_theta),
        g: vec![0.0; n_theta],
        failures: samples.len() - solved,
    };
    for (j, g) in per.into_iter().flatten() {
        // Jᵀ Σ⁻¹ J, one row of J at a time (F is symmetric: its upper triangle, mirrored).
        for (i, w) in inv_var.iter().enumerate().take(nu) {
            let r = j.row(i);
            out.f.ger(
                *w / solved.max(1) as f64,
                &r.transpose(),
                &r.transpose(),
                1.0,
            );
        }
        for (o, gi) in out.g.iter_mut().zip(&g) {
            *o += gi / n;
        }
    }
    Ok(out)
}

/// The natural step Δ = −(F + λI)⁻¹ g scaled so that ½ΔᵀFΔ = δ (λ = `damping` × the mean
/// of F's diagonal); `None` when g is zero or F + λI is not positive definite.
pub fn natural_step(fisher: &Fisher, kl: f64, damping: f64) -> Option<Vec<f64>> {
    let n = fisher.g.len();
    let lambda = damping * fisher.f.trace() / n.max(1) as f64;
    let mut m = fisher.f.clone();
    for i in 0..n {
        m[(i, i)] += lambda.max(1e-300);
    }
    let g = DVector::from_column_slice(&fisher.g);
    let x = m.cholesky()?.solve(&g);
    let quad = (&fisher.f * &x).dot(&x);
    if !(quad.is_finite() && quad > 0.0) {
        return None;
    }
    let scale = (2.0 * kl / quad).sqrt();
    Some(x.iter().map(|v| -scale * v).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_natural_step_refuses_what_it_does_not_do() {
        let mut s = PpoSettings {
            optimizer: Optimizer::Natural,
            ..Default::default()
        };
        assert!(s.validate().is_ok());
        s.beta = 0.5;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.beta") && e.contains("natural"), "{e}");
        s.beta = 1.0;
        s.reuse_iters = 2;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.reuse_iters"), "{e}");
        s.reuse_iters = 0;
        s.natural_kl = 0.0;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.natural_kl"), "{e}");
    }

    #[test]
    fn lr_blocks_names_unknown_blocks_and_bad_rates() {
        let mut s = PpoSettings::default();
        s.lr_blocks.insert("d".into(), 3e-5);
        assert!(s.validate().is_ok());
        s.lr_blocks.insert("Q".into(), 1e-4);
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.lr_blocks") && e.contains("\"Q\""), "{e}");
        s.lr_blocks.remove("Q");
        s.lr_blocks.insert("A".into(), 0.0);
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.lr_blocks.A"), "{e}");
    }

    #[test]
    fn gae_matches_a_hand_computed_case() {
        // r = [1, 2, 3], V = [0.5, 1.0, 1.5, 0], γ = 0.9, ζ = 0.8 (γζ = 0.72):
        // δ2 = 3 − 1.5 = 1.5; δ1 = 2 + 0.9·1.5 − 1 = 2.35; δ0 = 1 + 0.9·1 − 0.5 = 1.4
        // A2 = 1.5; A1 = 2.35 + 0.72·1.5 = 3.43; A0 = 1.4 + 0.72·3.43 = 3.8696
        let a = gae(&[1.0, 2.0, 3.0], &[0.5, 1.0, 1.5, 0.0], 0.9, 0.8);
        let expect = [3.8696, 3.43, 1.5];
        for (x, e) in a.iter().zip(expect) {
            assert!((x - e).abs() < 1e-12, "{a:?}");
        }
        // ζ = 1, V = 0: the discounted return-to-go.
        let a = gae(&[1.0, 1.0], &[0.0, 0.0, 0.0], 0.5, 1.0);
        assert_eq!(a, vec![1.5, 1.0]);
    }

    #[test]
    fn leave_one_out_and_returns_to_go_of_hand_computed_cases() {
        assert_eq!(returns_to_go(&[1.0, 2.0, 3.0], 0.5), vec![2.75, 3.5, 3.0]);
        let a = [1.0, 2.0];
        let b = [3.0, 4.0];
        let c = [5.0];
        let l = leave_one_out(&[&a, &b, &c]);
        assert_eq!(l[0], vec![Some(4.0), Some(4.0)]);
        assert_eq!(l[1], vec![Some(3.0), Some(2.0)]);
        assert_eq!(l[2], vec![Some(2.0)]);
        assert_eq!(leave_one_out(&[&a]), vec![vec![None, None]]);
    }

    #[test]
    fn normalise_gives_zero_mean_unit_std() {
        let mut v = vec![1.0, 2.0, 3.0, 10.0];
        normalise(&mut v);
        let m = v.iter().sum::<f64>() / 4.0;
        let s = (v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / 4.0).sqrt();
        assert!(m.abs() < 1e-12 && (s - 1.0).abs() < 1e-6);
    }

    #[test]
    fn clip_grad_norm_rescales_only_above_the_limit() {
        let mut a = vec![3.0];
        let mut b = vec![4.0];
        let n = clip_grad_norm(&mut [&mut a, &mut b], 0.5);
        assert_eq!(n, 5.0);
        assert!((a[0] - 0.3).abs() < 1e-12 && (b[0] - 0.4).abs() < 1e-12);
        let mut c = vec![0.1];
        clip_grad_norm(&mut [&mut c], 0.5);
        assert_eq!(c, vec![0.1]);
    }

    #[test]
    fn settings_validate_names_the_key() {
        let s = PpoSettings {
            clip: -1.0,
            ..Default::default()
        };
        assert!(s.validate().unwrap_err().to_string().contains("ppo.clip"));
        assert!(PpoSettings::default().validate().is_ok());
        let learned = |f: fn(&mut PpoSettings)| {
            let mut s = PpoSettings {
                learn_bounds: true,
                ..Default::default()
            };
            f(&mut s);
            s.validate().map_err(|e| e.to_string())
        };
        assert!(learned(|_| {}).is_ok());
        assert!(learned(|s| s.bounds_widen_iters = 5)
            .unwrap_err()
            .contains("ppo.bounds_widen_iters"));
        assert!(learned(|s| s.grad_barrier = 1e-3)
            .unwrap_err()
            .contains("ppo.grad_barrier"));
        assert!(learned(|s| s.bounds_lr = 0.0)
            .unwrap_err()
            .contains("ppo.bounds_lr"));
    }
}
