//! Filtered MPPI (Nagabandi et al., CoRL 2019; docs/reference.md §8), in normalised action units
//! a = u / action_bound ∈ [−1, 1]:
//!
//! ```text
//! ε^i_t ~ N(0, σ²)                                   i = 1..N, t = 0..H−1
//! a^i_t = β(μ_t + ε^i_t) + (1 − β) a^i_{t−1},  a^i_{−1} = the previous executed action
//! a^i_t clipped to [−1, 1]
//! R_i  = mean over the ensemble of Σ_t r(x̂_t, u_t) + r_f(x̂_H)   (all N samples in one batch)
//! μ_t  = Σ_i w_i a^i_t / Σ_i w_i,  w_i = exp(κ(R_i − max R))
//! act μ_0; shift μ (μ_t ← μ_{t+1}, the last kept)
//! ```

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Batched dynamics of several models (an ensemble, or one true model).
pub trait BatchDynamics {
    /// Number of models K.
    fn n_models(&self) -> usize;
    fn nx(&self) -> usize;
    fn nu(&self) -> usize;
    /// Next states of model m from its own states `xs[m]` (`n × nx`, row-major) under the
    /// common actions `u` (`n × nu`, physical units).
    fn predict(&self, xs: &[&[f64]], u: &[f64], n: usize) -> Vec<Vec<f64>>;
}

/// What the planner maximises: a per-step reward and a terminal one.
pub trait Objective {
    fn reward(&self, x: &[f64], u: &[f64]) -> f64;
    fn terminal(&self, x: &[f64]) -> f64;
}

/// Planner settings (docs/reference.md §8).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MppiSettings {
    /// Planning horizon H.
    pub horizon: usize,
    /// Candidate action sequences N.
    pub samples: usize,
    /// Noise σ in normalised action units.
    pub sigma: f64,
    /// Filter coefficient β.
    pub beta: f64,
    /// Reward weight κ.
    pub kappa: f64,
}

/// The `[pddm]` section's planner defaults (declared there).
impl Default for MppiSettings {
    fn default() -> Self {
        super::PddmSettings::default().mppi()
    }
}

impl MppiSettings {
    pub fn validate(&self) -> Result<(), String> {
        if self.horizon == 0 || self.samples == 0 {
            return Err("pddm.horizon and pddm.samples must be at least 1".into());
        }
        if !(self.sigma >= 0.0 && self.sigma.is_finite()) {
            return Err("pddm.sigma must be non-negative".into());
        }
        if !(self.beta > 0.0 && self.beta <= 1.0) {
            return Err("pddm.beta must be in (0, 1]".into());
        }
        if !(self.kappa >= 0.0 && self.kappa.is_finite()) {
            return Err("pddm.kappa must be non-negative".into());
        }
        Ok(())
    }
}

/// The planner's state between steps of an episode.
#[derive(Clone, Debug)]
pub struct Mppi {
    pub settings: MppiSettings,
    /// |u_i| <= bound; a = u / bound.
    pub bound: f64,
    nu: usize,
    /// μ, H × nu (normalised).
    mean: Vec<f64>,
    /// The previous executed action (normalised).
    past: Vec<f64>,
    /// Steps whose every candidate scored non-finite (the mean was kept).
    pub degenerate: usize,
}

impl Mppi {
    pub fn new(settings: MppiSettings, nu: usize, bound: f64) -> Self {
        let h = settings.horizon;
        Self {
            settings,
            bound,
            nu,
            mean: vec![0.0; h * nu],
            past: vec![0.0; nu],
            degenerate: 0,
        }
    }

    /// Forgets the plan (call at the start of an episode).
    pub fn reset(&mut self) {
        self.mean.iter_mut().for_each(|v| *v = 0.0);
        self.past.iter_mut().for_each(|v| *v = 0.0);
    }

    /// The candidates' returns R_i (mean over the models) for `a` (N × H × nu, normalised).
    pub fn score(
        &self,
        dynamics: &dyn BatchDynamics,
        objective: &dyn Objective,
        x0: &[f64],
        a: &[f64],
    ) -> Vec<f64> {
        let (n, h, nu, nx) = (
            self.settings.samples,
            self.settings.horizon,
            self.nu,
            dynamics.nx(),
        );
        let k = dynamics.n_models();
        let mut xs: Vec<Vec<f64>> = vec![x0.repeat(n); k];
        let mut ret = vec![0.0; n];
        let mut u = vec![0.0; n * nu];
        for t in 0..h {
            for i in 0..n {
                for j in 0..nu {
                    u[i * nu + j] = a[(i * h + t) * nu + j] * self.bound;
                }
            }
            for x in &xs {
                for i in 0..n {
                    ret[i] += objective.reward(&x[i * nx..(i + 1) * nx], &u[i * nu..(i + 1) * nu])
                        / k as f64;
                }
            }
            let refs: Vec<&[f64]> = xs.iter().map(|v| v.as_slice()).collect();
            xs = dynamics.predict(&refs, &u, n);
        }
        for x in &xs {
            for i in 0..n {
                ret[i] += objective.terminal(&x[i * nx..(i + 1) * nx]) / k as f64;
            }
        }
        ret
    }

    /// One planning step at x0: returns the action to execute (physical units, within ±bound).
    pub fn act(
        &mut self,
        dynamics: &dyn BatchDynamics,
        objective: &dyn Objective,
        x0: &[f64],
        rng: &mut impl Rng,
    ) -> Vec<f64> {
        let s = self.settings.clone();
        let (n, h, nu) = (s.samples, s.horizon, self.nu);
        // Filtered samples a^i_t = β(μ_t + ε^i_t) + (1 − β)a^i_{t−1}, clipped.
        let mut a = vec![0.0; n * h * nu];
        for i in 0..n {
            for t in 0..h {
                for j in 0..nu {
                    let eps: f64 = rng.sample::<f64, _>(StandardNormal) * s.sigma;
                    let prev = if t == 0 {
                        self.past[j]
                    } else {
                        a[(i * h + t - 1) * nu + j]
                    };
                    let v = s.beta * (self.mean[t * nu + j] + eps) + (1.0 - s.beta) * prev;
                    a[(i * h + t) * nu + j] = v.clamp(-1.0, 1.0);
                }
            }
        }
        let ret = self.score(dynamics, objective, x0, &a);
        // w_i = exp(κ(R_i − max R)); μ = Σ w_i a^i / Σ w_i.
        let max = ret
            .iter()
            .copied()
            .filter(|r| r.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        if max.is_finite() {
            let w: Vec<f64> = ret
                .iter()
                .map(|&r| {
                    if r.is_finite() {
                        (s.kappa * (r - max)).exp()
                    } else {
                        0.0
                    }
                })
                .collect();
            let sum: f64 = w.iter().sum();
            let mut mean = vec![0.0; h * nu];
            for i in 0..n {
                if w[i] == 0.0 {
                    continue;
                }
                for q in 0..h * nu {
                    mean[q] += w[i] * a[i * h * nu + q];
                }
            }
            for m in &mut mean {
                *m /= sum;
            }
            self.mean = mean;
        } else {
            self.degenerate += 1;
        }
        let act: Vec<f64> = self.mean[..nu].to_vec();
        self.past.copy_from_slice(&act);
        // Shift the plan one step.
        self.mean.copy_within(nu.., 0);
        act.iter()
            .map(|v| (v * self.bound).clamp(-self.bound, self.bound))
            .collect()
    }
}
