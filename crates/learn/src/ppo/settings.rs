//! The `[ppo]` section: Algorithm 2's settings, their defaults and their validation.

use serde::{Deserialize, Serialize};

use options::Options;

use crate::config::MAX_COUNT;
use crate::gaussian::SigmaMode;
use crate::LearnError;

/// The `[ppo]` section: Algorithm 2's settings. PPO's own hyper-parameters are not published;
/// these are the common continuous-control defaults, with the changes issue 14 measured on
/// `cube` (docs/results.md, "LCS-RL's main phase"; 3 seeds each, 1000 goals): 25 rollouts per
/// iteration (5: 58.9%, the cells' spread ±20 points), π_old the rollout's own μ with warm
/// re-solves at μ = 1e-7 (cold: approximate KL up to 1e18 after an update from solutions that
/// jump; 2.5× the time), σ0 = 6 mm (4 mm: 68.2%, 8 mm: 69.1%; 6 mm: 79.1% over 5 seeds), lr
/// 3e-4 since the tenth round (with Θ tied to the reflection, 5 seeds each: the sugar box
/// 86.7% against 82.1% at 1e-4; the cube 93.2 against 92.4%). Each option is declared once,
/// here: its doc, default and range (docs/options.md is generated from them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "ppo")]
pub struct PpoSettings {
    /// `lcs-rl`: the warm-up (Algorithm 1) runs up to this much data (minutes).
    #[option(default = 6.0, range = "[0.0, MAX_MINUTES]")]
    pub warmup_minutes: f64,
    /// The run stops after this much data, warm-up included (minutes; at least
    /// `warmup_minutes`).
    #[option(default = 30.0, range = "[0.0, MAX_MINUTES]")]
    pub total_minutes: f64,
    /// N̄: rollouts collected per main-phase iteration.
    #[option(default = 25, range = "[1, MAX_COUNT]")]
    pub rollouts_per_iter: usize,
    /// N̄_p is `epochs` passes over the batch in minibatches of `minibatch` samples.
    #[option(default = 10, range = "[1, MAX_COUNT]")]
    pub epochs: usize,
    /// Samples per minibatch of the policy-improvement steps.
    #[option(default = 50, range = "[1, 10 * MAX_COUNT]")]
    pub minibatch: usize,
    /// Adam's learning rate η̄ for Θ (entries of the LCS are ~1e-2..1).
    #[option(default = 3e-4, range = "(0.0, 1.0]")]
    pub lr: f64,
    /// Per-block learning rates overriding `lr` for the named blocks of Θ (A, B, C, d, D, E,
    /// G, H, c), e.g. `{ d = 1e-4 }`, each in (0, 1]: Adam moves every entry by about its
    /// rate per step, whatever the block's scale (d ~1e-2, the others ~0.2–0.8).
    pub lr_blocks: std::collections::BTreeMap<String, f64>,
    /// Anneal the learning rates of Θ linearly to 0 over the main phase (by data: the rate at
    /// an iteration is lr × the fraction of the main phase's data still to come).
    #[option(default = false)]
    pub lr_anneal: bool,
    /// Adam's ε for Θ (the denominator's floor; CleanRL's PPO uses 1e-5).
    #[option(default = 1e-8, range = "(0.0, 1.0]")]
    pub adam_eps: f64,
    /// Adam's learning rate for log σ (`sigma_mode = "learned"`).
    #[option(default = 3e-3, range = "(0.0, 1.0]")]
    pub log_std_lr: f64,
    /// γ of eq. 5, the discount.
    #[option(default = 0.99, range = "[0.0, 1.0]")]
    pub gamma: f64,
    /// ζ of eq. 5 (GAE's λ).
    #[option(default = 0.95, range = "[0.0, 1.0]")]
    pub gae_lambda: f64,
    /// ε of eq. 4, the clip range.
    #[option(default = 0.2, range = "(0.0, 10.0]")]
    pub clip: f64,
    /// The gradient of L_c is rescaled to at most this norm.
    #[option(default = 0.5, range = "(0.0, 1e6]")]
    pub max_grad_norm: f64,
    /// β of eq. 7 (the paper's main phase: 1, PPO only).
    #[option(default = 1.0, range = "[0.0, 1.0]")]
    pub beta: f64,
    /// Normalise advantages over the batch (zero mean, unit std).
    #[option(default = true)]
    pub norm_adv: bool,
    /// Stop the epochs of an iteration once a minibatch's approximate KL exceeds this (0: off).
    #[option(default = 0.0, range = "[0.0, 1e6]")]
    pub target_kl: f64,
    /// σ's schedule (`"schedule"`: σ0 decayed to its floor) or a learned log σ (`"learned"`).
    #[option(default = SigmaMode::Schedule)]
    pub sigma_mode: SigmaMode,
    /// σ0, the exploration's standard deviation at the main phase's start (m of fingertip
    /// motion per step; the robot's bound is 0.015 m).
    #[option(default = 0.006, range = "(0.0, 1.0]")]
    pub sigma0: f64,
    /// σ's decay per main-phase iteration.
    #[option(default = 0.99, range = "(0.0, 1.0]")]
    pub sigma_decay: f64,
    /// σ's floor (m).
    #[option(default = 0.001, range = "(0.0, 1.0]")]
    pub sigma_floor: f64,
    /// The value network's Adam learning rate.
    #[option(default = 1e-3, range = "(0.0, 1.0]")]
    pub value_lr: f64,
    /// The value network's epochs per iteration.
    #[option(default = 20, range = "[0, MAX_COUNT]")]
    pub value_epochs: usize,
    /// The value network's minibatch.
    #[option(default = 50, range = "[1, 10 * MAX_COUNT]")]
    pub value_minibatch: usize,
    /// `lcs-rl`: before the first main-phase iteration, fit V_φ for this many epochs to the
    /// discounted returns-to-go of the warm-up's buffered rollouts (0: V_φ starts untrained).
    #[option(default = 0, range = "[0, MAX_COUNT]")]
    pub value_pretrain_epochs: usize,
    /// `lcs-rl`: at the hand-over to the main phase, fit the violation loss to the warm-up's
    /// buffer this many more times, each from another initial Θ and for as many epochs as the
    /// warm-up's fits summed, and start the main phase from whichever of these models and the
    /// warm-up's own succeeds most often on the fixed goals (`[eval]`) within the main phase's
    /// bounds (the warm-up's on a tie). No new data: evaluation episodes are not training
    /// data. 0: the warm-up's model.
    #[option(default = 0, range = "[0, 64]")]
    pub handover_fits: usize,
    /// `lcs-rl`: the hand-over's candidates also include the warm-up's model at each of its
    /// scheduled evaluations (`eval.every`), each evaluated again on the fixed goals within
    /// the main phase's bounds; the main phase starts from the best of them and the warm-up's
    /// last (the last on a tie). No new data (the violation loss alone can decline over the
    /// warm-up's last minutes, Fig. 3); `false`: the warm-up's last model.
    #[option(default = false)]
    pub handover_best: bool,
    /// Main phase: keep the warm-up's final trust-region bounds for the MPC (`lcs-rl`);
    /// `false` uses the robot's bounds. The PPO-only baseline always uses the robot's. (On
    /// `cube`, seed 1, the trust region pinned many MPC actions to its narrow bounds, where
    /// dμ/dΘ = 0, and success drifted 62% → 55% by 9 min; with the robot's bounds it rose 62%
    /// → 74%. On `cube-jp`, whose ‖u‖² weight of 0.001 lets the MPC plan the largest moves
    /// allowed, the robot's bounds drop it from 80% to 22%: set `true` there.)
    #[option(default = false)]
    pub keep_warmup_bounds: bool,
    /// `lcs-rl`: widen the MPC's bounds from the warm-up's last trust region to the robot's
    /// linearly over this many main-phase iterations (0: the robot's at once). Iteration k
    /// (from 0) plans with the fraction min(1, (k + 1)/n) of the way.
    #[option(default = 0, range = "[0, MAX_COUNT]")]
    pub bounds_widen_iters: usize,
    /// `lcs-rl`: the MPC's input bounds become parameters of the policy that PPO trains beside
    /// Θ, from the main phase's starting bounds (the robot's, or the trust region with
    /// `keep_warmup_bounds`), within the robot's ±action_bound. A first action held on a
    /// bound has zero sensitivity to Θ but sensitivity one (plus the plan's coupling) to the
    /// bound itself (`mpc::vjp_theta_bounds`), so PPO can move a trust region that pins most
    /// actions.
    #[option(default = false)]
    pub learn_bounds: bool,
    /// `learn_bounds`: Adam's rate for the bounds (m per update).
    #[option(default = 1e-5, range = "(0.0, 1e-2]")]
    pub bounds_lr: f64,
    /// `lcs-rl`: weights of the MPC's cost (eq. 13; keys of a task's `[cost]`, e.g.
    /// `["obj_yaw", "final_obj_yaw"]`) that PPO trains beside Θ, in log space, from the
    /// planner's weights at the main phase's start (the task's, or `[mpc.plan_cost]`'s). The
    /// reward keeps the task's weights: PPO tunes what the planner optimises for the return it
    /// is judged by (`mpc::VjpParts::q`). Empty: none.
    pub learn_cost: Vec<crate::cost::Weight>,
    /// `learn_cost`: Adam's rate for the log-weights (per update).
    #[option(default = 0.02, range = "(0.0, 1.0]")]
    pub cost_lr: f64,
    /// How μ_Θ(x_t) is re-solved for PPO's ratio and gradient (see [`Resolve`]).
    #[option(default = Resolve::Rollout)]
    pub resolve: Resolve,
    /// The barrier parameter at which the native solver re-enters a `resolve = "rollout"`
    /// warm start (0: the MPC's own `mpc.native.mu_init_warm`).
    #[option(default = 1e-7, range = "[0.0, 1e3]")]
    pub resolve_mu_warm: f64,
    /// The native solver's convergence test for those re-solves, whose solutions PPO
    /// differentiates: the tighter of this and `mpc.native.tol` (which the rollouts and the
    /// evaluations plan with).
    #[option(default = 1e-9, range = "[1e-14, 1e-6]")]
    pub resolve_tol: f64,
    /// M: the samples of the last M main-phase iterations join each update beside the new
    /// ones (GePPO's sample reuse, Queeney et al. 2021): their advantages by GAE with the
    /// current V_φ, their ratio against the policy that acted, their clip range centred at
    /// π_θk/π_old. 0: PPO's own, the samples of this iteration only. Each kept iteration is
    /// re-solved at every update.
    #[option(default = 0, range = "[0, MAX_REUSE_ITERS]")]
    pub reuse_iters: usize,
    /// K: the iteration's rollouts come in groups of K that share initial state and goal and
    /// differ in their exploration noise (1: every rollout its own goal); an integer in [1,
    /// `rollouts_per_iter`] that divides it.
    #[option(default = 1)]
    pub group_size: usize,
    /// How A_t is estimated (see [`Advantage`]).
    #[option(default = Advantage::Gae)]
    pub advantage: Advantage,
    /// μ_s > 0: take PPO's gradient through the barrier problem at μ_s (the bounds as a
    /// log-barrier, solved from each sample's MPC solution) instead of the exact MPC, whose
    /// first-action components at an active bound have zero sensitivity. 0: off.
    #[option(default = 0.0, range = "[0.0, 1.0]")]
    pub grad_barrier: f64,
    /// How Θ is updated from L_PPO's gradient (see [`Optimizer`]).
    #[option(default = Optimizer::Adam)]
    pub optimizer: Optimizer,
    /// `optimizer = "natural"`: δ, the KL(π_θk ‖ π_θ) of one step (mean over the batch).
    #[option(default = 0.02, range = "(0.0, 10.0]")]
    pub natural_kl: f64,
    /// `optimizer = "natural"`: the Fisher matrix's damping, relative to the mean of its
    /// diagonal.
    #[option(default = 1e-3, range = "(0.0, 1e3]")]
    pub natural_damping: f64,
    /// Each of the iteration's samples also joins the update reflected (x, goal, u → their
    /// mirror images, `trifinger::symmetry`; the same advantage), its π_old the Gaussian
    /// around μ_Θk at the reflected state (a cold solve): what the policy learns in one
    /// direction it is taught in the mirrored one. Only for mirror-symmetric tasks. Adds the
    /// diagnostics `mirrored_samples` and `mirror_gap` (the RMS of (μ_Θk(Mx) − M μ(x)) / σ).
    #[option(default = false)]
    pub mirror_samples: bool,
}

/// A run of more than a week of simulated data is a typo (minutes).
pub const MAX_MINUTES: f64 = 1e4;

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

impl PpoSettings {
    /// Checks every value's range (declared on its field) and the settings' combinations,
    /// naming the key.
    pub fn validate(&self) -> Result<(), LearnError> {
        self.check_ranges()?;
        self.validate_combinations()
    }

    /// `lr_blocks`: known blocks of Θ, each rate in (0, 1].
    fn validate_lr_blocks(&self) -> Result<(), LearnError> {
        use crate::config::{check_real, Range};
        for (name, &v) in &self.lr_blocks {
            if !lcs::BLOCKS.contains(&name.as_str()) {
                return Err(LearnError::Config(format!(
                    "ppo.lr_blocks: unknown block {name:?}; the blocks of Θ are {}",
                    lcs::BLOCKS.join(", ")
                )));
            }
            check_real(
                &format!("ppo.lr_blocks.{name}"),
                v,
                Range::open_closed(0.0, 1.0),
            )?;
        }
        Ok(())
    }

    /// Settings that contradict each other.
    fn validate_combinations(&self) -> Result<(), LearnError> {
        use crate::config::{check_int, check_real, Range};
        let bad = |key: &str, why: &str| Err(LearnError::Config(format!("ppo.{key}: {why}")));
        check_real(
            "ppo.total_minutes",
            self.total_minutes,
            Range::closed(self.warmup_minutes, MAX_MINUTES),
        )?;
        self.validate_lr_blocks()?;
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
            if self.learn_cost[..i].contains(key) {
                return bad("learn_cost", &format!("{:?} is listed twice", key.key()));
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
