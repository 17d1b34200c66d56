//! The PPO samples, the MPC they are re-solved with ([`MpcContext`]), the clipped surrogate
//! L_PPO (eq. 4) and its gradient (eq. 8) through the MPC's vector–Jacobian product.

use nalgebra::DVector;
use rayon::prelude::*;

use lcs::{Lcs, LcsParams};
use mpc::{MpcProblem, MpcSolution, MpcSolver};

use crate::gaussian;
use crate::policy::Bounds;
use crate::LearnError;

/// One PPO sample: state, goal [x, y, yaw], the sampled (unclipped) action, log π_old (the
/// policy that acted), A_t; the rollout's μ and, for `resolve = "rollout"`, its solution (the
/// re-solves' warm start).
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub x: Vec<f64>,
    pub goal: [f64; 3],
    pub u: Vec<f64>,
    pub logp_old: f64,
    /// A sample reused from an earlier iteration (`ppo.reuse_iters`): log π_θk(u|x) at this
    /// iteration's start, the centre c = π_θk/π_old of its clip range (GePPO); `None` for a
    /// sample of this iteration (c = 1, eq. 4).
    pub logp_k: Option<f64>,
    pub adv: f64,
    pub mu_rollout: Vec<f64>,
    pub warm: Option<MpcSolution>,
    /// The horizon the action was planned with (H, or fewer with `mpc.shrink_horizon`): the
    /// re-solves plan as many steps ahead.
    pub horizon: usize,
}

/// How μ_Θ(x) is computed: the MPC's cost weights, horizon, ε, input bounds and solver.
pub struct MpcContext<'a> {
    pub weights: trifinger::CostWeights,
    pub horizon: usize,
    pub eps: f64,
    pub bounds: &'a Bounds,
    pub make_solver: &'a (dyn Fn() -> Box<dyn MpcSolver> + Sync),
    /// μ_s > 0: PPO's gradient dμ/dΘ is that of the barrier problem at μ_s, solved from each
    /// sample's MPC solution (`ppo.grad_barrier`); 0: the exact MPC's, pinned at active bounds.
    pub grad_barrier: f64,
    /// Also differentiate L_PPO with respect to the input bounds (`ppo.learn_bounds`;
    /// [`PpoLoss::d_lo`], [`PpoLoss::d_hi`]); needs `grad_barrier = 0`.
    pub grad_bounds: bool,
    /// Also differentiate L_PPO with respect to these weights of the MPC's cost
    /// (`ppo.learn_cost`; [`PpoLoss::d_cost`]); needs `grad_barrier = 0`.
    pub grad_cost: &'a [crate::cost::Weight],
}

impl MpcContext<'_> {
    /// The LCS-MPC problem (eq. 3) at state x for goal [x, y, yaw], planned `horizon` steps
    /// ahead.
    pub fn problem(
        &self,
        lcs: &Lcs,
        x: &[f64],
        goal: &[f64; 3],
        horizon: usize,
    ) -> Result<MpcProblem, LearnError> {
        Ok(MpcProblem::new(
            lcs.clone(),
            crate::cost::goal_cost(&self.weights, goal),
            horizon,
            DVector::from_column_slice(x),
            DVector::from_column_slice(&self.bounds.lo),
            DVector::from_column_slice(&self.bounds.hi),
            self.eps,
        )?)
    }

    /// μ_Θ(x) planned `horizon` steps ahead by a solve from `warm` (cold when `None`), with
    /// the problem and solution for the VJP.
    pub fn solve(
        &self,
        solver: &mut dyn MpcSolver,
        lcs: &Lcs,
        x: &[f64],
        goal: &[f64; 3],
        horizon: usize,
        warm: Option<&MpcSolution>,
    ) -> Result<(MpcProblem, MpcSolution), LearnError> {
        let p = self.problem(lcs, x, goal, horizon)?;
        let sol = solver.solve(&p, warm)?;
        Ok((p, sol))
    }

    /// μ_Θ(x_i) for every sample (None where the solve failed), in parallel, in order.
    pub fn means(&self, lcs: &Lcs, samples: &[(Vec<f64>, [f64; 3])]) -> Vec<Option<Vec<f64>>> {
        samples
            .par_iter()
            .map_init(
                || (self.make_solver)(),
                |solver, (x, g)| {
                    self.solve(solver.as_mut(), lcs, x, g, self.horizon, None)
                        .ok()
                        .map(|(_, s)| s.u[0].as_slice().to_vec())
                },
            )
            .collect()
    }
}

/// The PPO loss (eq. 4) of a batch at θ = [Θ, log σ] and its gradient (eq. 8).
#[derive(Clone, Debug, PartialEq)]
pub struct PpoLoss {
    /// −(1/n) Σ min(h A, clip(h, c ± ε) A), c = 1 but for reused samples.
    pub loss: f64,
    /// dL/dΘ (layout of [`LcsParams::theta`]); empty when not requested.
    pub d_theta: Vec<f64>,
    /// dL/d log σ.
    pub d_log_std: Vec<f64>,
    /// dL/du_lo and dL/du_hi, the MPC's input bounds (with the gradient and
    /// [`MpcContext::grad_bounds`]; empty otherwise).
    pub d_lo: Vec<f64>,
    pub d_hi: Vec<f64>,
    /// dL/dw for the weights [`MpcContext::grad_cost`] names, in its order (with the gradient;
    /// empty otherwise).
    pub d_cost: Vec<f64>,
    /// Fraction of samples with |h − c| > ε.
    pub clip_fraction: f64,
    /// Mean of (r − 1) − log r, r = h / c (an estimate of KL(π_θk ‖ π)).
    pub approx_kl: f64,
    /// Samples whose MPC solve or sensitivity failed (they contribute nothing).
    pub failures: usize,
    /// Of the solved samples' first-action components, the fraction at an input bound
    /// (pinned: dμ/dΘ = 0 there).
    pub pinned_fraction: f64,
    /// Mean over solved samples of the RMS of (μ_Θ(x) − μ_rollout) / σ per component: how far
    /// the re-solved mean is from the one the action was sampled around.
    pub mu_gap: f64,
    /// Mean over solved samples of KL(N(μ_rollout, Σ) ‖ N(μ_Θ(x), Σ)) = ½ Σ_i ((μ_Θ(x) −
    /// μ_rollout)_i / σ_i)²: the exact KL from the policy that acted (Σ unchanged).
    pub kl_gauss: f64,
    /// Per sample, in order: log π_θ(u|x) and the solution it was computed from (`None`
    /// where the solve failed); only when requested.
    pub per_sample: Vec<Option<(f64, MpcSolution)>>,
}

struct PerSample {
    logp: f64,
    sol: Option<MpcSolution>,
    loss: f64,
    d_theta: Option<Vec<f64>>,
    d_bounds: Option<(Vec<f64>, Vec<f64>)>,
    d_cost: Option<Vec<f64>>,
    d_log_std: Vec<f64>,
    clipped: bool,
    kl: f64,
    pinned: f64,
    gap: f64,
    kl_gauss: f64,
}

/// An input component within this distance (m) of its bound counts as pinned.
const PINNED_TOL: f64 = 1e-5;

/// L_PPO and (if `with_grad`) its gradient, re-solving the MPC of every sample at `params`.
pub fn ppo_loss(
    ctx: &MpcContext<'_>,
    params: &LcsParams,
    log_std: &[f64],
    samples: &[&Sample],
    clip: f64,
    with_grad: bool,
) -> Result<PpoLoss, LearnError> {
    let want = Want {
        grad: with_grad,
        solutions: false,
    };
    Ok(LossAt::new(ctx, params, log_std, clip, want).batch(samples))
}

/// [`ppo_loss`] without the gradient, and each sample's log π_θ(u|x) and solution
/// ([`PpoLoss::per_sample`]): how reused and reflected samples get log π_θk and a warm start.
pub fn ppo_loss_and_solutions(
    ctx: &MpcContext<'_>,
    params: &LcsParams,
    log_std: &[f64],
    samples: &[&Sample],
    clip: f64,
) -> Result<PpoLoss, LearnError> {
    let want = Want {
        grad: false,
        solutions: true,
    };
    Ok(LossAt::new(ctx, params, log_std, clip, want).batch(samples))
}

/// What a loss evaluation returns beside L_PPO and its figures.
#[derive(Clone, Copy)]
struct Want {
    /// The gradient (eq. 8).
    grad: bool,
    /// Each sample's log π_θ(u|x) and solution.
    solutions: bool,
}

/// L_PPO at θ = [Θ, log σ] (`params`, `log_std`) with clip range ε = `clip`.
struct LossAt<'a> {
    ctx: &'a MpcContext<'a>,
    lcs: Lcs,
    params: &'a LcsParams,
    log_std: &'a [f64],
    clip: f64,
    want: Want,
}

impl<'a> LossAt<'a> {
    fn new(
        ctx: &'a MpcContext<'a>,
        params: &'a LcsParams,
        log_std: &'a [f64],
        clip: f64,
        want: Want,
    ) -> Self {
        Self {
            ctx,
            lcs: params.to_lcs(),
            params,
            log_std,
            clip,
            want,
        }
    }

    /// The batch's loss: every sample in parallel, reduced in order.
    fn batch(&self, samples: &[&Sample]) -> PpoLoss {
        let nu = self.log_std.len();
        let per: Vec<Option<PerSample>> = samples
            .par_iter()
            .map_init(
                || (self.ctx.make_solver)(),
                |solver, s| self.sample(solver.as_mut(), s),
            )
            .collect();
        let with_grad = self.want.grad;
        let sizes = GradSizes {
            theta: if with_grad { self.params.n_params() } else { 0 },
            bounds: if with_grad && self.ctx.grad_bounds {
                nu
            } else {
                0
            },
            cost: if with_grad {
                self.ctx.grad_cost.len()
            } else {
                0
            },
        };
        reduce(per, samples.len(), nu, sizes, self.want.solutions)
    }

    /// One sample's part of L_PPO (eq. 4) and its gradient (eq. 8); `None` where its MPC
    /// solve or sensitivity failed.
    fn sample(&self, solver: &mut dyn MpcSolver, s: &Sample) -> Option<PerSample> {
        let (ctx, log_std, clip) = (self.ctx, self.log_std, self.clip);
        let nu = log_std.len();
        let (p, sol) = ctx
            .solve(solver, &self.lcs, &s.x, &s.goal, s.horizon, s.warm.as_ref())
            .ok()?;
        let mu = sol.u[0].as_slice();
        let (lo, hi) = (&ctx.bounds.lo, &ctx.bounds.hi);
        let pinned = (0..nu)
            .filter(|&i| mu[i] <= lo[i] + PINNED_TOL || mu[i] >= hi[i] - PINNED_TOL)
            .count() as f64
            / nu as f64;
        let z2 = if s.mu_rollout.len() == nu {
            (0..nu)
                .map(|i| ((mu[i] - s.mu_rollout[i]) / log_std[i].exp()).powi(2))
                .sum::<f64>()
        } else {
            0.0
        };
        let gap = (z2 / nu as f64).sqrt();
        // h = π_θ(u|x) / π_θold(u|x) (eq. 4, 6)
        // (log h clamped to ±50: a μ that jumps to another contact mode can make
        // log h ~ 100, and an infinite h would turn the clipped gradient into NaN.)
        let logp = gaussian::log_density(&s.u, mu, log_std);
        let log_h = logp - s.logp_old;
        let h = log_h.clamp(-50.0, 50.0).exp();
        // The clip's centre: 1, or π_θk/π_old for a reused sample (GePPO).
        let c = s
            .logp_k
            .map_or(1.0, |lk| (lk - s.logp_old).clamp(-50.0, 50.0).exp());
        let a = s.adv;
        let h_clip = h.clamp(c - clip, c + clip);
        let loss = -(h * a).min(h_clip * a);
        // eq. 8: the gradient flows only where the unclipped term is the active one.
        let active = if a >= 0.0 {
            h <= c + clip
        } else {
            h >= c - clip
        };
        let dl_dlogp = if active { -a * h } else { 0.0 };
        let (dlogp_dmu, dlogp_dls) = gaussian::log_density_grads(&s.u, mu, log_std);
        let d_log_std: Vec<f64> = dlogp_dls.iter().map(|g| dl_dlogp * g).collect();
        let grads = if self.want.grad && dl_dlogp != 0.0 {
            // dL/dΘ = (dL/dμ)ᵀ dμ/dΘ: one VJP through the MPC's KKT system.
            let w = DVector::from_iterator(nu, dlogp_dmu.iter().map(|g| dl_dlogp * g));
            self.gradient(&p, &sol, &w)?
        } else {
            Grads::default()
        };
        let r = h / c;
        Some(PerSample {
            logp,
            sol: self.want.solutions.then(|| sol.clone()),
            loss,
            d_theta: grads.theta,
            d_bounds: grads.bounds,
            d_cost: grads.cost,
            d_log_std,
            clipped: (h - c).abs() > clip,
            kl: (r - 1.0) - r.ln(),
            pinned,
            gap,
            kl_gauss: 0.5 * z2,
        })
    }

    /// wᵀ dμ/d(Θ, bounds, cost weights) for w = dL/dμ at one sample's solution; `None` where
    /// the sensitivity fails.
    fn gradient(&self, p: &MpcProblem, sol: &MpcSolution, w: &DVector<f64>) -> Option<Grads> {
        let (ctx, params) = (self.ctx, self.params);
        Some(if ctx.grad_barrier > 0.0 {
            let bar = mpc::NativeSolver::default()
                .solve_barrier(p, sol, ctx.grad_barrier)
                .ok()?;
            Grads {
                theta: Some(mpc::vjp_theta_barrier(p, &bar, params, w).ok()?),
                ..Grads::default()
            }
        } else if ctx.grad_bounds || !ctx.grad_cost.is_empty() {
            // The same adjoint gives dL/d(u_lo, u_hi) (pinned actions move with their bound)
            // and dL/d(the cost's matrices), chained to the learned weights.
            let parts = mpc::sens::Sensitivity::new(p, sol)
                .ok()?
                .vjp_parts(w)
                .ok()?;
            let bounds = ctx.grad_bounds.then(|| {
                (
                    parts.u_lo.as_slice().to_vec(),
                    parts.u_hi.as_slice().to_vec(),
                )
            });
            let cost = (!ctx.grad_cost.is_empty())
                .then(|| crate::cost::weight_grads(&parts, ctx.grad_cost));
            Grads {
                theta: Some(params.pullback(&parts.lcs)),
                bounds,
                cost,
            }
        } else {
            Grads {
                theta: Some(mpc::vjp_theta(p, sol, params, w).ok()?),
                ..Grads::default()
            }
        })
    }
}

/// One sample's gradient parts (`None`: not requested, or the clip inactive).
#[derive(Default)]
struct Grads {
    theta: Option<Vec<f64>>,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
    cost: Option<Vec<f64>>,
}

/// The lengths of the gradient's parts a loss is asked for (0: not requested).
struct GradSizes {
    theta: usize,
    bounds: usize,
    cost: usize,
}

/// The batch's means of the per-sample parts, summed in order: the same sums whatever the
/// thread count.
fn reduce(
    per: Vec<Option<PerSample>>,
    n_samples: usize,
    nu: usize,
    sizes: GradSizes,
    keep_samples: bool,
) -> PpoLoss {
    let n = n_samples.max(1) as f64;
    let mut out = PpoLoss {
        loss: 0.0,
        d_theta: vec![0.0; sizes.theta],
        d_log_std: vec![0.0; nu],
        d_lo: vec![0.0; sizes.bounds],
        d_hi: vec![0.0; sizes.bounds],
        d_cost: vec![0.0; sizes.cost],
        clip_fraction: 0.0,
        approx_kl: 0.0,
        failures: 0,
        pinned_fraction: 0.0,
        mu_gap: 0.0,
        kl_gauss: 0.0,
        per_sample: Vec::new(),
    };
    let solved = per.iter().filter(|r| r.is_some()).count().max(1) as f64;
    for r in per {
        let Some(mut r) = r else {
            out.failures += 1;
            if keep_samples {
                out.per_sample.push(None);
            }
            continue;
        };
        if let Some(sol) = r.sol.take() {
            out.per_sample.push(Some((r.logp, sol)));
        }
        out.pinned_fraction += r.pinned / solved;
        out.mu_gap += r.gap / solved;
        out.kl_gauss += r.kl_gauss / solved;
        out.loss += r.loss / n;
        if let Some(g) = r.d_theta {
            for (o, gi) in out.d_theta.iter_mut().zip(&g) {
                *o += gi / n;
            }
        }
        if let Some((lo, hi)) = r.d_bounds {
            for (o, gi) in out.d_lo.iter_mut().zip(&lo) {
                *o += gi / n;
            }
            for (o, gi) in out.d_hi.iter_mut().zip(&hi) {
                *o += gi / n;
            }
        }
        if let Some(c) = r.d_cost {
            for (o, gi) in out.d_cost.iter_mut().zip(&c) {
                *o += gi / n;
            }
        }
        for (o, gi) in out.d_log_std.iter_mut().zip(&r.d_log_std) {
            *o += gi / n;
        }
        out.clip_fraction += r.clipped as u8 as f64 / n;
        out.approx_kl += r.kl / n;
    }
    out
}

/// Rescales `g` (all parts together) to norm at most `max_norm`; returns the norm before.
pub fn clip_grad_norm(parts: &mut [&mut [f64]], max_norm: f64) -> f64 {
    let norm = parts
        .iter()
        .flat_map(|p| p.iter())
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt();
    if norm > max_norm {
        let k = max_norm / (norm + 1e-12);
        for p in parts.iter_mut() {
            for v in p.iter_mut() {
                *v *= k;
            }
        }
    }
    norm
}
