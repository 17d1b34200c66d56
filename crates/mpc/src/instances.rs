//! Problem instances for tests and benchmarks: random LCS-MPC problems, well-posed or with
//! many local minima, and a planar pusher (an object pushed by three fingertips) whose cost
//! the caller gives (the TriFinger task's is `learn::cost`).

use lcs::{LcsDims, LcsParams};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::problem::{MpcProblem, QuadCost, DEFAULT_EPS};

fn uniform(rng: &mut ChaCha8Rng, r: usize, c: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| rng.random_range(-scale..=scale))
}

/// Parameters of a random LCS: A near identity, B of order 0.5, G, H of order 0.3 (so
/// F = GGᵀ + 0.1 I + H − Hᵀ), c uniform in ±1, and C (scale `coupling`), D and E (scale
/// 2·`coupling`). `coupling` sets how much the contact modes switch along a plan and how much
/// contact forces move the state: with 0.5 the NLP has many local minima (one per mode
/// sequence, as ε → 0), with about 0.1 a single one in practice ("well-posed").
pub fn random_params(dims: LcsDims, coupling: f64, rng: &mut ChaCha8Rng) -> LcsParams {
    let LcsDims { nx, nu, nl } = dims;
    let mut p = LcsParams::zeros(dims, 0.1, true);
    p.a = DMatrix::identity(nx, nx) + uniform(rng, nx, nx, 0.15);
    p.b = uniform(rng, nx, nu, 0.5);
    p.c = uniform(rng, nx, nl, coupling);
    p.d = uniform(rng, nx, 1, 0.1).column(0).into_owned();
    p.dd = uniform(rng, nl, nx, 2.0 * coupling);
    p.e = uniform(rng, nl, nu, 2.0 * coupling);
    p.g = uniform(rng, nl, nl, 0.5);
    p.h = uniform(rng, nl, nl, 0.3);
    p.lcp_c = uniform(rng, nl, 1, 1.0).column(0).into_owned();
    p
}

/// A random instance: random LCS (see [`random_params`]), random SPD cost, random x0 and reference, bounds ±`u_max`.
pub fn random_problem(
    dims: LcsDims,
    horizon: usize,
    u_max: f64,
    coupling: f64,
    seed: u64,
) -> (LcsParams, MpcProblem) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let params = random_params(dims, coupling, &mut rng);
    let LcsDims { nx, nu, .. } = dims;
    let spd = |rng: &mut ChaCha8Rng, n: usize, w: f64| {
        let m = uniform(rng, n, n, 1.0);
        (&m * m.transpose() / n as f64 + DMatrix::identity(n, n) * 0.5) * w
    };
    let cost = QuadCost {
        q: spd(&mut rng, nx, 1.0),
        r: spd(&mut rng, nu, 0.1),
        q_f: spd(&mut rng, nx, 2.0),
        x_ref: uniform(&mut rng, nx, 1, 1.0).column(0).into_owned(),
    };
    let x0 = uniform(&mut rng, nx, 1, 1.0).column(0).into_owned();
    let p = MpcProblem::new(
        params.to_lcs(),
        cost,
        horizon,
        x0,
        DVector::from_element(nu, -u_max),
        DVector::from_element(nu, u_max),
        DEFAULT_EPS,
    )
    .expect("valid random instance");
    (params, p)
}

/// The pusher's dimensions: x = [p_obj (2), α, p_tip1..3 (6)], u = Δp_tips (6), nλ = 5.
pub const PUSHER_DIMS: LcsDims = LcsDims {
    nx: 9,
    nu: 6,
    nl: 5,
};

/// The fingertips' nominal contact radius around the object's centre (m): a 6 cm cube's
/// half-width plus a 1 cm fingertip radius.
const CONTACT_RADIUS: f64 = 0.04;

/// A planar object pushed by three point fingertips, as a learned contact model of such a
/// task (e.g. TriFinger's, docs/reference.md §6) might look: fingertips move by u;
/// contact j = 0..2 between fingertip j (at 0°, 120°, 240°) and the object has gap
/// m_jᵀ(p_tip_j + u_j − p_obj) − 0.04 and pushes the object along −m_j; contacts 3, 4 are
/// off-centre pushes of fingertips 0 and 1 that turn the object; then every entry gets
/// noise of `noise` relative scale (at least 0.01 absolute scale; learned-like imperfection).
pub fn pusher_params(noise: f64, seed: u64) -> LcsParams {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut p = LcsParams::zeros(PUSHER_DIMS, 0.1, true);
    p.a = DMatrix::identity(9, 9);
    for j in 0..6 {
        p.b[(3 + j, j)] = 1.0;
    }
    // Object displacement per unit force: F_jj ≈ 0.1 + g², so C ≈ 0.1 turns a penetration
    // into an equal displacement.
    let gain = 0.1;
    for j in 0..3 {
        let th = 2.0 * std::f64::consts::PI * j as f64 / 3.0;
        let m = [th.cos(), th.sin()];
        for (a, &ma) in m.iter().enumerate() {
            p.dd[(j, 3 + 2 * j + a)] = ma;
            p.dd[(j, a)] = -ma;
            p.e[(j, 2 * j + a)] = ma;
            p.c[(a, j)] = -gain * ma;
            // the fingertip is pushed back a little
            p.c[(3 + 2 * j + a, j)] = 0.3 * gain * ma;
        }
        p.lcp_c[j] = -CONTACT_RADIUS;
    }
    // Contacts 3, 4: fingertips 0 and 1 pressing off-centre (gap measured along the same
    // normal, 2 mm farther in), which turns the object about its yaw axis.
    for j in 3..5 {
        let tip = j - 3;
        let th = 2.0 * std::f64::consts::PI * tip as f64 / 3.0;
        let m = [th.cos(), th.sin()];
        for (a, &ma) in m.iter().enumerate() {
            p.dd[(j, 3 + 2 * tip + a)] = ma;
            p.dd[(j, a)] = -ma;
            p.e[(j, 2 * tip + a)] = ma;
            p.c[(a, j)] = -0.3 * gain * ma;
        }
        p.c[(2, j)] = if tip == 0 { 2.0 * gain } else { -2.0 * gain };
        p.lcp_c[j] = -(CONTACT_RADIUS - 0.002) + rng.random_range(-0.001..=0.001);
    }
    p.g = uniform(&mut rng, 5, 5, 0.1);
    p.h = uniform(&mut rng, 5, 5, 0.05);
    let mut th = p.theta();
    for v in th.iter_mut() {
        *v += noise * rng.random_range(-1.0..=1.0) * v.abs().max(0.01);
    }
    p.set_theta(&th).expect("same length");
    p
}

/// An initial state of the pusher: the object near the origin (±5 mm, ±0.025 rad), the
/// fingertips on the contact ring with some gap.
pub fn pusher_initial_state(rng: &mut ChaCha8Rng) -> DVector<f64> {
    let mut x = DVector::zeros(9);
    x[0] = rng.random_range(-0.005..=0.005);
    x[1] = rng.random_range(-0.005..=0.005);
    x[2] = rng.random_range(-0.025..=0.025);
    for j in 0..3 {
        let th = 2.0 * std::f64::consts::PI * j as f64 / 3.0;
        let r = CONTACT_RADIUS + rng.random_range(0.0..=0.01);
        x[3 + 2 * j] = x[0] + r * th.cos();
        x[4 + 2 * j] = x[1] + r * th.sin();
    }
    x
}

/// The pusher's MPC problem with the caller's cost, horizon H and ±0.015 input bounds at x0.
pub fn pusher_problem(
    params: &LcsParams,
    x0: DVector<f64>,
    cost: QuadCost,
    horizon: usize,
) -> MpcProblem {
    MpcProblem::new(
        params.to_lcs(),
        cost,
        horizon,
        x0,
        DVector::from_element(6, -0.015),
        DVector::from_element(6, 0.015),
        DEFAULT_EPS,
    )
    .expect("valid pusher instance")
}
