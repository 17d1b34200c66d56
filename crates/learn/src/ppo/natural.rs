//! `optimizer = "natural"`: the Fisher matrix of π_Θ through the MPC's Jacobian dμ/dΘ and
//! the natural (NPG/TRPO) step.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use lcs::LcsParams;

use crate::gaussian;
use crate::ppo::{MpcContext, Sample};
use crate::LearnError;

/// The Fisher matrix of π_Θ and the surrogate's gradient at Θ (for the natural step).
#[derive(Clone, Debug, PartialEq)]
pub struct Fisher {
    /// F = (1/n) Σ_s J_sᵀ Σ⁻¹ J_s, J_s = dμ_Θ(x_s)/dΘ (nθ × nθ), over the solved samples.
    pub f: DMatrix<f64>,
    /// dL_PPO/dΘ (eq. 8), the same as [`super::ppo_loss`]'s.
    pub g: Vec<f64>,
    /// Samples whose solve or Jacobian failed (they contribute to neither).
    pub failures: usize,
}

/// [`Fisher`] at `params`: every sample's MPC re-solved (from its warm start) and its full
/// Jacobian dμ/dΘ (one factorisation, nu back-substitutions), in parallel, reduced in order.
pub fn fisher(
    ctx: &MpcContext<'_>,
    params: &LcsParams,
    log_std: &[f64],
    samples: &[&Sample],
    clip: f64,
) -> Result<Fisher, LearnError> {
    let lcs = params.to_lcs();
    let nu = log_std.len();
    let n_theta = params.n_params();
    let inv_var: Vec<f64> = log_std.iter().map(|l| (-2.0 * l).exp()).collect();
    let per: Vec<Option<(DMatrix<f64>, Vec<f64>)>> = samples
        .par_iter()
        .map_init(
            || (ctx.make_solver)(),
            |solver, s| {
                let (p, sol) = ctx
                    .solve(
                        solver.as_mut(),
                        &lcs,
                        &s.x,
                        &s.goal,
                        s.horizon,
                        s.warm.as_ref(),
                    )
                    .ok()?;
                let j = mpc::jacobian_theta(&p, &sol, params).ok()?;
                let mu = sol.u[0].as_slice();
                // The gradient as in `ppo_loss`: −A h dlogπ/dμ · J where the clip is inactive.
                let logp = gaussian::log_density(&s.u, mu, log_std);
                let h = (logp - s.logp_old).clamp(-50.0, 50.0).exp();
                let c = s
                    .logp_k
                    .map_or(1.0, |lk| (lk - s.logp_old).clamp(-50.0, 50.0).exp());
                let active = if s.adv >= 0.0 {
                    h <= c + clip
                } else {
                    h >= c - clip
                };
                let (dlogp_dmu, _) = gaussian::log_density_grads(&s.u, mu, log_std);
                let mut g = vec![0.0; n_theta];
                if active {
                    for (i, d) in dlogp_dmu.iter().enumerate() {
                        let w = -s.adv * h * d;
                        for (gk, jk) in g.iter_mut().zip(j.row(i).iter()) {
                            *gk += w * jk;
                        }
                    }
                }
                Some((j, g))
            },
        )
        .collect();
    let n = samples.len().max(1) as f64;
    let solved = per.iter().filter(|r| r.is_some()).count();
    let mut out = Fisher {
        f: DMatrix::zeros(n_theta, n_theta),
        g: vec![0.0; n_theta],
        failures: samples.len() - solved,
    };
    for (j, g) in per.into_iter().flatten() {
        // Jᵀ Σ⁻¹ J, one row of J at a time (F is symmetric: its upper triangle, mirrored).
        for (i, w) in inv_var.iter().enumerate().take(nu) {
            let r = j.row(i);
            out.f.ger(
                *w / solved.max(1) as f64,
                &r.transpose(),
                &r.transpose(),
                1.0,
            );
        }
        for (o, gi) in out.g.iter_mut().zip(&g) {
            *o += gi / n;
        }
    }
    Ok(out)
}

/// The natural step Δ = −(F + λI)⁻¹ g scaled so that ½ΔᵀFΔ = δ (λ = `damping` × the mean
/// of F's diagonal); `None` when g is zero or F + λI is not positive definite.
pub fn natural_step(fisher: &Fisher, kl: f64, damping: f64) -> Option<Vec<f64>> {
    let n = fisher.g.len();
    let lambda = damping * fisher.f.trace() / n.max(1) as f64;
    let mut m = fisher.f.clone();
    for i in 0..n {
        m[(i, i)] += lambda.max(1e-300);
    }
    let g = DVector::from_column_slice(&fisher.g);
    let x = m.cholesky()?.solve(&g);
    let quad = (&fisher.f * &x).dot(&x);
    if !(quad.is_finite() && quad > 0.0) {
        return None;
    }
    let scale = (2.0 * kl / quad).sqrt();
    Some(x.iter().map(|v| -scale * v).collect())
}
