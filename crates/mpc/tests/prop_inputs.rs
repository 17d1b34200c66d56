//! Property-based tests of `MpcProblem::new`'s input checks (issue 16, item 9): random
//! dimensions (consistent or not), values (NaN, ±inf, huge), horizons and bounds never panic,
//! and either build a problem whose every input is well formed or fail with a named error.

use lcs::Lcs;
use mpc::problem::{MpcProblem, QuadCost, MAX_HORIZON};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// A number, now and then one that breaks arithmetic.
fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -10.0..10.0f64,
        1 => prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e308, -1e308, 0.0]),
    ]
}

/// A dimension that is `n`, or now and then off by one.
fn near(n: usize) -> impl Strategy<Value = usize> {
    prop_oneof![6 => Just(n), 1 => Just(n + 1), 1 => Just(n.saturating_sub(1))]
}

fn matrix(r: usize, c: usize) -> impl Strategy<Value = DMatrix<f64>> {
    (near(r), near(c)).prop_flat_map(|(r, c)| {
        prop::collection::vec(value(), r * c).prop_map(move |v| DMatrix::from_vec(r, c, v))
    })
}

fn vector(n: usize) -> impl Strategy<Value = DVector<f64>> {
    near(n).prop_flat_map(|n| prop::collection::vec(value(), n).prop_map(DVector::from_vec))
}

/// A symmetric matrix (or, now and then, not), possibly of the wrong size.
fn weight(n: usize) -> impl Strategy<Value = DMatrix<f64>> {
    (matrix(n, n), any::<bool>()).prop_map(|(m, sym)| {
        if sym && m.is_square() {
            (&m + m.transpose()) * 0.5
        } else {
            m
        }
    })
}

fn horizon() -> impl Strategy<Value = usize> {
    prop_oneof![
        6 => 0usize..20,
        1 => prop::sample::select(vec![MAX_HORIZON, MAX_HORIZON + 1, usize::MAX]),
    ]
}

type Parts = (
    Lcs,
    QuadCost,
    usize,
    DVector<f64>,
    DVector<f64>,
    DVector<f64>,
    f64,
);

fn problem() -> impl Strategy<Value = Parts> {
    (0usize..4, 0usize..3, 0usize..3).prop_flat_map(|(nx, nu, nl)| {
        let lcs = (
            (matrix(nx, nx), matrix(nx, nu), matrix(nx, nl), vector(nx)),
            (matrix(nl, nx), matrix(nl, nu), matrix(nl, nl), vector(nl)),
        )
            .prop_map(|((a, b, c, d), (dd, e, f, lcp_c))| Lcs {
                a,
                b,
                c,
                d,
                dd,
                e,
                f,
                lcp_c,
            });
        let cost = (weight(nx), weight(nu), weight(nx), vector(nx))
            .prop_map(|(q, r, q_f, x_ref)| QuadCost { q, r, q_f, x_ref });
        let bounds = (vector(nu), vector(nu)).prop_map(|(lo, hi)| {
            // Mostly ordered bounds, so that later checks are reached.
            if lo.len() == hi.len() {
                (lo.zip_map(&hi, |a, b| a.min(b) - 1.0), hi)
            } else {
                (lo, hi)
            }
        });
        (lcs, cost, horizon(), vector(nx), bounds, value())
            .prop_map(|(lcs, cost, h, x0, (lo, hi), eps)| (lcs, cost, h, x0, lo, hi, eps.abs()))
    })
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 256,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_problems_build_or_fail_with_a_named_error(p in problem()) {
        let (lcs, cost, h, x0, lo, hi, eps) = p;
        match MpcProblem::new(lcs, cost, h, x0, lo, hi, eps) {
            Ok(p) => {
                let (nx, nu, nl) = (p.nx(), p.nu(), p.nl());
                prop_assert!(nx > 0 && nu > 0 && nl > 0);
                prop_assert!((1..=MAX_HORIZON).contains(&p.horizon));
                prop_assert!(p.eps.is_finite() && p.eps > 0.0);
                prop_assert!(p.x0.iter().all(|v| v.is_finite()) && p.x0.len() == nx);
                prop_assert!(p.lcs.validate().is_ok());
                prop_assert!((0..nu).all(|i| p.u_lo[i] < p.u_hi[i]));
                // The objective at the zero trajectory is a number.
                let x = vec![DVector::zeros(nx); p.horizon + 1];
                let u = vec![DVector::zeros(nu); p.horizon];
                prop_assert!(!p.objective(&x, &u).is_nan());
            }
            Err(e) => {
                let m = e.to_string();
                prop_assert!(m.starts_with("invalid LCS") || m.starts_with("invalid MPC problem"), "{}", m);
            }
        }
    }
}

#[test]
fn a_huge_horizon_is_refused_before_any_allocation() {
    let n = |k| DMatrix::<f64>::identity(k, k);
    let lcs = Lcs {
        a: n(2),
        b: DMatrix::zeros(2, 1),
        c: DMatrix::zeros(2, 1),
        d: DVector::zeros(2),
        dd: DMatrix::zeros(1, 2),
        e: DMatrix::zeros(1, 1),
        f: n(1),
        lcp_c: DVector::zeros(1),
    };
    let cost = QuadCost {
        q: n(2),
        r: n(1),
        q_f: n(2),
        x_ref: DVector::zeros(2),
    };
    let lo = DVector::from_element(1, -1.0);
    let hi = DVector::from_element(1, 1.0);
    let e = MpcProblem::new(lcs, cost, usize::MAX, DVector::zeros(2), lo, hi, 1e-5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("horizon"), "{e}");
}
