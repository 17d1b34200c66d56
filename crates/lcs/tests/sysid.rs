//! System identification that really identifies: known hybrid systems (random LCSs with
//! nλ = 3 whose data visit several contact modes, and a block on a line that hits a wall and
//! sticks or slides with friction), learned from their trajectories by the violation loss
//! with the baseline's initialisation and optimiser settings, judged on 20% held-out
//! trajectories by exact LCP prediction: one-step error and open-loop rollouts.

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
    let m = train.nx() + train.nu() + 1;
    let feat = |d: &Dataset, k: usize| {
        let mut v: Vec<f64> = d.x(k).to_vec();
        v.extend_from_slice(d.u(k));
        v.push(1.0);
        DVector::from_vec(v)
    };
    let mut ztz = DMatrix::zeros(m, m);
    let mut zty = DMatrix::zeros(m, train.nx());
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
fn identify(trajs: &[Trajectory], nl_learn: usize) -> Outcome {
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
        let o = identify(&trajs, 6);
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

/// A block of mass m on a line, pushed by a force u, with Coulomb friction μ against the
/// table and a wall at p_w, as a time-stepping LCS (impulses over a step h; Stewart–Trinkle):
/// x = (p, v), λ = (λ_n wall, λ_f+, λ_f−, γ slack of the friction cone).
///
/// ```text
/// v' = v + (h u + λ_f+ − λ_f− − λ_n)/m,    p' = p + h v'
/// 0 <= λ_n  ⟂ p_w − p'            >= 0
/// 0 <= λ_f+ ⟂ γ + v'              >= 0
/// 0 <= λ_f− ⟂ γ − v'              >= 0
/// 0 <= γ    ⟂ μ m g h − λ_f+ − λ_f− >= 0
/// ```
///
/// Its F is not a P-matrix (the friction block is only copositive), so the learned P-matrix
/// LCS must find another representation of the same piecewise-affine map.
fn block_wall() -> Lcs {
    let (m, h, mu, g, p_w) = (1.0, 0.1, 0.3, 9.81, 0.5);
    let k = 1.0 / m;
    let a = DMatrix::from_row_slice(2, 2, &[1.0, h, 0.0, 1.0]);
    let b = DMatrix::from_row_slice(2, 1, &[h * h * k, h * k]);
    let c = DMatrix::from_row_slice(2, 4, &[-h * k, h * k, -h * k, 0.0, -k, k, -k, 0.0]);
    let dd = DMatrix::from_row_slice(4, 2, &[-1.0, -h, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0]);
    let e = DMatrix::from_row_slice(4, 1, &[-h * h * k, h * k, -h * k, 0.0]);
    #[rustfmt::skip]
    let f = DMatrix::from_row_slice(4, 4, &[
        h * k, -h * k, h * k, 0.0,
        -k, k, -k, 1.0,
        k, -k, k, 1.0,
        0.0, -1.0, -1.0, 0.0,
    ]);
    Lcs {
        a,
        b,
        c,
        d: DVector::zeros(2),
        dd,
        e,
        f,
        lcp_c: DVector::from_vec(vec![p_w, 0.0, 0.0, mu * m * g * h]),
    }
}

#[test]
fn learns_a_block_that_hits_a_wall_and_sticks_or_slides() {
    let truth = block_wall();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut trajs = vec![];
    for _ in 0..100 {
        let mut x = DVector::from_vec(vec![
            rng.random_range(-0.5..0.5),
            rng.random_range(-1.0..1.0),
        ]);
        let mut t = Trajectory {
            xs: vec![x.clone()],
            us: vec![],
            modes: vec![],
        };
        for _ in 0..STEPS {
            let u = DVector::from_vec(vec![rng.random_range(-5.0..10.0)]);
            let (xn, lam) = truth.predict(&x, &u).unwrap();
            // 0: against the wall, 1: sticking (v' = 0 inside the friction cone), 2: sliding.
            let mode = if lam[0] > 1e-9 {
                0
            } else if xn[1].abs() < 1e-9 {
                1
            } else {
                2
            };
            t.modes.push(mode);
            t.us.push(u);
            t.xs.push(xn.clone());
            x = xn;
        }
        trajs.push(t);
    }
    let mut modes = [0usize; 3];
    for &m in trajs.iter().flat_map(|t| t.modes.iter()) {
        modes[m as usize] += 1;
    }
    eprintln!("block: steps against the wall / sticking / sliding: {modes:?}");
    assert!(modes.iter().all(|&c| c >= 300), "{modes:?}");

    let (train_trajs, test_trajs) = trajs.split_at(80);
    let (train_data, test_data) = (dataset_of(train_trajs, 2, 1), dataset_of(test_trajs, 2, 1));
    let affine = affine_fit_error(&train_data, &test_data);
    // nλ = 4 as the truth, c learned (the wall position and the friction bound live in c).
    let cfg = VioConfig::default();
    let dims = LcsDims {
        nx: 2,
        nu: 1,
        nl: 4,
    };
    let mut p = LcsParams::random(dims, 0.1, true, 0.001, 5);
    let mut last = f64::NAN;
    for call in 0..20 {
        last = train(&mut p, &train_data, 20, &cfg, 100 + call)
            .unwrap()
            .final_loss();
    }
    let learned = p.to_lcs();
    let one_step = one_step_error(&learned, &test_data);
    // The one-step error within each contact mode of the held-out data.
    let per_mode: Vec<f64> = (0..3u8)
        .map(|mode| {
            let mut d = Dataset::empty(2, 1);
            for t in test_trajs {
                for k in 0..STEPS {
                    if t.modes[k] == mode {
                        d.push(
                            t.xs[k].as_slice(),
                            t.us[k].as_slice(),
                            t.xs[k + 1].as_slice(),
                        )
                        .unwrap();
                    }
                }
            }
            one_step_error(&learned, &d)
        })
        .collect();
    let roll10 = rollout_error(&learned, test_trajs, 10);
    let roll20 = rollout_error(&learned, test_trajs, 20);
    eprintln!(
        "block: final loss {last:.3e}; held-out one-step error {one_step:.4} (best affine \
         model {affine:.4}), per mode (wall, stick, slide) {per_mode:.4?}; open-loop rollout \
         error 10 steps {roll10:.4}, 20 steps {roll20:.4}"
    );
    assert!(affine > 0.1, "the system must be far from affine: {affine}");
    assert!(one_step < 0.05, "one-step error {one_step}");
    assert!(one_step < affine / 10.0);
    assert!(per_mode.iter().all(|&e| e < 0.05), "{per_mode:?}");
    assert!(roll10 < 0.05, "10-step rollout error {roll10}");
    assert!(roll20 < 0.1, "20-step rollout error {roll20}");
}

fn dataset_of(trajs: &[Trajectory], nx: usize, nu: usize) -> Dataset {
    let mut d = Dataset::empty(nx, nu);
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
