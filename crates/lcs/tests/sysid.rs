//! System identification that really identifies: a known hybrid system (a random LCS with
//! nλ = 3 whose data visit several contact modes), learned from its trajectories by the
//! violation loss with the baseline's optimiser settings, judged on held-out trajectories by
//! exact LCP prediction.

use std::collections::BTreeSet;

use lcs::{train, Dataset, Lcs, LcsDims, LcsParams, VioConfig};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DIMS: LcsDims = LcsDims {
    nx: 4,
    nu: 2,
    nl: 3,
};
const STEPS: usize = 20;

/// The true system: a random LCS with a contracting A (so trajectories stay bounded), F from
/// the P-matrix parameterisation, c = 0 (as the baseline assumes).
fn true_system(seed: u64) -> LcsParams {
    let mut p = LcsParams::random(DIMS, 0.1, false, 1.0, seed);
    let rho =
        p.a.clone()
            .complex_eigenvalues()
            .iter()
            .map(|e| e.norm())
            .fold(0.0, f64::max);
    p.a *= 0.8 / rho;
    p.g *= 0.7;
    p.h *= 0.7;
    p
}

struct Trajectory {
    xs: Vec<DVector<f64>>,
    us: Vec<DVector<f64>>,
    modes: Vec<u8>,
}

fn rollouts(lcs: &Lcs, n: usize, seed: u64) -> Vec<Trajectory> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let mut x = DVector::from_fn(DIMS.nx, |_, _| rng.random_range(-1.0..1.0));
            let mut t = Trajectory {
                xs: vec![x.clone()],
                us: vec![],
                modes: vec![],
            };
            for _ in 0..STEPS {
                let u = DVector::from_fn(DIMS.nu, |_, _| rng.random_range(-1.0..1.0));
                let (xn, lam) = lcs.predict(&x, &u).unwrap();
                t.modes.push(
                    lam.iter()
                        .enumerate()
                        .map(|(i, &l)| ((l > 0.0) as u8) << i)
                        .sum(),
                );
                t.us.push(u);
                t.xs.push(xn.clone());
                x = xn;
            }
            t
        })
        .collect()
}

fn dataset(trajs: &[Trajectory]) -> Dataset {
    let mut d = Dataset::empty(DIMS.nx, DIMS.nu);
    for t in trajs {
        for k in 0..STEPS {
            d.push(
                t.xs[k].as_slice(),
                t.us[k].as_slice(),
                t.xs[k + 1].as_slice(),
            )
            .unwrap();
        }
    }
    d
}

/// sqrt(Σ‖x̂' − x'‖² / Σ‖x' − x‖²) over the data: one-step prediction error relative to the
/// state changes.
fn one_step_error(lcs: &Lcs, d: &Dataset) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..d.len() {
        let t = d.transition(k);
        let (xp, _) = lcs.predict(&t.x, &t.u).unwrap();
        num += (xp - &t.x_next).norm_squared();
        den += (&t.x_next - &t.x).norm_squared();
    }
    (num / den).sqrt()
}

/// The best affine model x' ≈ W (x, u, 1) by least squares: what one gets ignoring contact.
fn affine_fit_error(train: &Dataset, test: &Dataset) -> f64 {
    let m = DIMS.nx + DIMS.nu + 1;
    let feat = |d: &Dataset, k: usize| {
        let mut v: Vec<f64> = d.x(k).to_vec();
        v.extend_from_slice(d.u(k));
        v.push(1.0);
        DVector::from_vec(v)
    };
    let mut ztz = DMatrix::zeros(m, m);
    let mut zty = DMatrix::zeros(m, DIMS.nx);
    for k in 0..train.len() {
        let z = feat(train, k);
        ztz += &z * z.transpose();
        zty += &z * DVector::from_column_slice(train.x_next(k)).transpose();
    }
    let w = ztz.cholesky().unwrap().solve(&zty);
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..test.len() {
        let pred = w.transpose() * feat(test, k);
        let xn = DVector::from_column_slice(test.x_next(k));
        num += (pred - &xn).norm_squared();
        den += (&xn - DVector::from_column_slice(test.x(k))).norm_squared();
    }
    (num / den).sqrt()
}

/// Open-loop rollouts of the learned model with the recorded inputs from each held-out
/// trajectory's first state, H steps: sqrt(Σ_k ‖x̂_k − x_k‖² / Σ_k ‖x_k − x_0‖²), k = 1..H.
fn rollout_error(lcs: &Lcs, trajs: &[Trajectory], h: usize) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for t in trajs {
        let mut x = t.xs[0].clone();
        for k in 0..h {
            x = lcs.predict(&x, &t.us[k]).unwrap().0;
            num += (&x - &t.xs[k + 1]).norm_squared();
            den += (&t.xs[k + 1] - &t.xs[0]).norm_squared();
        }
    }
    (num / den).sqrt()
}

/// Held-out errors of one identification run.
struct Outcome {
    affine: f64,
    one_step: f64,
    roll10: f64,
    roll20: f64,
}

/// Learns `truth` from 100 trajectories (80 for training, 20 held out) with a model of
/// `nl_learn` complementarity variables.
fn identify(truth: &Lcs, trajs: &[Trajectory], nl_learn: usize) -> Outcome {
    let (train_trajs, test_trajs) = trajs.split_at(80);
    let (train_data, test_data) = (dataset(train_trajs), dataset(test_trajs));
    let affine = affine_fit_error(&train_data, &test_data);
    // The baseline's initialisation and optimiser; like its warm-up, repeated training calls
    // (each resets Adam and the learning rate).
    let cfg = VioConfig::default();
    let dims = LcsDims {
        nl: nl_learn,
        ..DIMS
    };
    let mut p = LcsParams::random(dims, 0.1, false, 0.001, 5);
    let mut last = f64::NAN;
    for call in 0..20 {
        last = train(&mut p, &train_data, 20, &cfg, 100 + call)
            .unwrap()
            .final_loss();
    }
    let learned = p.to_lcs();
    let out = Outcome {
        affine,
        one_step: one_step_error(&learned, &test_data),
        roll10: rollout_error(&learned, test_trajs, 10),
        roll20: rollout_error(&learned, test_trajs, 20),
    };
    let _ = truth;
    eprintln!(
        "  nλ learned {nl_learn}: final loss {last:.3e}; held-out one-step error {:.4} \
         (best affine model {affine:.4}); open-loop rollout error 10 steps {:.4}, \
         20 steps {:.4}",
        out.one_step, out.roll10, out.roll20
    );
    out
}

#[test]
fn learns_hybrid_systems_that_predict_held_out_data() {
    // True systems: the first three seeds from 21 whose trajectories stay bounded
    // (max |x| <= 50; a diverging system is no sensible test of prediction).
    let mut accepted = 0;
    for sys_seed in 21.. {
        if accepted == 3 {
            break;
        }
        let truth = true_system(sys_seed).to_lcs();
        let trajs = rollouts(&truth, 100, sys_seed + 1);
        let xmax = trajs
            .iter()
            .flat_map(|t| t.xs.iter())
            .map(|x| x.amax())
            .fold(0.0, f64::max);
        if xmax > 50.0 {
            eprintln!("system {sys_seed}: skipped, trajectories diverge (max |x| = {xmax:.0})");
            continue;
        }
        accepted += 1;
        // Several contact modes are visited, each often.
        let mut counts = std::collections::BTreeMap::<u8, usize>::new();
        for m in trajs.iter().flat_map(|t| t.modes.iter()) {
            *counts.entry(*m).or_default() += 1;
        }
        let frequent: BTreeSet<u8> = counts
            .iter()
            .filter(|(_, &c)| c >= 50)
            .map(|(&m, _)| m)
            .collect();
        eprintln!(
            "system {sys_seed}: max |x| = {xmax:.1}, contact modes (bit i = λ_i > 0): {counts:?}"
        );
        assert!(frequent.len() >= 4, "{counts:?}");
        // A model with more complementarity variables than the truth (nλ = 6 for 3): with
        // exactly 3 the violation loss can stall in a local minimum (about 10% error on some
        // of these systems).
        let o = identify(&truth, &trajs, 6);
        // Contact matters: the best affine model is off by more than 10%.
        assert!(
            o.affine > 0.1,
            "the system must be far from affine: {}",
            o.affine
        );
        assert!(o.one_step < 0.05, "one-step error {}", o.one_step);
        assert!(o.one_step < o.affine / 10.0);
        // Open-loop rollouts from the held-out trajectories' first states stay close.
        assert!(o.roll10 < 0.05, "10-step rollout error {}", o.roll10);
        assert!(o.roll20 < 0.1, "20-step rollout error {}", o.roll20);
    }
}
