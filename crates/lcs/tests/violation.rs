//! The violation-based loss (eq. 2): inner QPs against Clarabel, the envelope-theorem
//! gradient against central finite differences, convexity detection, determinism.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use lcs::{
    inner_qp, inner_solution, violation_loss, violation_loss_and_grad, Dataset, LcsDims, LcsError,
    LcsParams, VioConfig,
};
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_data(dims: LcsDims, n: usize, scale: f64, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut d = Dataset::empty(dims.nx, dims.nu);
    for _ in 0..n {
        let x: Vec<f64> = (0..dims.nx)
            .map(|_| rng.random_range(-scale..scale))
            .collect();
        let u: Vec<f64> = (0..dims.nu)
            .map(|_| rng.random_range(-scale..scale))
            .collect();
        let xn: Vec<f64> = (0..dims.nx)
            .map(|_| rng.random_range(-scale..scale))
            .collect();
        d.push(&x, &u, &xn).unwrap();
    }
    d
}

/// min ½zᵀQz + gᵀz + k over z >= 0 by Clarabel's interior point method, on the
/// diagonally scaled problem z = S y, S = diag(Q_ii^{-1/2}) (unit-diagonal Hessian: Q's
/// entries span 1/(ξγ) = 1000 down to CᵀC).
fn clarabel_objective(q: &nalgebra::DMatrix<f64>, g: &DVector<f64>, k: f64) -> f64 {
    let n = g.len();
    let sc: Vec<f64> = (0..n).map(|i| 1.0 / q[(i, i)].sqrt()).collect();
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| sc[i] * q[(i, j)] * sc[j]).collect())
        .collect();
    let gs: Vec<f64> = (0..n).map(|i| sc[i] * g[i]).collect();
    let p = CscMatrix::from(&rows).to_triu();
    let neg_i: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| if i == j { -1.0 } else { 0.0 }).collect())
        .collect();
    let a = CscMatrix::from(&neg_i);
    let b = vec![0.0; n];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .max_iter(200)
        .build()
        .unwrap();
    let cones = [NonnegativeConeT(n)];
    let mut s = DefaultSolver::new(&p, &gs, &a, &b, &cones, settings).unwrap();
    s.solve();
    assert!(
        matches!(s.solution.status, SolverStatus::Solved),
        "{:?}",
        s.solution.status
    );
    if std::env::var("CLARABEL_DEBUG").is_ok() {
        eprintln!(
            "status {:?} iters {} x {:?}",
            s.solution.status, s.solution.iterations, s.solution.x
        );
    }
    // The objective at Clarabel's point (projected onto z >= 0, a feasible point), evaluated
    // directly: Clarabel's obj_val loses digits when k nearly cancels it.
    let z = DVector::from_iterator(n, (0..n).map(|i| (sc[i] * s.solution.x[i]).max(0.0)));
    0.5 * z.dot(&(q * &z)) + g.dot(&z) + k
}

#[test]
fn inner_qp_agrees_with_clarabel() {
    let cfg = VioConfig::default();
    let mut worst: f64 = 0.0;
    let mut active_mix = 0;
    for (case, (nx, nu, nl, pscale, dscale)) in [
        (3, 2, 2, 1.0, 1.0),
        (9, 6, 5, 0.5, 1.0),
        (9, 6, 5, 0.001, 0.1),
        (4, 1, 3, 2.0, 3.0),
        (2, 2, 7, 0.3, 1.0),
    ]
    .into_iter()
    .enumerate()
    {
        let dims = LcsDims { nx, nu, nl };
        for rep in 0..20 {
            let seed = (case * 100 + rep) as u64;
            let lcs = LcsParams::random(dims, 0.1, true, pscale, seed).to_lcs();
            let data = random_data(dims, 1, dscale, seed + 7);
            let (x, u, xn) = (data.x(0), data.u(0), data.x_next(0));
            let sol = inner_solution(&lcs, x, u, xn, &cfg).unwrap();
            let (q, g, k) = inner_qp(&lcs, x, u, xn, &cfg).unwrap();
            let z =
                DVector::from_iterator(2 * nl, sol.lambda.iter().chain(sol.phi.iter()).copied());
            // The loss computed from residuals equals the QP objective at the minimiser.
            let obj = 0.5 * z.dot(&(&q * &z)) + g.dot(&z) + k;
            assert!((obj - sol.loss).abs() <= 1e-9 * (1.0 + obj.abs()));
            // KKT of the bound-constrained QP: z >= 0, w = Qz + g >= 0, z ⟂ w.
            let w = &q * &z + &g;
            let sc = 1.0 + g.amax();
            assert!(z.min() >= 0.0);
            assert!(w.min() >= -1e-10 * sc, "w = {w}");
            assert!(z.dot(&w).abs() <= 1e-10 * sc * (1.0 + z.amax()));
            if std::env::var("CLARABEL_DEBUG").is_ok() {
                eprintln!("ours z {z}");
            }
            // The KKT conditions of the QP are LCP(Q, g): Lemke's method finds the same z.
            let lemke = lcs::solve_lcp(&q, &g).unwrap();
            assert!((&lemke.z - &z).amax() <= 1e-8 * (1.0 + z.amax()));
            let reference = clarabel_objective(&q, &g, k);
            let rel = (reference - sol.loss).abs() / reference.abs().max(1e-300);
            assert!(
                rel <= 1e-7,
                "case {case} rep {rep}: ours {} clarabel {reference} rel {rel:e}",
                sol.loss
            );
            // Ours is the exact minimiser: never above an interior point method's feasible point.
            assert!(sol.loss <= reference + 1e-12 * reference.abs());
            worst = worst.max(rel);
            let n_pos = z.iter().filter(|&&v| v > 0.0).count();
            if n_pos > 0 && n_pos < 2 * nl {
                active_mix += 1;
            }
        }
    }
    // The instances exercise mixed active sets, not only z = 0 or an interior minimiser.
    assert!(active_mix >= 50, "{active_mix}");
    eprintln!("worst relative objective difference to Clarabel: {worst:e}");
}

fn check_gradient(dims: LcsDims, learn_c: bool, pscale: f64, seed: u64) {
    let cfg = VioConfig::default();
    let p = LcsParams::random(dims, 0.1, learn_c, pscale, seed);
    let data = random_data(dims, 25, 1.0, seed + 1);
    let (_, grad) = violation_loss_and_grad(&p, &data, &cfg).unwrap();
    let theta = p.theta();
    assert_eq!(grad.len(), theta.len());
    let gmax = grad.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut worst: f64 = 0.0;
    for k in 0..theta.len() {
        let h = 1e-6 * (1.0 + theta[k].abs());
        let eval = |t: f64| {
            let mut th = theta.clone();
            th[k] = t;
            let mut q = p.clone();
            q.set_theta(&th).unwrap();
            violation_loss(&q.to_lcs(), &data, &cfg).unwrap()
        };
        let fd = (eval(theta[k] + h) - eval(theta[k] - h)) / (2.0 * h);
        // Relative to the entry itself, floored at 1e-3 of the largest entry (an entry that is
        // zero up to rounding has no meaningful relative error).
        let rel = (fd - grad[k]).abs() / fd.abs().max(grad[k].abs()).max(1e-3 * gmax);
        worst = worst.max(rel);
        assert!(
            rel <= 1e-5,
            "Θ[{k}]: analytic {} finite difference {fd} (rel {rel:e})",
            grad[k]
        );
    }
    eprintln!("learn_c={learn_c} scale={pscale}: worst relative gradient error {worst:e}");
}

#[test]
fn gradient_matches_central_differences() {
    let small = LcsDims {
        nx: 4,
        nu: 2,
        nl: 3,
    };
    let baseline = LcsDims {
        nx: 9,
        nu: 6,
        nl: 5,
    };
    check_gradient(small, false, 0.5, 3);
    check_gradient(small, true, 1.0, 4);
    check_gradient(small, true, 0.001, 5);
    check_gradient(baseline, false, 0.3, 6);
    check_gradient(baseline, true, 0.001, 7);
}

#[test]
fn loss_is_zero_on_the_models_own_transitions() {
    let dims = LcsDims {
        nx: 5,
        nu: 2,
        nl: 4,
    };
    let lcs = LcsParams::random(dims, 0.1, true, 1.0, 8).to_lcs();
    let inputs = random_data(dims, 50, 1.0, 9);
    let mut data = Dataset::empty(dims.nx, dims.nu);
    let mut contacts = 0;
    for k in 0..inputs.len() {
        let (x, u) = (
            DVector::from_column_slice(inputs.x(k)),
            DVector::from_column_slice(inputs.u(k)),
        );
        let (xn, lam) = lcs.predict(&x, &u).unwrap();
        contacts += lam.iter().filter(|&&l| l > 0.0).count();
        data.push(x.as_slice(), u.as_slice(), xn.as_slice())
            .unwrap();
    }
    assert!(contacts > 20);
    let l = violation_loss(&lcs, &data, &VioConfig::default()).unwrap();
    assert!(l.abs() < 1e-18, "{l}");
}

#[test]
fn non_convex_inner_problem_is_reported() {
    let dims = LcsDims {
        nx: 2,
        nu: 1,
        nl: 2,
    };
    // s = 0.01 gives σ_min(F + Fᵀ) ≈ 0.02 < γ = 0.1 for tiny G.
    let p = LcsParams::random(dims, 0.01, false, 0.001, 1);
    let data = random_data(dims, 3, 1.0, 2);
    let err = violation_loss_and_grad(&p, &data, &VioConfig::default()).unwrap_err();
    assert!(matches!(err, LcsError::NotConvex(_)));
    let msg = err.to_string();
    assert!(
        msg.contains("σ_min(F + Fᵀ)") && msg.contains("non-convex"),
        "{msg}"
    );
    // A smaller γ is fine.
    let cfg = VioConfig {
        gamma: 0.01,
        ..Default::default()
    };
    violation_loss_and_grad(&p, &data, &cfg).unwrap();
}

#[test]
fn result_does_not_depend_on_thread_count() {
    let dims = LcsDims {
        nx: 9,
        nu: 6,
        nl: 5,
    };
    let p = LcsParams::random(dims, 0.1, false, 0.5, 12);
    let data = random_data(dims, 1000, 1.0, 13);
    let cfg = VioConfig::default();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| violation_loss_and_grad(&p, &data, &cfg).unwrap())
    };
    let (l1, g1) = run(1);
    let (l3, g3) = run(3);
    assert_eq!(l1.to_bits(), l3.to_bits());
    assert!(g1.iter().zip(&g3).all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn bad_batches_are_errors() {
    let dims = LcsDims {
        nx: 3,
        nu: 2,
        nl: 2,
    };
    let p = LcsParams::random(dims, 0.1, false, 0.5, 1);
    let cfg = VioConfig::default();
    let wrong = random_data(
        LcsDims {
            nx: 4,
            nu: 2,
            nl: 2,
        },
        5,
        1.0,
        1,
    );
    let e = violation_loss_and_grad(&p, &wrong, &cfg).unwrap_err();
    assert!(e.to_string().contains("data have nx = 4"), "{e}");
    let e = violation_loss_and_grad(&p, &Dataset::empty(3, 2), &cfg).unwrap_err();
    assert!(e.to_string().contains("no transitions"), "{e}");
    let bad_cfg = VioConfig {
        xi: -1.0,
        ..Default::default()
    };
    let e = violation_loss_and_grad(&p, &random_data(dims, 2, 1.0, 1), &bad_cfg).unwrap_err();
    assert!(
        e.to_string()
            .contains("vio.xi = -1: must be a finite number in (0, "),
        "{e}"
    );
}

#[test]
fn config_parses_from_toml_like_json_with_defaults_and_rejects_unknown_fields() {
    let c: VioConfig = serde_json::from_str(r#"{"xi": 0.05}"#).unwrap();
    assert_eq!(c.xi, 0.05);
    assert_eq!(c.gamma, 0.1);
    assert_eq!(c.batch_size, 100);
    let e = serde_json::from_str::<VioConfig>(r#"{"gama": 0.05}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
}
