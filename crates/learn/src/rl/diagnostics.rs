//! What a main-phase iteration records beside its metrics ([`DIAGNOSTICS`]).

use std::collections::BTreeMap;

use crate::ppo;

use super::rollouts::Rollouts;
use super::samples::Batch;
use super::update::Update;

/// The mean, NaN for none.
pub(super) fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// The main-phase keys of [`crate::run::IterMetrics::diagnostics`] ([`DIAGNOSTICS`]); only finite values
/// (JSON has no NaN: an empty batch leaves a key out).
pub(super) fn diagnostics(
    rollouts: &Rollouts,
    batch: &Batch,
    update: &Update,
    after: &ppo::PpoLoss,
) -> BTreeMap<String, f64> {
    let before = &batch.before;
    let mut diagnostics = BTreeMap::new();
    let mut put = |k: &str, v: f64| {
        if v.is_finite() {
            diagnostics.insert(k.to_string(), v);
        }
    };
    put("episode_return", rollouts.mean_return());
    put("ppo_samples", batch.samples.len() as f64);
    put("reused_samples", batch.n_reused as f64);
    if let Some(m) = &batch.mirrored {
        put("mirrored_samples", m.added as f64);
        put("mirror_gap", m.gap);
    }
    put("grad_norm_vio", batch.grad_norm_vio);
    put("surrogate_before", before.loss);
    put("surrogate_after", after.loss);
    put("kl_before", before.approx_kl);
    put("kl_after", after.approx_kl);
    put("clip_fraction_after", after.clip_fraction);
    put("mu_gap_before", before.mu_gap);
    put("mu_gap_after", after.mu_gap);
    put("kl_gauss_after", after.kl_gauss);
    put("natural_alpha", update.natural_alpha);
    put("pinned_fraction", before.pinned_fraction);
    put(
        "ppo_solve_failures",
        (before.failures + after.failures + batch.ppo_failures) as f64,
    );
    put(
        "explained_variance",
        explained_variance(&batch.returns, &batch.values_old),
    );
    for (name, gn) in &update.grad_norms {
        put(&format!("grad_norm_{name}"), *gn);
    }
    if let Some(b) = &update.bounds {
        // `ppo.learn_bounds`: the mean width hi − lo of the bounds PPO moved (m).
        let w: Vec<f64> = b.hi.iter().zip(&b.lo).map(|(h, l)| h - l).collect();
        put("bounds_width", mean(&w));
    }
    if let Some(w) = &update.cost {
        // `ppo.learn_cost`: the weights PPO moved.
        for key in crate::cost::Weight::ALL {
            put(
                &format!("plan_cost_{}", key.key()),
                crate::cost::weight(w, key),
            );
        }
    }
    diagnostics
}

/// The keys of [`crate::run::IterMetrics::diagnostics`] written by a main-phase iteration: the mean
/// episode return of its rollouts; the clipped surrogate (eq. 4), approximate KL and clip
/// fraction on its whole batch before and after its update (`mu_gap_*`: RMS distance of the
/// re-solved μ from the rollout's, in σ); the fraction of first-action components pinned at
/// a bound; failed PPO re-solves; the value function's explained variance before its fit; the
/// mean gradient norm of L_PPO per block of Θ over the minibatches (`grad_norm_A` ...;
/// `grad_norm_c` only when c is learned); `ppo_samples` of which `reused_samples` from
/// earlier iterations (`ppo.reuse_iters`; the before/after keys are over the new ones only);
/// the norm of L_vio's gradient at Θ_k on the iteration's transitions (`grad_norm_vio`).
/// Optional keys beside these: `bounds_width` (`ppo.learn_bounds`: the mean width of the
/// bounds after the update, m) and `plan_cost_<key>` for each weight of eq. 13
/// (`ppo.learn_cost`: the planner's weights after the update); on the first main-phase
/// iteration with `ppo.handover_fits`, `handover_success_k` (each candidate's success on the
/// fixed goals, k = 0 the warm-up's model) and `handover_chosen` (the k chosen).
pub const DIAGNOSTICS: [&str; 23] = [
    "episode_return",
    "ppo_samples",
    "reused_samples",
    "grad_norm_vio",
    "surrogate_before",
    "surrogate_after",
    "kl_before",
    "kl_after",
    "clip_fraction_after",
    "mu_gap_before",
    "mu_gap_after",
    "pinned_fraction",
    "ppo_solve_failures",
    "explained_variance",
    "grad_norm_A",
    "grad_norm_B",
    "grad_norm_C",
    "grad_norm_d",
    "grad_norm_D",
    "grad_norm_E",
    "grad_norm_G",
    "grad_norm_H",
    "grad_norm_c",
];

/// 1 − Var(R − V) / Var(R): the share of the returns' variance the value function explains
/// (NaN when the returns do not vary).
pub fn explained_variance(returns: &[f64], values: &[f64]) -> f64 {
    let n = returns.len() as f64;
    let var = |v: &mut dyn Iterator<Item = f64>| {
        let xs: Vec<f64> = v.collect();
        let m = xs.iter().sum::<f64>() / n;
        xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
    };
    let vr = var(&mut returns.iter().copied());
    if vr.is_nan() || vr <= 0.0 {
        return f64::NAN;
    }
    1.0 - var(&mut returns.iter().zip(values).map(|(r, v)| r - v)) / vr
}

/// The norm of `g` (laid out like Θ) over each block of `blocks` ([`LcsParams::block_lens`]).
pub(super) fn block_norms(g: &[f64], blocks: &[(&str, usize)]) -> Vec<f64> {
    let mut at = 0;
    blocks
        .iter()
        .map(|&(_, len)| {
            let n = g[at..at + len].iter().map(|v| v * v).sum::<f64>().sqrt();
            at += len;
            n
        })
        .collect()
}
