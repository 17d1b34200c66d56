//! Bad input gives clear errors.

use lcs::LcsDims;
use mpc::instances::random_problem;
use mpc::{MpcProblem, MpcSolver, NativeSolver};
use nalgebra::{DMatrix, DVector};

const DIMS: LcsDims = LcsDims {
    nx: 4,
    nu: 2,
    nl: 3,
};

fn base() -> MpcProblem {
    random_problem(DIMS, 3, 1.0, 0.1, 0).1
}

fn err_of(p: MpcProblem) -> String {
    let e1 = p.validate().unwrap_err().to_string();
    let e2 = NativeSolver::default()
        .solve(&p, None)
        .unwrap_err()
        .to_string();
    assert_eq!(e1, e2);
    #[cfg(feature = "ipopt")]
    {
        let e3 = mpc::ipopt::IpoptSolver::default()
            .solve(&p, None)
            .unwrap_err()
            .to_string();
        assert_eq!(e1, e3);
    }
    e1
}

#[test]
fn nan_in_lcs_is_rejected() {
    let mut p = base();
    p.lcs.c[(1, 2)] = f64::NAN;
    let e = err_of(p);
    assert!(
        e.contains("invalid LCS") && e.contains("C[1,2] = NaN"),
        "{e}"
    );
}

#[test]
fn inconsistent_dimensions_are_rejected() {
    let mut p = base();
    p.lcs.e = DMatrix::zeros(3, 3);
    let e = err_of(p);
    assert!(e.contains("E is 3x3, expected 3x2"), "{e}");
    let mut p = base();
    p.x0 = DVector::zeros(5);
    let e = err_of(p);
    assert!(e.contains("x0 has length 5, expected nx = 4"), "{e}");
    let mut p = base();
    p.cost.r = DMatrix::identity(3, 3);
    let e = err_of(p);
    assert!(e.contains("cost R is 3x3, expected 2x2"), "{e}");
}

#[test]
fn crossed_bounds_are_rejected() {
    let mut p = base();
    p.u_lo[1] = 0.5;
    p.u_hi[1] = -0.5;
    let e = err_of(p);
    assert!(
        e.contains("input bound 1: lower 0.5 is not below upper -0.5"),
        "{e}"
    );
}

#[test]
fn other_bad_parameters_are_rejected() {
    let mut p = base();
    p.eps = 0.0;
    assert!(err_of(p).contains("relaxation ε must be positive"));
    let mut p = base();
    p.horizon = 0;
    assert!(err_of(p).contains("horizon H = 0 must be in [1, 200]"));
    let mut p = base();
    p.u_hi[0] = f64::NAN;
    assert!(err_of(p).contains("u_hi[0] is NaN"));
}

#[test]
fn mismatched_warm_start_is_rejected() {
    let p = base();
    let sol = NativeSolver::default().solve(&p, None).unwrap();
    let mut q = p.clone();
    q.horizon = 4;
    let e = NativeSolver::default()
        .solve(&q, Some(&sol))
        .unwrap_err()
        .to_string();
    assert!(e.contains("u has 3 stages, expected 4"), "{e}");
}

#[test]
fn shifted_solution_is_a_good_warm_start() {
    let p = base();
    let mut s = NativeSolver::default();
    let sol = s.solve(&p, None).unwrap();
    let again = s.solve(&p, Some(&sol)).unwrap();
    assert!((&again.u[0] - &sol.u[0]).amax() < 1e-7);
    assert!(
        again.iterations < sol.iterations,
        "{} vs {}",
        again.iterations,
        sol.iterations
    );
    let sh = sol.shifted();
    assert_eq!(sh.u[0], sol.u[1]);
    assert_eq!(sh.u[2], sol.u[2]);
}

/// A horizon that shrinks by one step per control step (`shrink_horizon`): the planner's warm
/// start is the previous plan moved one stage earlier without its repeated last stage, and it
/// is used (the solver sees it and converges in fewer iterations than from cold); a horizon
/// that grows, or shrinks by more than one step, starts cold.
#[test]
fn shrinking_horizons_are_warm_started_from_the_cut_plan() {
    let mut p = random_problem(DIMS, 5, 1.0, 0.1, 0).1;
    let full = NativeSolver::default().solve(&p, None).unwrap();
    let cut = full.shifted_to(4);
    assert_eq!(cut.u.len(), 4);
    assert_eq!(cut.x.len(), 5);
    for k in 0..4 {
        assert_eq!(cut.u[k], full.u[k + 1]);
        assert_eq!(cut.lam[k], full.lam[k + 1]);
        assert_eq!(cut.z_hi[k], full.z_hi[k + 1]);
    }
    assert_eq!(cut.x[4], full.x[5]);
    // The same horizon: `shifted` exactly.
    let same = full.shifted_to(5);
    let sh = full.shifted();
    assert_eq!((same.u, same.x, same.nu), (sh.u, sh.x, sh.nu));

    let mut planner = mpc::Planner::new(Seen {
        inner: NativeSolver::default(),
        warm: Vec::new(),
    });
    // A closed loop on the model itself: each step starts where the last plan predicted.
    let mut problems = Vec::new();
    for h in [5, 4, 3, 2, 1, 1, 3, 1] {
        p.horizon = h;
        let plan = planner.plan(&p).unwrap();
        problems.push(p.clone());
        p.x0 = plan.solution.unwrap().x[1].clone();
    }
    let seen = &planner.solver.warm;
    assert_eq!(
        seen.iter().map(|w| w.map(|(h, _)| h)).collect::<Vec<_>>(),
        [
            None,
            Some(4),
            Some(3),
            Some(2),
            Some(1),
            Some(1),
            None,
            None
        ],
        "the warm starts' horizons"
    );
    // The cut plan is the tail of the previous optimum: a warm start that saves iterations
    // against a cold solve of the same problem.
    for k in 1..4 {
        let cold = NativeSolver::default().solve(&problems[k], None).unwrap();
        let warm = seen[k].unwrap().1;
        assert!(
            warm < cold.iterations,
            "step {k}: {warm} vs {} iterations",
            cold.iterations
        );
    }
}

/// The native solver, recording each solve's warm start: its horizon and the iterations
/// taken.
struct Seen {
    inner: NativeSolver,
    warm: Vec<Option<(usize, usize)>>,
}

impl MpcSolver for Seen {
    fn name(&self) -> &'static str {
        "seen"
    }
    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&mpc::MpcSolution>,
    ) -> Result<mpc::MpcSolution, mpc::MpcError> {
        let sol = self.inner.solve(p, warm)?;
        self.warm.push(warm.map(|w| (w.u.len(), sol.iterations)));
        Ok(sol)
    }
}

/// A solver that always fails, to exercise the planner's fallback.
struct Failing;

impl MpcSolver for Failing {
    fn name(&self) -> &'static str {
        "failing"
    }
    fn solve(
        &mut self,
        _p: &MpcProblem,
        _warm: Option<&mpc::MpcSolution>,
    ) -> Result<mpc::MpcSolution, mpc::MpcError> {
        Err(mpc::MpcError::NotConverged {
            solver: "failing",
            iterations: 0,
            reason: "always".into(),
            primal: f64::NAN,
            dual: f64::NAN,
        })
    }
}

#[test]
fn planner_warm_starts_and_falls_back_to_the_previous_plan() {
    let p = base();
    let mut planner = mpc::Planner::new(NativeSolver::default());
    let first = planner.plan(&p).unwrap();
    assert!(matches!(first.source, mpc::PlanSource::Solved));
    let second = planner.plan(&p).unwrap();
    assert!((&second.u0 - &first.u0).amax() < 1e-7);
    assert_eq!(planner.failures, 0);

    // A failing solver: no previous plan → an error; with one → the shifted plan, counted.
    let mut failing = mpc::Planner::new(Failing);
    assert!(failing.plan(&p).is_err());
    assert_eq!(failing.failures, 1);
    let sol = first.solution.unwrap();
    let mut mixed = mpc::Planner::new(Switch { ok: true });
    mixed.plan(&p).unwrap();
    mixed.solver.ok = false;
    let fb = mixed.plan(&p).unwrap();
    assert!(matches!(fb.source, mpc::PlanSource::Fallback(_)));
    assert_eq!(fb.u0, sol.u[1]);
    assert_eq!(mixed.failures, 1);
}

/// Native when `ok`, failing otherwise.
struct Switch {
    ok: bool,
}

impl MpcSolver for Switch {
    fn name(&self) -> &'static str {
        "switch"
    }
    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&mpc::MpcSolution>,
    ) -> Result<mpc::MpcSolution, mpc::MpcError> {
        if self.ok {
            NativeSolver::default().solve(p, warm)
        } else {
            Failing.solve(p, warm)
        }
    }
}

#[test]
fn solves_are_bit_for_bit_reproducible() {
    let (_, p) = random_problem(
        LcsDims {
            nx: 9,
            nu: 6,
            nl: 5,
        },
        5,
        0.5,
        0.3,
        4,
    );
    let a = NativeSolver::default().solve(&p, None).unwrap();
    let b = NativeSolver::default().solve(&p, None).unwrap();
    assert_eq!(a, b);
    let wa = NativeSolver::default()
        .solve(&p, Some(&a.shifted()))
        .unwrap();
    let wb = NativeSolver::default()
        .solve(&p, Some(&b.shifted()))
        .unwrap();
    assert_eq!(wa, wb);
}

/// Out-of-range native solver settings are refused before any work, naming the setting.
#[test]
fn bad_native_settings_are_rejected() {
    use mpc::NativeOptions;
    let p = base();
    for (opts, needle) in [
        (
            NativeOptions {
                tol: 0.0,
                ..Default::default()
            },
            "tol = 0",
        ),
        (
            NativeOptions {
                tol: f64::NAN,
                ..Default::default()
            },
            "tol = NaN",
        ),
        (
            NativeOptions {
                mu_init_warm: -1.0,
                ..Default::default()
            },
            "mu_init_warm = -1",
        ),
        (
            NativeOptions {
                max_iter: 0,
                ..Default::default()
            },
            "max_iter = 0",
        ),
        (
            NativeOptions {
                tol: 1e-6,
                acceptable_tol: 1e-8,
                ..Default::default()
            },
            "acceptable_tol = 0.00000001 is below mpc.native.tol",
        ),
    ] {
        let e = NativeSolver::new(opts)
            .solve(&p, None)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("invalid solver settings: "), "{e}");
        assert!(e.contains(needle), "{e} lacks {needle}");
    }
}
