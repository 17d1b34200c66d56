//! The PPO loss's gradient with respect to θ = [Θ, log σ] (eq. 8, through the MPC's VJP)
//! against central finite differences of the loss recomputed by re-solving every sample's
//! MPC, on a TriFinger-shaped LCS (nx = 9, nu = 6, nλ = 5) where strict complementarity of the
//! input bounds holds.

use learn::gaussian;
use learn::policy::Bounds;
use learn::ppo::{ppo_loss, MpcContext, Sample};
use mpc::instances::{pusher_initial_state, pusher_params};
use mpc::{MpcSolver, NativeOptions, NativeSolver};
use rand::{Rng, SeedableRng};

fn make_solver() -> Box<dyn MpcSolver> {
    Box::new(NativeSolver::new(NativeOptions {
        tol: 1e-11,
        ..Default::default()
    }))
}

/// The MPC of these tests: the paper's cost weights, H = 5, ε = 1e-5, the exact MPC's gradient.
fn context(bounds: &Bounds) -> MpcContext<'_> {
    MpcContext {
        weights: trifinger::CostWeights::default(),
        horizon: 5,
        eps: 1e-5,
        bounds,
        make_solver: &make_solver,
        grad_barrier: 0.0,
        grad_bounds: false,
        grad_cost: &[],
    }
}

/// Every input component at every stage either clearly inside its bounds or clearly on one.
fn strictly_complementary(p: &mpc::MpcProblem, sol: &mpc::MpcSolution) -> bool {
    (0..p.horizon).all(|k| {
        (0..p.nu()).all(|i| {
            let (u, lo, hi) = (sol.u[k][i], p.u_lo[i], p.u_hi[i]);
            (u - lo > 1e-4 || sol.z_lo[k][i] > 1e-4) && (hi - u > 1e-4 || sol.z_hi[k][i] > 1e-4)
        })
    })
}

/// A random start and goal whose cold MPC solution is strictly complementary, drawn again
/// until one is.
fn draw_solved(
    ctx: &MpcContext<'_>,
    lcs: &lcs::Lcs,
    horizon: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> (nalgebra::DVector<f64>, [f64; 3], mpc::MpcSolution) {
    loop {
        let x = pusher_initial_state(rng);
        let goal = [
            rng.random_range(-0.06..=0.06),
            rng.random_range(-0.06..=0.06),
            rng.random_range(-0.5..=0.5),
        ];
        let mut solver = make_solver();
        let (p, sol) = ctx
            .solve(solver.as_mut(), lcs, x.as_slice(), &goal, horizon, None)
            .unwrap();
        if strictly_complementary(&p, &sol) {
            return (x, goal, sol);
        }
    }
}

/// `n` samples of the policy at Θ (π_old = π_θ, warm re-solves from each sample's own
/// solution) at random strictly complementary states and goals, with random advantages.
fn on_policy_samples(
    ctx: &MpcContext<'_>,
    lcs: &lcs::Lcs,
    log_std: &[f64],
    n: usize,
    seed: u64,
) -> Vec<Sample> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut samples = Vec::new();
    while samples.len() < n {
        let (x, goal, sol) = draw_solved(ctx, lcs, 5, &mut rng);
        let mu = sol.u[0].as_slice().to_vec();
        let u = gaussian::sample(&mu, log_std, &mut rng);
        samples.push(Sample {
            x: x.as_slice().to_vec(),
            goal,
            logp_old: gaussian::log_density(&u, &mu, log_std),
            logp_k: None,
            u,
            adv: rng.random_range(-1.0..=1.0),
            mu_rollout: mu,
            warm: Some(sol),
            horizon: 5,
        });
    }
    samples
}

#[test]
fn ppo_gradient_matches_central_differences_through_the_mpc() {
    check_gradient(false, false, &[5; 6]);
}

/// The same with every re-solve warm-started from the sample's own solution at Θ0
/// (`ppo.resolve = "rollout"`): the warm re-solves follow the same branch, so the loss they
/// define has the same derivative.
#[test]
fn ppo_gradient_matches_central_differences_with_warm_resolves() {
    check_gradient(true, false, &[5; 6]);
}

/// Samples planned with the horizons of the episode's last steps (`mpc.shrink_horizon`):
/// each re-solved with its own horizon (a re-solve at H would move μ and fail the μ-gap
/// check below).
#[test]
fn ppo_gradient_matches_central_differences_with_shrinking_horizons() {
    check_gradient(true, false, &[5, 4, 3, 2, 1, 2]);
}

/// Reused samples (`ppo.reuse_iters`, GePPO): π_old is an older policy, e^0.3 times less
/// likely than π_θk, and the clip range is centred at c = π_θk/π_old instead of 1.
#[test]
fn ppo_gradient_matches_central_differences_for_reused_samples() {
    check_gradient(true, true, &[5; 6]);
}

/// Sample j planned `horizons[j]` steps ahead.
fn check_gradient(warm: bool, reused: bool, horizons: &[usize; 6]) {
    let params = pusher_params(0.02, 11);
    let bounds = Bounds::symmetric(6, 0.015);
    let ctx = context(&bounds);
    let lcs = params.to_lcs();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let sigma = 0.004f64;
    let log_std = vec![sigma.ln(); 6];
    let mut samples = Vec::new();
    // h = exp(log π − log π_old): offsets keep most ratios inside [1 − ε, 1 + ε] (gradient
    // flows) and put the last sample clipped (A < 0, h < 1 − ε: zero gradient).
    let offsets = [0.05, -0.08, 0.02, -0.03, 0.1, -0.5];
    let advs = [1.0, -0.7, 0.4, -1.2, 0.8, -1.0];
    while samples.len() < offsets.len() {
        let j = samples.len();
        let (x, goal, sol) = draw_solved(&ctx, &lcs, horizons[j], &mut rng);
        let mu = sol.u[0].as_slice().to_vec();
        let u = gaussian::sample(&mu, &log_std, &mut rng);
        let logp_k = gaussian::log_density(&u, &mu, &log_std) - offsets[j];
        let older = if reused { 0.3 } else { 0.0 };
        samples.push(Sample {
            x: x.as_slice().to_vec(),
            goal,
            logp_old: logp_k - older,
            logp_k: reused.then_some(logp_k),
            u,
            adv: advs[j],
            mu_rollout: mu.clone(),
            warm: warm.then(|| sol.clone()),
            horizon: horizons[j],
        });
    }
    let batch: Vec<&Sample> = samples.iter().collect();
    let clip = 0.2;
    let r = ppo_loss(&ctx, &params, &log_std, &batch, clip, true).unwrap();
    assert_eq!(r.failures, 0);
    // At Θ0 the re-solves reproduce the samples' μ (no gap); no input sits at ±0.015 here.
    assert!(r.mu_gap < 1e-3, "μ gap {}", r.mu_gap);
    // Only the last sample is clipped (with reused samples only because the range is
    // centred at c = e^0.3: around 1, five of six would be).
    assert!(
        (r.clip_fraction - 1.0 / 6.0).abs() < 1e-12,
        "{}",
        r.clip_fraction
    );
    let g_norm = r.d_theta.iter().map(|g| g * g).sum::<f64>().sqrt();
    assert!(g_norm > 1e-3, "gradient is trivially small: {g_norm}");

    let theta0 = params.theta();
    let loss_at = |theta: &[f64], ls: &[f64]| {
        let mut q = params.clone();
        q.set_theta(theta).unwrap();
        let r = ppo_loss(&ctx, &q, ls, &batch, clip, false).unwrap();
        assert_eq!(r.failures, 0);
        r.loss
    };
    let h = 1e-6;
    // Directional derivatives along random directions and along the largest coordinates.
    let mut dirs: Vec<Vec<f64>> = (0..3)
        .map(|_| {
            (0..theta0.len())
                .map(|_| rng.random_range(-1.0..=1.0))
                .collect()
        })
        .collect();
    let mut order: Vec<usize> = (0..theta0.len()).collect();
    order.sort_by(|&a, &b| r.d_theta[b].abs().total_cmp(&r.d_theta[a].abs()));
    for &i in &order[..4] {
        let mut d = vec![0.0; theta0.len()];
        d[i] = 1.0;
        dirs.push(d);
    }
    for (n, d) in dirs.iter().enumerate() {
        let plus: Vec<f64> = theta0.iter().zip(d).map(|(t, di)| t + h * di).collect();
        let minus: Vec<f64> = theta0.iter().zip(d).map(|(t, di)| t - h * di).collect();
        let fd = (loss_at(&plus, &log_std) - loss_at(&minus, &log_std)) / (2.0 * h);
        let an: f64 = r.d_theta.iter().zip(d).map(|(g, di)| g * di).sum();
        let d_norm = d.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(
            (fd - an).abs() <= 1e-4 * g_norm * d_norm + 1e-6,
            "direction {n}: finite difference {fd:.8e}, eq. 8 {an:.8e} (|g| {g_norm:.3e})"
        );
    }
    // log σ.
    for i in 0..6 {
        let (mut a, mut b) = (log_std.clone(), log_std.clone());
        a[i] += h;
        b[i] -= h;
        let fd = (loss_at(&theta0, &a) - loss_at(&theta0, &b)) / (2.0 * h);
        assert!(
            (fd - r.d_log_std[i]).abs() <= 1e-6 * fd.abs().max(1.0),
            "log σ[{i}]: finite difference {fd}, analytic {}",
            r.d_log_std[i]
        );
    }
}

#[test]
fn clipped_samples_carry_no_gradient() {
    // A single sample with A > 0 and h > 1 + ε: the loss is −(1 + ε)A, flat in θ.
    let params = pusher_params(0.02, 3);
    let bounds = Bounds::symmetric(6, 0.015);
    let ctx = context(&bounds);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let x = pusher_initial_state(&mut rng);
    let goal = [0.03, -0.02, 0.2];
    let log_std = vec![0.004f64.ln(); 6];
    let mu = ctx.means(&params.to_lcs(), &[(x.as_slice().to_vec(), goal)])[0]
        .clone()
        .unwrap();
    let u = gaussian::sample(&mu, &log_std, &mut rng);
    let s = Sample {
        x: x.as_slice().to_vec(),
        goal,
        logp_old: gaussian::log_density(&u, &mu, &log_std) - 0.5,
        logp_k: None,
        u,
        adv: 2.0,
        mu_rollout: mu.clone(),
        warm: None,
        horizon: 5,
    };
    let r = ppo_loss(&ctx, &params, &log_std, &[&s], 0.2, true).unwrap();
    assert!((r.loss + 1.2 * 2.0).abs() < 1e-12, "{}", r.loss);
    assert!(r.d_theta.iter().all(|g| *g == 0.0));
    assert!(r.d_log_std.iter().all(|g| *g == 0.0));
    assert_eq!(r.clip_fraction, 1.0);
}

/// The natural step's pieces: [`fisher`]'s gradient is `ppo_loss`'s (eq. 8) at the same Θ,
/// and its matrix F predicts the batch's exact KL from the policy that acted along any
/// direction Δ, KL(Θ + tΔ) ≈ ½t²ΔᵀFΔ (a second-order finite difference); the natural step
/// of size δ moves the batch by that KL and lowers the surrogate.
#[test]
fn fisher_matrix_predicts_the_kl_and_its_gradient_is_eq_8() {
    use learn::ppo::{fisher, natural_step};
    let params = pusher_params(0.02, 11);
    let bounds = Bounds::symmetric(6, 0.015);
    let ctx = context(&bounds);
    let log_std = vec![0.004f64.ln(); 6];
    let samples = on_policy_samples(&ctx, &params.to_lcs(), &log_std, 8, 9);
    let batch: Vec<&Sample> = samples.iter().collect();
    let clip = 0.2;
    let r = ppo_loss(&ctx, &params, &log_std, &batch, clip, true).unwrap();
    let f = fisher(&ctx, &params, &log_std, &batch, clip).unwrap();
    assert_eq!(f.failures, 0);
    let g_norm = r.d_theta.iter().map(|g| g * g).sum::<f64>().sqrt();
    assert!(g_norm > 1e-3, "{g_norm}");
    for (a, b) in f.g.iter().zip(&r.d_theta) {
        assert!((a - b).abs() <= 1e-9 * g_norm, "{a} against eq. 8's {b}");
    }
    // F symmetric positive semi-definite.
    let n = f.g.len();
    let asym = (&f.f - f.f.transpose()).abs().max();
    assert!(asym <= 1e-12 * f.f.abs().max(), "asymmetry {asym}");
    let theta0 = params.theta();
    let kl_at = |th: &[f64]| {
        let mut q = params.clone();
        q.set_theta(th).unwrap();
        let r = ppo_loss(&ctx, &q, &log_std, &batch, clip, false).unwrap();
        assert_eq!(r.failures, 0);
        (r.kl_gauss, r.loss)
    };
    // KL along random directions and along the natural step itself.
    let step = natural_step(&f, 1e-4, 1e-6).expect("a natural step");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
    let mut dirs: Vec<Vec<f64>> = (0..3)
        .map(|_| (0..n).map(|_| rng.random_range(-1.0..=1.0)).collect())
        .collect();
    dirs.push(step.clone());
    for (k, d) in dirs.iter().enumerate() {
        let fd = nalgebra::DVector::from_column_slice(d);
        let pred = 0.5 * (&f.f * &fd).dot(&fd);
        assert!(pred > 0.0, "direction {k}: ΔᵀFΔ = {pred}");
        // t such that the predicted KL is 1e-6: small enough that no active set changes.
        let t = (1e-6 / pred).sqrt();
        let th: Vec<f64> = theta0.iter().zip(d).map(|(a, b)| a + t * b).collect();
        let (kl, _) = kl_at(&th);
        assert!(
            (kl - 1e-6).abs() <= 0.02 * 1e-6,
            "direction {k}: KL {kl:.6e} against ½t²ΔᵀFΔ = 1e-6"
        );
    }
    // The natural step scaled to δ = 1e-4: KL ≈ δ, and the surrogate falls.
    let th: Vec<f64> = theta0.iter().zip(&step).map(|(a, b)| a + b).collect();
    let (kl, loss) = kl_at(&th);
    assert!((kl - 1e-4).abs() <= 0.1 * 1e-4, "KL of the step {kl:.4e}");
    assert!(loss < r.loss, "surrogate {loss} not below {}", r.loss);
}

/// dL/du_lo and dL/du_hi (`ppo.learn_bounds`, [`MpcContext::grad_bounds`]) against central
/// finite differences of the loss re-solved with one bound moved, with bounds narrow enough
/// that most samples hold some first-action components on them (as a trust region does).
#[test]
fn ppo_bounds_gradient_matches_central_differences() {
    let params = pusher_params(0.02, 11);
    let bounds = Bounds {
        lo: vec![-0.004, -0.003, -0.005, -0.004, -0.003, -0.004],
        hi: vec![0.003, 0.004, 0.004, 0.005, 0.004, 0.003],
    };
    let ctx = MpcContext {
        grad_bounds: true,
        grad_cost: &[],
        ..context(&bounds)
    };
    let log_std = vec![0.004f64.ln(); 6];
    let samples = on_policy_samples(&ctx, &params.to_lcs(), &log_std, 6, 3);
    let batch: Vec<&Sample> = samples.iter().collect();
    let r = ppo_loss(&ctx, &params, &log_std, &batch, 0.2, true).unwrap();
    assert_eq!(r.failures, 0);
    assert!(
        r.pinned_fraction > 0.2,
        "too few pinned: {}",
        r.pinned_fraction
    );
    let g: Vec<f64> = r.d_lo.iter().chain(&r.d_hi).copied().collect();
    let g_norm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(g_norm > 1.0, "bounds gradient trivially small: {g_norm}");
    // Without `grad_bounds` the Θ gradient is the same and the bounds' is not computed.
    let plain = MpcContext {
        grad_bounds: false,
        grad_cost: &[],
        weights: ctx.weights.clone(),
        ..ctx
    };
    let r0 = ppo_loss(&plain, &params, &log_std, &batch, 0.2, true).unwrap();
    assert_eq!(r0.d_theta, r.d_theta);
    assert!(r0.d_lo.is_empty() && r0.d_hi.is_empty());
    let h = 1e-7;
    for (n, &an) in g.iter().enumerate() {
        let at = |d: f64| {
            let mut b = bounds.clone();
            if n < 6 {
                b.lo[n] += d;
            } else {
                b.hi[n - 6] += d;
            }
            let c = MpcContext {
                bounds: &b,
                weights: ctx.weights.clone(),
                ..ctx
            };
            let r = ppo_loss(&c, &params, &log_std, &batch, 0.2, false).unwrap();
            assert_eq!(r.failures, 0);
            r.loss
        };
        let fd = (at(h) - at(-h)) / (2.0 * h);
        assert!(
            (fd - an).abs() <= 1e-4 * g_norm,
            "bound {n}: finite difference {fd:.6e}, analytic {an:.6e} (|g| {g_norm:.3e})"
        );
    }
}

/// dL/dw for the MPC's cost weights (`ppo.learn_cost`, [`MpcContext::grad_cost`]) against
/// central finite differences of the loss re-solved with one weight moved, every weight of
/// eq. 13, with bounds that pin some first-action components.
#[test]
fn ppo_cost_weight_gradient_matches_central_differences() {
    let params = pusher_params(0.02, 11);
    let bounds = Bounds {
        lo: vec![-0.008, -0.006, -0.01, -0.008, -0.006, -0.008],
        hi: vec![0.006, 0.008, 0.008, 0.01, 0.008, 0.006],
    };
    let keys: Vec<learn::cost::Weight> = learn::cost::Weight::ALL.to_vec();
    let ctx = MpcContext {
        grad_cost: &keys,
        ..context(&bounds)
    };
    let log_std = vec![0.004f64.ln(); 6];
    let samples = on_policy_samples(&ctx, &params.to_lcs(), &log_std, 6, 5);
    let batch: Vec<&Sample> = samples.iter().collect();
    let r = ppo_loss(&ctx, &params, &log_std, &batch, 0.2, true).unwrap();
    assert_eq!(r.failures, 0);
    assert_eq!(r.d_cost.len(), keys.len());
    // Without `grad_cost` the Θ gradient is the same and the weights' is not computed.
    let plain = MpcContext {
        grad_cost: &[],
        weights: ctx.weights.clone(),
        ..ctx
    };
    let r0 = ppo_loss(&plain, &params, &log_std, &batch, 0.2, true).unwrap();
    assert_eq!(r0.d_theta, r.d_theta);
    assert!(r0.d_cost.is_empty());
    for (key, &an) in keys.iter().zip(&r.d_cost) {
        let w0 = learn::cost::weight(&ctx.weights, *key);
        let h = 1e-6 * w0;
        let at = |d: f64| {
            let mut w = ctx.weights.clone();
            *learn::cost::weight_mut(&mut w, *key) += d;
            let c = MpcContext {
                weights: w,
                grad_cost: &[],
                ..ctx
            };
            let r = ppo_loss(&c, &params, &log_std, &batch, 0.2, false).unwrap();
            assert_eq!(r.failures, 0);
            r.loss
        };
        let fd = (at(h) - at(-h)) / (2.0 * h);
        // Compared as d/d log w = w dL/dw, the scale Adam steps in.
        let (fd_log, an_log) = (w0 * fd, w0 * an);
        assert!(
            (fd_log - an_log).abs() <= 1e-4 * an_log.abs().max(1e-3),
            "{key}: finite difference {fd_log:.6e}, analytic {an_log:.6e} (per log w)"
        );
    }
}
