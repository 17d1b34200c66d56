//! `optimizer = "natural"`: one natural (NPG/TRPO) step instead of Adam's epochs.

use lcs::LcsParams;

use crate::ppo::{self, MpcContext, PpoSettings, Sample};
use crate::LearnError;

/// `optimizer = "natural"`: the step is halved at most this many times (then Θ stays).
pub(super) const NATURAL_BACKTRACKS: usize = 10;

/// What one natural step did: the accepted fraction α of Δ (0: none), the surrogate's
/// gradient at Θ_k, and the failed solves.
pub(super) struct NaturalStep {
    pub(super) alpha: f64,
    pub(super) g: Vec<f64>,
    pub(super) failures: usize,
}

/// `optimizer = "natural"`: one natural step (NPG/TRPO) instead of the epochs — Δ with
/// ½ΔᵀFΔ = δ, halved until L_PPO falls below `loss_k` (its value at Θ_k) and the batch's KL
/// stays within 1.5 δ; `params` and `theta` move to the accepted point.
pub(super) fn natural_update(
    ctx: &MpcContext<'_>,
    params: &mut LcsParams,
    theta: &mut Vec<f64>,
    log_std: &[f64],
    samples: &[&Sample],
    loss_k: f64,
    s: &PpoSettings,
) -> Result<NaturalStep, LearnError> {
    let fisher = ppo::fisher(ctx, params, log_std, samples, s.clip)?;
    let mut out = NaturalStep {
        alpha: 0.0,
        failures: fisher.failures,
        g: fisher.g.clone(),
    };
    let Some(delta) = ppo::natural_step(&fisher, s.natural_kl, s.natural_damping) else {
        return Ok(out);
    };
    let mut trial = params.clone();
    let mut alpha = 1.0;
    for _ in 0..NATURAL_BACKTRACKS {
        let th: Vec<f64> = theta
            .iter()
            .zip(&delta)
            .map(|(t, d)| t + alpha * d)
            .collect();
        trial.set_theta(&th)?;
        let r = ppo::ppo_loss(ctx, &trial, log_std, samples, s.clip, false)?;
        out.failures += r.failures;
        if r.loss < loss_k && r.kl_gauss <= 1.5 * s.natural_kl && r.failures == 0 {
            *theta = th;
            *params = trial;
            out.alpha = alpha;
            break;
        }
        alpha *= 0.5;
    }
    Ok(out)
}
