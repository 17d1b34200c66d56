//! A native solver reuses its buffers from one solve to the next (`NativeSolver`'s workspace):
//! the solutions must be those of a new solver, bit for bit, whatever came before — another
//! model, another horizon, the barrier problem, the options.

mod common;
use common::pushing_cost;

use mpc::instances::{pusher_initial_state, pusher_params, pusher_problem};
use mpc::{MpcSolution, MpcSolver, NativeOptions, NativeSolver, WarmEntry};
use rand::SeedableRng;

fn options() -> Vec<NativeOptions> {
    let recentre = NativeOptions {
        mu_init_warm: 1e-3,
        warm_entry: WarmEntry::Recentre,
        ..NativeOptions::default()
    };
    vec![
        recentre.clone(),
        NativeOptions {
            corrector: true,
            ..recentre.clone()
        },
        NativeOptions {
            active_set: true,
            ..recentre.clone()
        },
        NativeOptions {
            active_set: true,
            active_set_backoff: true,
            ..recentre
        },
        NativeOptions {
            mu_init_warm: 0.1,
            warm_entry: WarmEntry::Path,
            ..NativeOptions::default()
        },
    ]
}

#[test]
fn reused_buffers_give_the_solutions_of_a_new_solver() {
    let models = [pusher_params(0.02, 4), pusher_params(0.05, 9)];
    for opts in options() {
        let mut reused = NativeSolver::new(opts.clone());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut checked = 0;
        // Closed loops that switch model and horizon between episodes, so that the kept
        // buffers last fitted another problem.
        for (episode, (model, horizon)) in [(0, 5), (1, 5), (0, 3), (1, 5)].into_iter().enumerate()
        {
            let params = &models[model];
            let (goal, yaw) = if episode % 2 == 0 {
                ([0.05, -0.03], 0.3)
            } else {
                ([-0.04, 0.05], -0.4)
            };
            let mut x = pusher_initial_state(&mut rng);
            let mut warm: Option<MpcSolution> = None;
            for step in 0..6 {
                let mut p = pusher_problem(params, x.clone(), pushing_cost(goal, yaw), horizon);
                for i in 0..6 {
                    let c = if i % 2 == 0 { 0.002 } else { -0.002 };
                    p.u_lo[i] = c - 0.004;
                    p.u_hi[i] = c + 0.004;
                }
                let w = warm.as_ref().map(|w| w.shifted());
                let a = reused.solve(&p, w.as_ref());
                let b = NativeSolver::new(opts.clone()).solve(&p, w.as_ref());
                let sol = match (a, b) {
                    (Ok(a), Ok(b)) => {
                        assert!(a == b, "episode {episode} step {step}: solutions differ");
                        a
                    }
                    (a, b) => panic!("episode {episode} step {step}: {a:?} against {b:?}"),
                };
                if step == 2 {
                    // The barrier problem through the same buffers (PPO's re-solves).
                    let a = reused.solve_barrier(&p, &sol, 1e-4);
                    let b = NativeSolver::new(opts.clone()).solve_barrier(&p, &sol, 1e-4);
                    match (a, b) {
                        (Ok(a), Ok(b)) => assert!(a == b, "barrier solutions differ"),
                        (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
                        (a, b) => panic!("barrier: {a:?} against {b:?}"),
                    }
                }
                let q = p.lcs.lcp_offset(&x, &sol.u[0]);
                let (lam, _) = mpc::native::central_lcp(&p.lcs.f, &q, 1e-12);
                x = p.lcs.step_with(&x, &sol.u[0], &lam);
                warm = Some(sol);
                checked += 1;
            }
        }
        assert_eq!(checked, 24);
    }
}
