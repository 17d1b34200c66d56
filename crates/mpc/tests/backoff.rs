//! The active set's backoff (`NativeOptions::active_set_backoff`): once the active-set
//! iteration fails on n warm starts in a row, the next 2^n − 1 skip it and go to the interior
//! point directly, as the warm start's `ActiveSetRecord` says. Each solve is one of the two
//! solvers' own (the active set's where it is tried, the interior point's where it is
//! skipped), a KKT point, and depends on its warm start alone.

mod common;
use common::pushing_cost;

use mpc::instances::{pusher_initial_state, pusher_params, pusher_problem};
use mpc::{
    ActiveSetRecord, MpcProblem, MpcSolution, MpcSolver, NativeOptions, NativeSolver, WarmEntry,
    ACTIVE_SET_MAX_BACKOFF,
};
use nalgebra::DMatrix;
use rand::SeedableRng;

fn options(active_set: bool, backoff: bool) -> NativeOptions {
    NativeOptions {
        mu_init_warm: 1e-3,
        warm_entry: WarmEntry::Recentre,
        active_set,
        active_set_backoff: backoff,
        ..NativeOptions::default()
    }
}

/// Closed loops of the pusher with ‖u‖² nearly free (R × 0.001, plans almost linear in u, as on
/// `cube-jp`, where the active set's held set keeps changing) in narrow, off-centre bounds.
fn problems(goal: [f64; 2], yaw: f64) -> impl Fn(&nalgebra::DVector<f64>) -> MpcProblem {
    let params = pusher_params(0.02, 4);
    move |x: &nalgebra::DVector<f64>| {
        let mut cost = pushing_cost(goal, yaw);
        cost.r = DMatrix::identity(6, 6) * 0.2;
        let mut p = pusher_problem(&params, x.clone(), cost, 5);
        for i in 0..6 {
            let c = if i % 2 == 0 { 0.004 } else { -0.004 };
            p.u_lo[i] = c - 0.006;
            p.u_hi[i] = c + 0.006;
        }
        p
    }
}

fn same_plan(a: &MpcSolution, b: &MpcSolution) -> bool {
    a.u == b.u && a.x == b.x && a.iterations == b.iterations && a.restarts == b.restarts
}

#[test]
fn a_failed_active_set_is_skipped_on_the_next_warm_starts() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut backoff = NativeSolver::new(options(true, true));
    let mut plain_as = NativeSolver::new(options(true, false));
    let mut ipm = NativeSolver::new(options(false, false));
    let (mut failed, mut skipped, mut tried) = (0, 0, 0);
    for (goal, yaw) in [
        ([0.06, -0.04], 0.5),
        ([-0.05, 0.05], -0.6),
        ([0.0, 0.07], 0.3),
    ] {
        let mut x = pusher_initial_state(&mut rng);
        let make = problems(goal, yaw);
        let mut warm: Option<MpcSolution> = None;
        for _ in 0..15 {
            let p = make(&x);
            let w = warm.as_ref().map(|w| w.shifted());
            let sol = backoff.solve(&p, w.as_ref()).expect("backoff solve");
            assert!(sol.residuals.max() <= 1e-6, "residuals {:?}", sol.residuals);
            if let Some(w) = &w {
                let before = w.active_set;
                let after = sol.active_set;
                if before.skip > 0 {
                    // Skipped: the interior point's own solve from the same warm start.
                    skipped += 1;
                    let b = ipm.solve(&p, Some(w)).expect("interior point");
                    assert!(
                        same_plan(&sol, &b),
                        "a skipped solve is not the interior point's"
                    );
                    assert_eq!(
                        after,
                        ActiveSetRecord {
                            fails: before.fails,
                            skip: before.skip - 1
                        }
                    );
                } else {
                    // Tried: the active set's own solve (its fallback included).
                    tried += 1;
                    let b = plain_as.solve(&p, Some(w)).expect("active set");
                    assert!(same_plan(&sol, &b), "a tried solve is not the active set's");
                    if after != ActiveSetRecord::default() {
                        failed += 1;
                        let fails = (before.fails + 1).min(ACTIVE_SET_MAX_BACKOFF);
                        assert_eq!(
                            after,
                            ActiveSetRecord {
                                fails,
                                skip: (1 << fails) - 1
                            }
                        );
                    }
                }
            }
            let q = p.lcs.lcp_offset(&x, &sol.u[0]);
            let (lam, _) = mpc::native::central_lcp(&p.lcs.f, &q, 1e-12);
            x = p.lcs.step_with(&x, &sol.u[0], &lam);
            warm = Some(sol);
        }
    }
    eprintln!("{tried} tried, {failed} failed, {skipped} skipped");
    assert!(
        failed >= 2 && skipped >= 2 && tried > failed,
        "the loops exercised too little: {tried} tried, {failed} failed, {skipped} skipped"
    );
}

/// A solution saved before the record existed reads with an empty one.
#[test]
fn a_solution_without_a_record_reads_with_an_empty_one() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let x = pusher_initial_state(&mut rng);
    let p = problems([0.05, 0.0], 0.2)(&x);
    let mut sol = NativeSolver::new(options(true, true))
        .solve(&p, None)
        .expect("cold solve");
    sol.active_set = ActiveSetRecord { fails: 2, skip: 3 };
    let mut v = serde_json::to_value(&sol).unwrap();
    assert_eq!(v["active_set"]["skip"], 3);
    v.as_object_mut().unwrap().remove("active_set");
    let back: MpcSolution = serde_json::from_value(v).unwrap();
    assert_eq!(back.active_set, ActiveSetRecord::default());
}
