//! The LCS-MPC stochastic policy (paper eq. 6): π_θ(u|x) = N(u; μ_Θ(x), Σ) with μ_Θ(x) the
//! first LCS-MPC action and a diagonal Σ = diag(σ²), θ = [Θ, log σ].
//!
//! σ either follows a decreasing schedule σ_k = max(σ0·decay^k, floor) per main-phase
//! iteration k, or is learned (log σ is then part of PPO's parameters), see [`SigmaMode`].

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// How the policy's standard deviation evolves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SigmaMode {
    /// σ_k = max(σ0·decay^k, floor), the same for every component.
    Schedule,
    /// log σ is learned by PPO (initialised at log σ0), kept at or above log floor.
    Learned,
}

/// σ_k of the schedule at main-phase iteration k.
pub fn scheduled_sigma(sigma0: f64, decay: f64, floor: f64, k: usize) -> f64 {
    (sigma0 * decay.powi(k as i32)).max(floor)
}

/// log N(u; μ, diag(σ²)) = −½ Σ ((u−μ)/σ)² − Σ log σ − (n/2) log 2π (eq. 6).
pub fn log_density(u: &[f64], mu: &[f64], log_std: &[f64]) -> f64 {
    let n = u.len() as f64;
    let mut s = -0.5 * n * (2.0 * std::f64::consts::PI).ln();
    for i in 0..u.len() {
        let z = (u[i] - mu[i]) / log_std[i].exp();
        s -= 0.5 * z * z + log_std[i];
    }
    s
}

/// ∂ log π / ∂μ = (u − μ)/σ² and ∂ log π / ∂ log σ = ((u − μ)/σ)² − 1.
pub fn log_density_grads(u: &[f64], mu: &[f64], log_std: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut d_mu = Vec::with_capacity(u.len());
    let mut d_ls = Vec::with_capacity(u.len());
    for i in 0..u.len() {
        let sigma = log_std[i].exp();
        let z = (u[i] - mu[i]) / sigma;
        d_mu.push(z / sigma);
        d_ls.push(z * z - 1.0);
    }
    (d_mu, d_ls)
}

/// u ~ N(μ, diag(σ²)) from `rng`.
pub fn sample(mu: &[f64], log_std: &[f64], rng: &mut impl Rng) -> Vec<f64> {
    mu.iter()
        .zip(log_std)
        .map(|(m, ls)| {
            let z: f64 = StandardNormal.sample(rng);
            m + ls.exp() * z
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn log_density_matches_the_1d_formula_and_sums_over_components() {
        // 1-D: N(0.3; 0.1, 0.2²) = exp(−½·1²)/(0.2·√(2π)).
        let p = log_density(&[0.3], &[0.1], &[0.2f64.ln()]);
        let expect = (-0.5f64).exp() / (0.2 * (2.0 * std::f64::consts::PI).sqrt());
        assert!((p.exp() - expect).abs() < 1e-12, "{} vs {expect}", p.exp());
        // Diagonal: the sum of the per-component log-densities.
        let u = [0.3, -0.01, 0.02];
        let mu = [0.1, 0.0, 0.025];
        let ls = [0.2f64.ln(), 0.01f64.ln(), 0.005f64.ln()];
        let sum: f64 = (0..3)
            .map(|i| log_density(&u[i..=i], &mu[i..=i], &ls[i..=i]))
            .sum();
        assert!((log_density(&u, &mu, &ls) - sum).abs() < 1e-12);
    }

    #[test]
    fn log_density_grads_match_finite_differences() {
        let u = [0.3, -0.01, 0.02];
        let mu = [0.1, 0.004, 0.025];
        let ls = [0.2f64.ln(), 0.01f64.ln(), 0.005f64.ln()];
        let (d_mu, d_ls) = log_density_grads(&u, &mu, &ls);
        for i in 0..3 {
            let h = 1e-7;
            let (mut a, mut b) = (mu, mu);
            a[i] += h;
            b[i] -= h;
            let fd = (log_density(&u, &a, &ls) - log_density(&u, &b, &ls)) / (2.0 * h);
            assert!(
                (fd - d_mu[i]).abs() < 1e-5 * fd.abs().max(1.0),
                "μ{i}: {fd} {}",
                d_mu[i]
            );
            let (mut a, mut b) = (ls, ls);
            a[i] += h;
            b[i] -= h;
            let fd = (log_density(&u, &mu, &a) - log_density(&u, &mu, &b)) / (2.0 * h);
            assert!(
                (fd - d_ls[i]).abs() < 1e-5 * fd.abs().max(1.0),
                "σ{i}: {fd} {}",
                d_ls[i]
            );
        }
    }

    #[test]
    fn samples_have_the_requested_moments_and_are_seeded() {
        let mu = [0.01, -0.02];
        let ls = [0.003f64.ln(), 0.001f64.ln()];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 20000;
        let (mut m, mut v) = ([0.0; 2], [0.0; 2]);
        for _ in 0..n {
            let u = sample(&mu, &ls, &mut rng);
            for i in 0..2 {
                m[i] += u[i] / n as f64;
                v[i] += (u[i] - mu[i]).powi(2) / n as f64;
            }
        }
        for i in 0..2 {
            let s = ls[i].exp();
            assert!(
                (m[i] - mu[i]).abs() < 4.0 * s / (n as f64).sqrt(),
                "mean {i}"
            );
            assert!((v[i].sqrt() / s - 1.0).abs() < 0.03, "std {i}");
        }
        let a = sample(&mu, &ls, &mut rand_chacha::ChaCha8Rng::seed_from_u64(9));
        let b = sample(&mu, &ls, &mut rand_chacha::ChaCha8Rng::seed_from_u64(9));
        assert_eq!(a, b);
    }

    #[test]
    fn schedule_decreases_to_the_floor() {
        assert_eq!(scheduled_sigma(0.004, 0.5, 0.001, 0), 0.004);
        assert_eq!(scheduled_sigma(0.004, 0.5, 0.001, 1), 0.002);
        assert_eq!(scheduled_sigma(0.004, 0.5, 0.001, 5), 0.001);
    }
}
