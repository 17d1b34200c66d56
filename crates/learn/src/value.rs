//! The value function V_φ (Algorithm 2, lines 3 and 8–9): a 64-64 tanh MLP, fitted by mean
//! squared error to the bootstrapped returns R_t = A_t + V(x_t).
//!
//! Written by hand in f64 rather than with candle (the project's NN crate): the network has
//! about 5k weights and sees 500 samples per iteration, so a plain loop is as fast as a tensor
//! library, it is bit-for-bit deterministic regardless of threads, its weights serialise with
//! the run's JSON checkpoint, and it avoids candle's ~2.5 min build on the shared 2 cores.
//!
//! Its input is the state relative to the goal's reference x_ref(g) (in units of 5 cm) and the
//! episode's progress t/T: the reward (eq. 13–14) depends on the goal and on the time left, so
//! a value of the raw state alone could not fit returns across random goals. The output is
//! de-standardised by the mean and std of the first batch of returns (then frozen), so the
//! net's last layer starts at the right scale.

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// Hidden width of both layers.
pub const HIDDEN: usize = 64;

/// The value network's input for state x at step t of an episode of length T with goal
/// [x, y, yaw].
pub fn value_features(x: &[f64], goal: &[f64; 3], t: usize, episode_len: usize) -> Vec<f64> {
    let x_ref = crate::cost::x_ref_for_goal([goal[0], goal[1]], goal[2]);
    let mut f: Vec<f64> = x
        .iter()
        .zip(x_ref.iter())
        .map(|(a, r)| (a - r) / 0.05)
        .collect();
    f.push(t as f64 / episode_len.max(1) as f64);
    f
}

/// V_φ: in → 64 → tanh → 64 → tanh → 1, times `scale`, plus `shift`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValueNet {
    pub n_in: usize,
    /// φ, flat: W1 (64×n_in, row-major), b1, W2 (64×64), b2, w3 (64), b3.
    pub phi: Vec<f64>,
    pub shift: f64,
    pub scale: f64,
    /// Set by the first fit (output standardisation frozen from then on).
    pub standardised: bool,
    pub adam: lcs::Adam,
}

struct Cache {
    h1: Vec<f64>,
    h2: Vec<f64>,
}

impl ValueNet {
    /// Weights uniform in ±1/√fan_in (the last layer ×0.1), biases zero, from `seed`.
    pub fn new(n_in: usize, lr: f64, seed: u64) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = HIDDEN * n_in + HIDDEN + HIDDEN * HIDDEN + HIDDEN + HIDDEN + 1;
        let mut phi = vec![0.0; n];
        let mut fill = |range: std::ops::Range<usize>, bound: f64, phi: &mut Vec<f64>| {
            for v in &mut phi[range] {
                *v = rng.random_range(-bound..=bound);
            }
        };
        let o = Self::offsets(n_in);
        fill(o[0]..o[1], 1.0 / (n_in as f64).sqrt(), &mut phi);
        fill(o[2]..o[3], 1.0 / (HIDDEN as f64).sqrt(), &mut phi);
        fill(o[4]..o[5], 0.1 / (HIDDEN as f64).sqrt(), &mut phi);
        Self {
            n_in,
            phi,
            shift: 0.0,
            scale: 1.0,
            standardised: false,
            adam: lcs::Adam::new(n, lr),
        }
    }

    /// Start offsets of W1, b1, W2, b2, w3, b3 and the end.
    fn offsets(n_in: usize) -> [usize; 7] {
        let w1 = 0;
        let b1 = w1 + HIDDEN * n_in;
        let w2 = b1 + HIDDEN;
        let b2 = w2 + HIDDEN * HIDDEN;
        let w3 = b2 + HIDDEN;
        let b3 = w3 + HIDDEN;
        [w1, b1, w2, b2, w3, b3, b3 + 1]
    }

    /// The net's raw output (before scale and shift) and its hidden activations.
    fn forward(&self, f: &[f64]) -> (f64, Cache) {
        assert_eq!(f.len(), self.n_in, "value input length");
        let o = Self::offsets(self.n_in);
        let p = &self.phi;
        let h1: Vec<f64> = (0..HIDDEN)
            .map(|j| {
                let row = &p[o[0] + j * self.n_in..o[0] + (j + 1) * self.n_in];
                (p[o[1] + j] + row.iter().zip(f).map(|(w, x)| w * x).sum::<f64>()).tanh()
            })
            .collect();
        let h2: Vec<f64> = (0..HIDDEN)
            .map(|j| {
                let row = &p[o[2] + j * HIDDEN..o[2] + (j + 1) * HIDDEN];
                (p[o[3] + j] + row.iter().zip(&h1).map(|(w, x)| w * x).sum::<f64>()).tanh()
            })
            .collect();
        let y = p[o[5]]
            + p[o[4]..o[5]]
                .iter()
                .zip(&h2)
                .map(|(w, x)| w * x)
                .sum::<f64>();
        (y, Cache { h1, h2 })
    }

    /// Adds dy/dφ · k to `grad` (y the raw output).
    fn backward(&self, f: &[f64], c: &Cache, k: f64, grad: &mut [f64]) {
        let o = Self::offsets(self.n_in);
        let p = &self.phi;
        grad[o[5]] += k;
        let mut d2 = vec![0.0; HIDDEN];
        for j in 0..HIDDEN {
            grad[o[4] + j] += k * c.h2[j];
            d2[j] = k * p[o[4] + j] * (1.0 - c.h2[j] * c.h2[j]);
        }
        let mut d1 = vec![0.0; HIDDEN];
        for j in 0..HIDDEN {
            grad[o[3] + j] += d2[j];
            for i in 0..HIDDEN {
                grad[o[2] + j * HIDDEN + i] += d2[j] * c.h1[i];
                d1[i] += d2[j] * p[o[2] + j * HIDDEN + i];
            }
        }
        for j in 0..HIDDEN {
            let dj = d1[j] * (1.0 - c.h1[j] * c.h1[j]);
            grad[o[1] + j] += dj;
            for i in 0..self.n_in {
                grad[o[0] + j * self.n_in + i] += dj * f[i];
            }
        }
    }

    /// V_φ(f).
    pub fn value(&self, f: &[f64]) -> f64 {
        self.shift + self.scale * self.forward(f).0
    }

    /// Mean squared error ¹⁄ₙ Σ (V(f_i) − R_i)² and its gradient with respect to φ.
    pub fn mse_and_grad(&self, feats: &[Vec<f64>], targets: &[f64]) -> (f64, Vec<f64>) {
        let mut grad = vec![0.0; self.phi.len()];
        let mut loss = 0.0;
        let n = feats.len().max(1) as f64;
        for (f, r) in feats.iter().zip(targets) {
            let (y, c) = self.forward(f);
            let e = self.shift + self.scale * y - r;
            loss += e * e / n;
            self.backward(f, &c, 2.0 * e * self.scale / n, &mut grad);
        }
        (loss, grad)
    }

    /// Algorithm 2 lines 8–9: `epochs` passes of Adam over shuffled minibatches of the MSE to
    /// R_t. The first call freezes the output standardisation at the targets' mean and std.
    /// Returns the MSE over all samples after fitting; a non-finite gradient is an error.
    pub fn fit(
        &mut self,
        feats: &[Vec<f64>],
        targets: &[f64],
        epochs: usize,
        batch: usize,
        seed: u64,
    ) -> Result<f64, lcs::LcsError> {
        use rand::seq::SliceRandom;
        if feats.is_empty() {
            return Ok(f64::NAN);
        }
        if !self.standardised {
            let n = targets.len() as f64;
            let mean = targets.iter().sum::<f64>() / n;
            let var = targets.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
            self.shift = mean;
            self.scale = var.sqrt().max(1e-3);
            self.standardised = true;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut idx: Vec<usize> = (0..feats.len()).collect();
        for _ in 0..epochs {
            idx.shuffle(&mut rng);
            for chunk in idx.chunks(batch.max(1)) {
                let f: Vec<Vec<f64>> = chunk.iter().map(|&i| feats[i].clone()).collect();
                let r: Vec<f64> = chunk.iter().map(|&i| targets[i]).collect();
                let (_, g) = self.mse_and_grad(&f, &r);
                let mut phi = std::mem::take(&mut self.phi);
                let stepped = self.adam.step(&mut phi, &g);
                self.phi = phi;
                stepped?;
            }
        }
        Ok(self.mse_and_grad(feats, targets).0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mse_gradient_matches_finite_differences() {
        let mut net = ValueNet::new(3, 1e-3, 5);
        net.shift = -2.0;
        net.scale = 3.0;
        let feats = vec![vec![0.3, -1.0, 0.5], vec![-0.2, 0.1, 0.9]];
        let targets = vec![-1.0, -4.0];
        let (_, g) = net.mse_and_grad(&feats, &targets);
        for &i in &[
            0usize,
            7,
            3 * 64 + 5,
            3 * 64 + 64 + 100,
            net.phi.len() - 3,
            net.phi.len() - 1,
        ] {
            let h = 1e-6;
            let mut a = net.clone();
            a.phi[i] += h;
            let mut b = net.clone();
            b.phi[i] -= h;
            let fd = (a.mse_and_grad(&feats, &targets).0 - b.mse_and_grad(&feats, &targets).0)
                / (2.0 * h);
            assert!(
                (fd - g[i]).abs() < 1e-6 * fd.abs().max(1.0),
                "φ[{i}]: fd {fd}, grad {}",
                g[i]
            );
        }
    }

    #[test]
    fn fit_learns_a_smooth_function() {
        let feats: Vec<Vec<f64>> = (0..200)
            .map(|i| {
                let a = i as f64 / 100.0 - 1.0;
                vec![a, (3.0 * a).sin()]
            })
            .collect();
        let targets: Vec<f64> = feats
            .iter()
            .map(|f| -10.0 + 4.0 * f[0] * f[0] - f[1])
            .collect();
        let mut net = ValueNet::new(2, 3e-3, 1);
        let var = {
            let m = targets.iter().sum::<f64>() / 200.0;
            targets.iter().map(|r| (r - m).powi(2)).sum::<f64>() / 200.0
        };
        let mse = net.fit(&feats, &targets, 300, 50, 2).unwrap();
        assert!(mse < 0.02 * var, "mse {mse} vs target variance {var}");
        // Deterministic by seed.
        let mut again = ValueNet::new(2, 3e-3, 1);
        assert_eq!(again.fit(&feats, &targets, 300, 50, 2).unwrap(), mse);
    }
}
