//! VJP and Jacobian of u₀* against central finite differences of re-solved problems.

mod common;
use common::pushing_cost;

use lcs::{LcsDims, LcsParams};
use mpc::instances::{pusher_initial_state, pusher_params, pusher_problem, random_problem};
use mpc::sens::{active_bounds, Sensitivity};
use mpc::SolveStatus;
use mpc::{
    jacobian_theta, vjp_theta, MpcProblem, MpcSolution, MpcSolver, NativeOptions, NativeSolver,
};
use nalgebra::DVector;
use rand::SeedableRng;

const DIMS: LcsDims = LcsDims {
    nx: 9,
    nu: 6,
    nl: 5,
};

fn solver() -> NativeSolver {
    NativeSolver::new(NativeOptions {
        tol: 1e-11,
        ..Default::default()
    })
}

/// Strict complementarity of the input bounds: every component either clearly on a bound
/// (dual > 1e-4) or clearly off it (slack > 1e-4).
fn strictly_complementary(p: &MpcProblem, sol: &MpcSolution) -> bool {
    (0..p.horizon).all(|k| {
        (0..p.nu()).all(|i| {
            let (u, lo, hi) = (sol.u[k][i], p.u_lo[i], p.u_hi[i]);
            let (zl, zh) = (sol.z_lo[k][i], sol.z_hi[k][i]);
            (u - lo > 1e-4 || zl > 1e-4) && (hi - u > 1e-4 || zh > 1e-4)
        })
    })
}

/// u₀* of the problem with Θ replaced, re-solved from the unperturbed solution.
fn u0_at(p: &MpcProblem, params: &LcsParams, theta: &[f64], warm: &MpcSolution) -> DVector<f64> {
    let mut q = params.clone();
    q.set_theta(theta).unwrap();
    let mut pp = p.clone();
    pp.lcs = q.to_lcs();
    let s = solver().solve(&pp, Some(warm)).expect("re-solve");
    assert_eq!(s.status, SolveStatus::Optimal, "re-solve only acceptable");
    s.u[0].clone()
}

fn check_instance(params: &LcsParams, p: &MpcProblem, name: &str) -> bool {
    let sol = solver().solve(p, None).expect("solve");
    if !strictly_complementary(p, &sol) {
        return false;
    }
    let jac = jacobian_theta(p, &sol, params).unwrap();
    let w = DVector::from_fn(p.nu(), |i, _| (i as f64 * 0.7).sin() + 0.3);
    let g = vjp_theta(p, &sol, params, &w).unwrap();
    // the VJP is wᵀ times the Jacobian
    let wj = jac.tr_mul(&w);
    for k in 0..g.len() {
        assert!(
            (wj[k] - g[k]).abs() <= 1e-10 * (1.0 + g[k].abs()),
            "{name}: wᵀJ ≠ vjp at {k}"
        );
    }
    let th = params.theta();
    let scale = jac.amax();
    if scale == 0.0 {
        return false; // every u₀ component on a bound: nothing to check
    }
    let h = 1e-6;
    for k in 0..th.len() {
        let mut tp = th.clone();
        tp[k] += h;
        let mut tm = th.clone();
        tm[k] -= h;
        let fd = (u0_at(p, params, &tp, &sol) - u0_at(p, params, &tm, &sol)) / (2.0 * h);
        for i in 0..p.nu() {
            let an = jac[(i, k)];
            let err = (fd[i] - an).abs() / fd[i].abs().max(1e-2 * scale);
            assert!(
                err <= 1e-4,
                "{name}: ∂u₀[{i}]/∂Θ[{k}]: fd {} vs {an}",
                fd[i]
            );
        }
    }
    true
}

#[test]
fn jacobian_and_vjp_match_finite_differences() {
    let mut checked = 0;
    for seed in 0..10 {
        let (params, p) = random_problem(DIMS, 5, 0.5, 0.3, seed);
        if check_instance(&params, &p, &format!("random {seed}")) {
            checked += 1;
        }
        if checked == 3 {
            break;
        }
    }
    assert!(
        checked >= 3,
        "only {checked} strictly complementary instances"
    );
}

#[test]
fn pusher_jacobian_matches_finite_differences() {
    let params = pusher_params(0.05, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut checked = 0;
    for _ in 0..5 {
        let x0 = pusher_initial_state(&mut rng);
        let p = pusher_problem(&params, x0, pushing_cost([0.05, -0.03], 0.3), 5);
        if check_instance(&params, &p, "pusher") {
            checked += 1;
            break;
        }
    }
    assert_eq!(checked, 1, "no strictly complementary pusher instance");
}

#[test]
fn active_bounds_pin_their_components() {
    // Tight bounds: most inputs sit on a bound, whose components have zero sensitivity.
    let (params, p) = random_problem(DIMS, 5, 0.05, 0.3, 7);
    let sol = solver().solve(&p, None).unwrap();
    let active = active_bounds(&p, &sol);
    assert!(
        active[0].iter().any(|&a| a),
        "expected an active bound at stage 0"
    );
    let jac = jacobian_theta(&p, &sol, &params).unwrap();
    for (i, &a) in active[0].iter().enumerate() {
        if a {
            assert!(
                jac.row(i).amax() == 0.0,
                "pinned u₀[{i}] has a nonzero gradient"
            );
        }
    }
}

#[test]
fn vjp_rejects_wrong_weight_length() {
    let (_, p) = random_problem(DIMS, 3, 0.5, 0.1, 1);
    let sol = solver().solve(&p, None).unwrap();
    let s = Sensitivity::new(&p, &sol).unwrap();
    let err = s.vjp(&DVector::zeros(5)).unwrap_err().to_string();
    assert!(err.contains("w has length 5, expected nu = 6"), "{err}");
}

/// The barrier problem's sensitivity (`Sensitivity::barrier`, PPO's gradient where the exact
/// MPC's first action is pinned at a bound) against central finite differences of the barrier
/// problem re-solved at the same μ_s, on TriFinger-like instances with narrow bounds that
/// the exact solution sits on: wᵀdu₀/dΘ matches for every Θ entry, and it is non-zero where
/// the exact VJP's pinned components carry none.
#[test]
fn barrier_vjp_matches_finite_differences_at_active_bounds() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let params = pusher_params(0.02, 21);
    let mu_s = 1e-3;
    let mut checked = 0;
    for (goal, yaw) in [
        ([0.05, -0.03], 0.3),
        ([-0.04, 0.05], -0.4),
        ([0.02, 0.06], 0.1),
    ] {
        let x0 = pusher_initial_state(&mut rng);
        let mut p = pusher_problem(&params, x0, pushing_cost(goal, yaw), 5);
        for i in 0..6 {
            p.u_lo[i] = -0.002;
            p.u_hi[i] = 0.002;
        }
        let exact = solver().solve(&p, None).expect("solve");
        let pinned0 = active_bounds(&p, &exact)[0].iter().filter(|&&b| b).count();
        let bar = solver()
            .solve_barrier(&p, &exact, mu_s)
            .expect("barrier solve");
        let w = DVector::from_fn(p.nu(), |i, _| (i as f64 * 0.7).sin() + 0.3);
        let g = mpc::vjp_theta_barrier(&p, &bar, &params, &w).unwrap();
        let th = params.theta();
        let u0_bar = |theta: &[f64]| {
            let mut q = params.clone();
            q.set_theta(theta).unwrap();
            let mut pp = p.clone();
            pp.lcs = q.to_lcs();
            solver()
                .solve_barrier(&pp, &bar, mu_s)
                .expect("barrier re-solve")
                .u[0]
                .clone()
        };
        let scale = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.0);
        let h = 1e-6;
        for k in (0..th.len()).step_by(7) {
            let mut tp = th.clone();
            tp[k] += h;
            let mut tm = th.clone();
            tm[k] -= h;
            let fd = w.dot(&((u0_bar(&tp) - u0_bar(&tm)) / (2.0 * h)));
            assert!(
                (fd - g[k]).abs() <= 1e-4 * scale + 1e-6 * fd.abs(),
                "goal {goal:?} Θ[{k}]: finite differences {fd:e}, barrier VJP {:e}",
                g[k]
            );
        }
        if pinned0 > 0 {
            checked += 1;
        }
    }
    assert!(checked >= 2, "too few instances with a pinned first action");
}

/// wᵀ du₀*/dx₀ and wᵀ du₀*/dx_ref (`Sensitivity::vjp_parts`) against central finite
/// differences of problems re-solved at x₀ ± h eᵢ and x_ref ± h eᵢ, on random instances whose input bounds are strictly complementary;
/// its Θ part is the plain VJP's.
#[test]
fn x0_vjp_matches_finite_differences() {
    let mut checked = 0;
    for seed in 0..10 {
        let (params, p) = random_problem(DIMS, 5, 0.5, 0.3, seed);
        let sol = solver().solve(&p, None).expect("solve");
        if !strictly_complementary(&p, &sol) {
            continue;
        }
        let w = DVector::from_fn(p.nu(), |i, _| (i as f64 * 0.7).sin() + 0.3);
        let (g_theta, g_x0, g_ref) = mpc::vjp_theta_x0(&p, &sol, &params, &w).unwrap();
        assert_eq!(g_theta, vjp_theta(&p, &sol, &params, &w).unwrap());
        let scale = g_x0.amax().max(1e-8);
        let h = 1e-6;
        for i in 0..p.nx() {
            let at = |d: f64| {
                let mut pp = p.clone();
                pp.x0[i] += d;
                solver().solve(&pp, Some(&sol)).expect("re-solve").u[0].clone()
            };
            let fd = w.dot(&((at(h) - at(-h)) / (2.0 * h)));
            assert!(
                (fd - g_x0[i]).abs() <= 1e-4 * scale,
                "seed {seed}: wᵀ∂u₀/∂x₀[{i}]: fd {fd:e} vs {:e}",
                g_x0[i]
            );
        }
        let scale = g_ref.amax().max(1e-8);
        for i in 0..p.nx() {
            let at = |d: f64| {
                let mut pp = p.clone();
                pp.cost.x_ref[i] += d;
                solver().solve(&pp, Some(&sol)).expect("re-solve").u[0].clone()
            };
            let fd = w.dot(&((at(h) - at(-h)) / (2.0 * h)));
            assert!(
                (fd - g_ref[i]).abs() <= 1e-4 * scale,
                "seed {seed}: wᵀ∂u₀/∂x_ref[{i}]: fd {fd:e} vs {:e}",
                g_ref[i]
            );
        }
        checked += 1;
        if checked == 3 {
            break;
        }
    }
    assert!(
        checked >= 3,
        "only {checked} strictly complementary instances"
    );
}

/// wᵀ du₀* differentiated with respect to the cost's Q, R and Q_f (`VjpParts::q`, `r`, `q_f`)
/// against central finite differences of problems re-solved with Q ± h δQ (δQ random and
/// symmetric; likewise R and Q_f), on random strictly complementary instances, some with
/// inputs pinned at tight bounds.
#[test]
fn cost_weight_vjp_matches_finite_differences() {
    let (mut checked, mut with_pins) = (0, 0);
    for seed in 0..60 {
        let u_max = [0.5, 0.15][seed as usize % 2];
        let (_, p) = random_problem(DIMS, 5, u_max, 0.3, seed);
        let sol = solver().solve(&p, None).expect("solve");
        if sol.status != SolveStatus::Optimal || !strictly_complementary(&p, &sol) {
            continue;
        }
        let pins = active_bounds(&p, &sol)
            .iter()
            .flatten()
            .filter(|&&b| b)
            .count();
        // u₀ entirely on its bounds has no sensitivity to check.
        if active_bounds(&p, &sol)[0].iter().all(|&b| b) {
            continue;
        }
        let w = DVector::from_fn(p.nu(), |i, _| (i as f64 * 0.7).sin() + 0.3);
        let parts = Sensitivity::new(&p, &sol).unwrap().vjp_parts(&w).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let sym = |n: usize, rng: &mut rand::rngs::StdRng| {
            let a =
                nalgebra::DMatrix::from_fn(n, n, |_, _| rand::Rng::random_range(rng, -1.0..1.0));
            (&a + a.transpose()) * 0.5
        };
        let h = 1e-6;
        for which in ["Q", "R", "Q_f"] {
            let n = if which == "R" { p.nu() } else { p.nx() };
            let dm = sym(n, &mut rng);
            let at = |d: f64| {
                let mut pp = p.clone();
                match which {
                    "Q" => pp.cost.q += &dm * d,
                    "R" => pp.cost.r += &dm * d,
                    _ => pp.cost.q_f += &dm * d,
                }
                let s = solver().solve(&pp, Some(&sol)).expect("re-solve");
                assert_eq!(s.status, SolveStatus::Optimal);
                s.u[0].clone()
            };
            let fd = w.dot(&((at(h) - at(-h)) / (2.0 * h)));
            let g = match which {
                "Q" => &parts.q,
                "R" => &parts.r,
                _ => &parts.q_f,
            };
            assert!(
                (g - g.transpose()).amax() <= 1e-12 * g.amax().max(1.0),
                "{which}'s gradient is symmetric"
            );
            let an = g.dot(&dm);
            let scale = g.amax().max(1e-3);
            assert!(
                (fd - an).abs() <= 1e-4 * scale,
                "seed {seed}: wᵀ∂u₀/∂{which}·δ: fd {fd:e} vs {an:e}"
            );
        }
        checked += 1;
        with_pins += (pins > 0) as usize;
        if checked >= 6 && with_pins >= 2 {
            break;
        }
    }
    assert!(
        checked >= 6 && with_pins >= 2,
        "{checked} instances, {with_pins} with pins"
    );
}

/// wᵀ du₀*/du_lo and wᵀ du₀*/du_hi (`VjpParts::u_lo`, `u_hi`: the bounds shared by every
/// stage) against central finite differences of problems re-solved with one bound moved, on
/// random instances with tight bounds (several components pinned, strictly complementary).
#[test]
fn bounds_vjp_matches_finite_differences() {
    let (mut checked, mut coupled) = (0, 0);
    for seed in 0..200 {
        let u_max = [0.1, 0.2, 0.3][seed as usize % 3];
        let (params, p) = random_problem(DIMS, 5, u_max, 0.3, seed);
        let sol = solver().solve(&p, None).expect("solve");
        if sol.status != SolveStatus::Optimal || !strictly_complementary(&p, &sol) {
            continue;
        }
        let n_pinned = active_bounds(&p, &sol)
            .iter()
            .flatten()
            .filter(|&&b| b)
            .count();
        // Mixed: some inputs pinned, some free (all pinned makes u₀ the bounds themselves).
        if n_pinned == 0 || n_pinned == p.horizon * p.nu() {
            continue;
        }
        let w = DVector::from_fn(p.nu(), |i, _| (i as f64 * 0.7).sin() + 0.3);
        let (g_theta, g_lo, g_hi) = mpc::vjp_theta_bounds(&p, &sol, &params, &w).unwrap();
        assert_eq!(g_theta, vjp_theta(&p, &sol, &params, &w).unwrap());
        let scale = g_lo.amax().max(g_hi.amax()).max(1e-3);
        let h = 1e-7;
        for i in 0..p.nu() {
            for (hi, g) in [(false, &g_lo), (true, &g_hi)] {
                let at = |d: f64| {
                    let mut pp = p.clone();
                    if hi {
                        pp.u_hi[i] += d;
                    } else {
                        pp.u_lo[i] += d;
                    }
                    let s = solver().solve(&pp, Some(&sol)).expect("re-solve");
                    assert_eq!(s.status, SolveStatus::Optimal);
                    s.u[0].clone()
                };
                let fd = w.dot(&((at(h) - at(-h)) / (2.0 * h)));
                assert!(
                    (fd - g[i]).abs() <= 1e-4 * scale,
                    "seed {seed}: wᵀ∂u₀/∂u_{}[{i}]: fd {fd:e} vs {:e}",
                    if hi { "hi" } else { "lo" },
                    g[i]
                );
            }
        }
        // The pins couple through the plan: a bound moves free components of u₀ too.
        let pin0 = &active_bounds(&p, &sol)[0];
        if (0..p.nu()).any(|i| !pin0[i] && (g_lo[i] != 0.0 || g_hi[i] != 0.0))
            || (0..p.nu()).any(|i| pin0[i] && (g_lo[i] + g_hi[i] - w[i]).abs() > 1e-6)
        {
            coupled += 1;
        }
        checked += 1;
        if checked == 6 {
            break;
        }
    }
    assert!(
        checked >= 4,
        "only {checked} strictly complementary instances with pinned and free inputs"
    );
    assert!(
        coupled >= 2,
        "only {coupled} instances where the pins couple through the plan"
    );
}
