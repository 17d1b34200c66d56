//! Learning an LCS from transitions by minimising the violation-based loss (eq. 2) with Adam.
//!
//! The baseline's settings (docs/reference.md §2): minibatches of 100, Adam with β1 = β2 = 0.9, ε = 1e-6,
//! learning rate 1e-2 multiplied by 0.99 after every step, the optimiser's state and learning
//! rate reset at each call of [`train`]. One seed fixes the held-out split and the minibatch
//! order; the batch loss is thread-count independent (see [`crate::violation`]), so the whole
//! run is reproducible bit for bit.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::violation::{violation_loss, violation_loss_and_grad_subset, VioConfig};
use crate::{Adam, Dataset, LcsError, LcsMirror, LcsParams};

/// What a training call did.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainReport {
    /// Per epoch: the mean violation loss of the training transitions, each measured on its
    /// minibatch just before that minibatch's step.
    pub epoch_loss: Vec<f64>,
    /// Per epoch: the mean violation loss on the held-out transitions after the epoch (empty
    /// when `holdout_fraction` is 0).
    pub heldout_loss: Vec<f64>,
    /// Adam steps taken.
    pub steps: usize,
    /// Transitions used for training and held out.
    pub n_train: usize,
    pub n_heldout: usize,
    /// The learning rate after the last step.
    pub final_lr: f64,
}

impl TrainReport {
    /// The last epoch's mean training loss (NaN if no epoch ran).
    pub fn final_loss(&self) -> f64 {
        self.epoch_loss.last().copied().unwrap_or(f64::NAN)
    }

    /// The last held-out loss (NaN if none).
    pub fn final_heldout_loss(&self) -> f64 {
        self.heldout_loss.last().copied().unwrap_or(f64::NAN)
    }
}

/// Trains `params` for `epochs` passes over `data` by Adam on the violation loss (eq. 2) in
/// shuffled minibatches of `cfg.batch_size`, holding out `cfg.holdout_fraction` of the data.
/// `seed` fixes the split and every shuffle.
pub fn train(
    params: &mut LcsParams,
    data: &Dataset,
    epochs: usize,
    cfg: &VioConfig,
    seed: u64,
) -> Result<TrainReport, LcsError> {
    train_tied(params, data, epochs, cfg, seed, None)
}

/// [`train`], with Θ projected onto the parameters that `tie` leaves unchanged
/// ([`LcsMirror::symmetrize`]) at the start and after every Adam step: a model that is exactly
/// equivariant under the reflection.
pub fn train_tied(
    params: &mut LcsParams,
    data: &Dataset,
    epochs: usize,
    cfg: &VioConfig,
    seed: u64,
    tie: Option<&LcsMirror>,
) -> Result<TrainReport, LcsError> {
    cfg.validate()?;
    if let Some(m) = tie {
        m.symmetrize(params)?;
    }
    data.check_dims(params.dims())?;
    if data.is_empty() {
        return Err(LcsError::Dimension("no transitions to train on".into()));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..data.len()).collect();
    order.shuffle(&mut rng);
    let n_out = (cfg.holdout_fraction * data.len() as f64).round() as usize;
    let (out_idx, train_idx) = order.split_at(n_out);
    if train_idx.is_empty() {
        return Err(LcsError::Config(format!(
            "holdout_fraction {} leaves no transitions to train on",
            cfg.holdout_fraction
        )));
    }
    let train_set = data.subset(train_idx);
    let heldout = data.subset(out_idx);

    let mut theta = params.theta();
    let mut adam = Adam::with(
        theta.len(),
        cfg.lr,
        cfg.lr_decay,
        cfg.beta1,
        cfg.beta2,
        cfg.eps,
    );
    let mut perm: Vec<usize> = (0..train_set.len()).collect();
    let mut report = TrainReport {
        epoch_loss: Vec::with_capacity(epochs),
        heldout_loss: vec![],
        steps: 0,
        n_train: train_set.len(),
        n_heldout: heldout.len(),
        final_lr: adam.current_lr(),
    };
    for epoch in 0..epochs {
        perm.shuffle(&mut rng);
        let mut sum = 0.0;
        for batch in perm.chunks(cfg.batch_size) {
            let (loss, grad) =
                violation_loss_and_grad_subset(params, &train_set, Some(batch), cfg)?;
            if !loss.is_finite() {
                return Err(LcsError::NonFinite(format!(
                    "violation loss {loss} at epoch {epoch}, step {}",
                    adam.steps()
                )));
            }
            sum += loss * batch.len() as f64;
            adam.step(&mut theta, &grad)?;
            params.set_theta(&theta)?;
            if let Some(m) = tie {
                m.symmetrize(params)?;
                theta = params.theta();
            }
        }
        report.epoch_loss.push(sum / train_set.len() as f64);
        if !heldout.is_empty() {
            report
                .heldout_loss
                .push(violation_loss(&params.to_lcs(), &heldout, cfg)?);
        }
    }
    report.steps = adam.steps() as usize;
    report.final_lr = adam.current_lr();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LcsDims;
    use rand::Rng;

    fn data(dims: LcsDims, n: usize) -> Dataset {
        data_of(&LcsParams::random(dims, 0.1, false, 0.5, 77), n)
    }

    /// n transitions of `truth` from random states and inputs in [−1, 1].
    fn data_of(truth: &LcsParams, n: usize) -> Dataset {
        let dims = truth.dims();
        let truth = truth.to_lcs();
        let mut rng = ChaCha8Rng::seed_from_u64(78);
        let mut d = Dataset::empty(dims.nx, dims.nu);
        for _ in 0..n {
            let x = nalgebra::DVector::from_fn(dims.nx, |_, _| rng.random_range(-1.0..1.0));
            let u = nalgebra::DVector::from_fn(dims.nu, |_, _| rng.random_range(-1.0..1.0));
            let (xn, _) = truth.predict(&x, &u).unwrap();
            d.push(x.as_slice(), u.as_slice(), xn.as_slice()).unwrap();
        }
        d
    }

    #[test]
    fn training_lowers_the_loss_and_is_reproducible_for_any_thread_count() {
        let dims = LcsDims {
            nx: 4,
            nu: 2,
            nl: 3,
        };
        let d = data(dims, 500);
        let cfg = VioConfig {
            holdout_fraction: 0.2,
            ..Default::default()
        };
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let mut p = LcsParams::random(dims, 0.1, false, 0.001, 1);
                    let r = train(&mut p, &d, 30, &cfg, 9).unwrap();
                    (p, r)
                })
        };
        let (p1, r1) = run(1);
        let (p2, r2) = run(2);
        assert_eq!(p1, p2);
        assert_eq!(r1, r2);
        assert_eq!((r1.n_train, r1.n_heldout), (400, 100));
        assert_eq!(r1.steps, 30 * 4);
        assert_eq!(r1.heldout_loss.len(), 30);
        assert!(
            r1.final_loss() < 0.2 * r1.epoch_loss[0],
            "{:?}",
            r1.epoch_loss
        );
        assert!(r1.final_heldout_loss() < 0.2 * r1.heldout_loss[0]);
        // A different seed gives a different run.
        let mut p3 = LcsParams::random(dims, 0.1, false, 0.001, 1);
        train(&mut p3, &d, 30, &cfg, 10).unwrap();
        assert_ne!(p1, p3);
    }

    #[test]
    fn tied_training_stays_symmetric_and_lowers_the_loss() {
        use crate::{LcsMirror, SignedPerm};
        let dims = LcsDims {
            nx: 4,
            nu: 2,
            nl: 3,
        };
        // y → −y on x = [p_x, p_y, q_x, q_y], u = [u_x, u_y]; contacts (0 1)(2).
        let x = SignedPerm {
            index: vec![0, 1, 2, 3],
            sign: vec![1.0, -1.0, 1.0, -1.0],
        };
        let u = SignedPerm {
            index: vec![0, 1],
            sign: vec![1.0, -1.0],
        };
        let m = LcsMirror::with_paired_lambdas(x, u, 3);
        // Transitions of a symmetric system.
        let mut truth = LcsParams::random(dims, 0.1, false, 0.5, 77);
        m.symmetrize(&mut truth).unwrap();
        let d = data_of(&truth, 300);
        let cfg = VioConfig::default();
        let mut p = LcsParams::random(dims, 0.1, false, 0.001, 1);
        let r = train_tied(&mut p, &d, 20, &cfg, 9, Some(&m)).unwrap();
        assert!(m.asymmetry(&p).unwrap() < 1e-12);
        assert!(r.final_loss() < 0.5 * r.epoch_loss[0], "{:?}", r.epoch_loss);
        let mut free = LcsParams::random(dims, 0.1, false, 0.001, 1);
        train(&mut free, &d, 20, &cfg, 9).unwrap();
        assert!(m.asymmetry(&free).unwrap() > 1e-3);
    }

    #[test]
    fn bad_training_input_is_an_error() {
        let dims = LcsDims {
            nx: 4,
            nu: 2,
            nl: 3,
        };
        let mut p = LcsParams::random(dims, 0.1, false, 0.001, 1);
        let e = train(&mut p, &Dataset::empty(4, 2), 1, &VioConfig::default(), 0).unwrap_err();
        assert!(e.to_string().contains("no transitions"), "{e}");
        let e = train(&mut p, &Dataset::empty(5, 2), 1, &VioConfig::default(), 0).unwrap_err();
        assert!(e.to_string().contains("data have nx = 5"), "{e}");
        let cfg = VioConfig {
            batch_size: 0,
            ..Default::default()
        };
        let e = train(&mut p, &data(dims, 10), 1, &cfg, 0).unwrap_err();
        assert!(e.to_string().contains("batch_size"), "{e}");
    }
}
