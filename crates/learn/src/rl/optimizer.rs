//! One optimiser over the policy's parameter groups (θ = [Θ, log σ], and what PPO may also
//! train: the MPC's input bounds and its cost weights' logarithms), as CleanRL's single
//! `optimizer.step()` over `agent.parameters()`: one Adam state per group, one step for all.

use serde::{Deserialize, Serialize};

use lcs::Adam;

use crate::ppo::PpoSettings;
use crate::LearnError;

/// Adam's state per parameter group. The field names are the checkpoint's keys of before
/// the groups were one optimiser (`theta_adam`, `log_std_adam`, `bounds_adam`, `cost_adam`),
/// so earlier checkpoints resume.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PolicyOptimizer {
    /// Θ, the LCS's parameters (a rate per entry: `ppo.lr`, `lr_blocks`, `lr_anneal`).
    #[serde(rename = "theta_adam")]
    pub theta: Adam,
    /// log σ (`sigma_mode = "learned"`; rate `ppo.log_std_lr`).
    #[serde(rename = "log_std_adam")]
    pub log_std: Adam,
    /// `ppo.learn_bounds`: [u_lo; u_hi] (rate `ppo.bounds_lr`), from the first update.
    #[serde(
        rename = "bounds_adam",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub bounds: Option<Adam>,
    /// `ppo.learn_cost`: the learned weights' logarithms (rate `ppo.cost_lr`), from the
    /// first update.
    #[serde(rename = "cost_adam", default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<Adam>,
}

/// The parameters of one step, by group; a group that is `None` is not trained.
pub struct Params<'a> {
    pub theta: &'a mut [f64],
    pub log_std: Option<&'a mut [f64]>,
    pub bounds: Option<&'a mut [f64]>,
    pub log_cost: Option<&'a mut [f64]>,
}

/// The gradient of the loss for each group of [`Params`] that is trained.
pub struct Grads<'a> {
    pub theta: &'a [f64],
    /// Θ's rate per entry.
    pub theta_lr: &'a [f64],
    pub log_std: &'a [f64],
    pub bounds: &'a [f64],
    pub log_cost: &'a [f64],
}

impl PolicyOptimizer {
    /// Θ's group of `n_theta` entries and log σ's of `nu`, the others made at their first
    /// step.
    pub fn new(n_theta: usize, nu: usize, s: &PpoSettings) -> Self {
        Self {
            theta: Adam::with(n_theta, s.lr, 1.0, 0.9, 0.999, s.adam_eps),
            log_std: Adam::new(nu, s.log_std_lr),
            bounds: None,
            cost: None,
        }
    }

    /// One Adam step of every group `p` trains, each by its own gradient in `g`.
    pub fn step(
        &mut self,
        s: &PpoSettings,
        p: Params<'_>,
        g: &Grads<'_>,
    ) -> Result<(), LearnError> {
        self.theta.step_with(p.theta, g.theta, g.theta_lr)?;
        if let Some(b) = p.bounds {
            self.bounds
                .get_or_insert_with(|| Adam::new(b.len(), s.bounds_lr))
                .step(b, g.bounds)?;
        }
        if let Some(c) = p.log_cost {
            self.cost
                .get_or_insert_with(|| Adam::new(c.len(), s.cost_lr))
                .step(c, g.log_cost)?;
        }
        if let Some(l) = p.log_std {
            self.log_std.step(l, g.log_std)?;
        }
        Ok(())
    }
}
