//! Adam (Kingma & Ba, 2015) with bias correction: the workspace's one optimiser (the violation
//! loss's trainer, PPO's Θ and log σ, the value network). Serialisable, so a checkpoint holds
//! its moments.

use serde::{Deserialize, Serialize};

use crate::LcsError;

fn one() -> f64 {
    1.0
}

/// Adam's state and settings; the learning rate of step t (from 0) is lr · lr_decay^t.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    pub lr: f64,
    /// Decay of the rate per step (1: constant; checkpoints written before it existed load
    /// with 1).
    #[serde(default = "one")]
    pub lr_decay: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub m: Vec<f64>,
    pub v: Vec<f64>,
    /// Steps taken.
    pub t: u64,
}

impl Adam {
    /// Kingma & Ba's defaults (β1 = 0.9, β2 = 0.999, ε = 1e-8), a constant rate `lr`.
    pub fn new(n: usize, lr: f64) -> Self {
        Self::with(n, lr, 1.0, 0.9, 0.999, 1e-8)
    }

    /// Every setting given.
    pub fn with(n: usize, lr: f64, lr_decay: f64, beta1: f64, beta2: f64, eps: f64) -> Self {
        Self {
            lr,
            lr_decay,
            beta1,
            beta2,
            eps,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// The learning rate the next step will use: lr · lr_decay^steps.
    pub fn current_lr(&self) -> f64 {
        self.lr * self.lr_decay.powi(self.t as i32)
    }

    /// θ ← θ − lr_t · m̂ / (√v̂ + ε).
    pub fn step(&mut self, theta: &mut [f64], grad: &[f64]) -> Result<(), LcsError> {
        self.check(theta, grad)?;
        let lr = self.current_lr();
        self.update(theta, grad, |_| lr);
        Ok(())
    }

    /// [`Adam::step`] with a learning rate per entry: `lr[i]` · lr_decay^t instead of lr_t.
    pub fn step_with(
        &mut self,
        theta: &mut [f64],
        grad: &[f64],
        lr: &[f64],
    ) -> Result<(), LcsError> {
        self.check(theta, grad)?;
        if lr.len() != self.m.len() {
            return Err(LcsError::Dimension(format!(
                "Adam has {} parameters, got {} learning rates",
                self.m.len(),
                lr.len()
            )));
        }
        let decay = self.lr_decay.powi(self.t as i32);
        self.update(theta, grad, |i| lr[i] * decay);
        Ok(())
    }

    fn check(&self, theta: &[f64], grad: &[f64]) -> Result<(), LcsError> {
        if theta.len() != self.m.len() || grad.len() != self.m.len() {
            return Err(LcsError::Dimension(format!(
                "Adam has {} parameters, got θ of length {} and a gradient of length {}",
                self.m.len(),
                theta.len(),
                grad.len()
            )));
        }
        if let Some(i) = grad.iter().position(|g| !g.is_finite()) {
            return Err(LcsError::NonFinite(format!("gradient[{i}] = {}", grad[i])));
        }
        Ok(())
    }

    fn update(&mut self, theta: &mut [f64], grad: &[f64], lr: impl Fn(usize) -> f64) {
        self.t += 1;
        let c1 = 1.0 - self.beta1.powi(self.t as i32);
        let c2 = 1.0 - self.beta2.powi(self.t as i32);
        for i in 0..theta.len() {
            self.m[i] = self.beta1 * self.m[i] + (1.0 - self.beta1) * grad[i];
            self.v[i] = self.beta2 * self.v[i] + (1.0 - self.beta2) * grad[i] * grad[i];
            theta[i] -= lr(i) * (self.m[i] / c1) / ((self.v[i] / c2).sqrt() + self.eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_step_is_lr_times_the_sign_and_the_rate_decays() {
        let mut adam = Adam::with(2, 0.01, 0.99, 0.9, 0.9, 1e-12);
        let mut th = vec![1.0, 1.0];
        adam.step(&mut th, &[3.0, -0.5]).unwrap();
        assert!(
            (th[0] - 0.99).abs() < 1e-9 && (th[1] - 1.01).abs() < 1e-9,
            "{th:?}"
        );
        assert!((adam.current_lr() - 0.01 * 0.99).abs() < 1e-18);
        assert!(adam.step(&mut th, &[f64::NAN, 0.0]).is_err());
        assert!(adam.step(&mut th, &[1.0]).is_err());
        assert!(adam.step_with(&mut th, &[1.0, 1.0], &[0.1]).is_err());
    }

    #[test]
    fn a_rate_per_entry_scales_each_step() {
        // Adam's first step is lr · sign(g) (m̂/√v̂ = g/|g|): each entry moves by its own rate.
        let mut a = Adam::new(3, 1.0);
        let mut p = [0.0; 3];
        a.step_with(&mut p, &[2.0, -5.0, 1e-3], &[0.1, 0.01, 1e-4])
            .unwrap();
        for (x, e) in p.iter().zip([-0.1f64, 0.01, -1e-4]) {
            assert!((x - e).abs() < 1e-4 * e.abs(), "{p:?}"); // ε = 1e-8 against |g|
        }
    }

    #[test]
    fn per_entry_rates_equal_the_one_rate_when_equal() {
        let (mut a, mut b) = (Adam::new(3, 1e-3), Adam::new(3, 1e-3));
        let (mut p, mut q) = (vec![0.1, -0.2, 0.3], vec![0.1, -0.2, 0.3]);
        for k in 0..5 {
            let g = [k as f64 - 2.0, 0.5, -1.5 * k as f64];
            a.step(&mut p, &g).unwrap();
            b.step_with(&mut q, &g, &[1e-3; 3]).unwrap();
        }
        assert_eq!(p, q);
    }

    #[test]
    fn a_checkpoint_without_lr_decay_loads_with_a_constant_rate() {
        let a: Adam = serde_json::from_str(
            r#"{"lr":0.1,"beta1":0.9,"beta2":0.999,"eps":1e-8,"m":[0.0],"v":[0.0],"t":3}"#,
        )
        .unwrap();
        assert_eq!(a.lr_decay, 1.0);
        assert_eq!(a.current_lr(), 0.1);
    }
}
