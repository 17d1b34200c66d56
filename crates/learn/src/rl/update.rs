//! Algorithm 2 lines 4–7: the policy-improvement steps on L_c (eq. 7).

use rand::seq::SliceRandom;

use lcs::LcsParams;

use crate::config::Method;
use crate::gaussian::SigmaMode;
use crate::policy::Bounds;
use crate::ppo::{self, MpcContext, Optimizer, PpoSettings, Sample};
use crate::seeds::{self, Purpose};
use crate::LearnError;

use super::bounds::admissible_bounds;
use super::diagnostics::block_norms;
use super::natural::natural_update;
use super::optimizer;
use super::samples::Batch;
use super::RlRun;

/// What the policy-improvement steps did.
pub(super) struct Update {
    pub(super) theta: Vec<f64>,
    pub(super) log_std: Vec<f64>,
    pub(super) clip_fracs: Vec<f64>,
    pub(super) kls: Vec<f64>,
    pub(super) ppo_losses: Vec<f64>,
    /// Mean gradient norm per block of Θ.
    pub(super) grad_norms: Vec<(String, f64)>,
    pub(super) natural_alpha: f64,
    pub(super) failures: usize,
    /// `ppo.learn_bounds`: the bounds after the update.
    pub(super) bounds: Option<Bounds>,
    /// `ppo.learn_cost`: the MPC's cost weights after the update.
    pub(super) cost: Option<trifinger::CostWeights>,
}

/// `ppo.learn_cost` keeps each learned weight within [e^MIN_LOG_WEIGHT, e^MAX_LOG_WEIGHT].
pub(super) const MIN_LOG_WEIGHT: f64 = -20.0;
pub(super) const MAX_LOG_WEIGHT: f64 = 20.0;

impl RlRun {
    /// Adam's rate per entry of Θ: `lr`, or the block's `lr_blocks` entry, times the fraction
    /// of the main phase's data still to come (`lr_anneal`), from before this iteration's
    /// rollouts.
    pub(super) fn learning_rates(&self, params: &LcsParams) -> Vec<f64> {
        let s = &self.cfg.ppo;
        let anneal = if s.lr_anneal {
            let start = match self.cfg.method {
                Method::LcsRl => self.clock.steps(s.warmup_minutes),
                _ => 0,
            };
            let total = self.clock.steps(s.total_minutes);
            let left = total.saturating_sub(self.env_steps) as f64;
            (left / total.saturating_sub(start).max(1) as f64).clamp(0.0, 1.0)
        } else {
            1.0
        };
        params
            .block_lens()
            .into_iter()
            .flat_map(|(name, len)| {
                let lr = s.lr_blocks.get(name).copied().unwrap_or(s.lr);
                std::iter::repeat_n(anneal * lr, len)
            })
            .collect()
    }

    /// Algorithm 2 lines 4–7: the policy-improvement steps on L_c (eq. 7) — Adam's epochs over
    /// minibatches of the batch's samples, or one natural step on this iteration's own (the
    /// first `n_fresh`, whose surrogate at Θ_k is `batch.before`). Moves `params`; returns θ
    /// and the figures.
    pub(super) fn improve(
        &mut self,
        ctx: &MpcContext<'_>,
        params: &mut LcsParams,
        log_std: &[f64],
        batch: &Batch,
        lr_theta: &[f64],
        action_bound: f64,
    ) -> Result<Update, LearnError> {
        let s = self.cfg.ppo.clone();
        let tie = self.cfg.lcs.tie();
        let i = self.iter as u64;
        let blocks = params.block_lens();
        let samples = &batch.samples;
        let mut st = Steps {
            up: Update {
                theta: params.theta(),
                log_std: self.log_std.clone(),
                clip_fracs: Vec::new(),
                kls: Vec::new(),
                ppo_losses: Vec::new(),
                grad_norms: Vec::new(),
                natural_alpha: f64::NAN,
                failures: 0,
                bounds: None,
                cost: None,
            },
            grad_norms: vec![0.0; blocks.len()],
            n_grads: 0,
            // `learn_bounds`: the bounds the minibatches plan with, moved by each update.
            bounds: ctx.bounds.clone(),
            // `learn_cost`: likewise the cost weights.
            weights: ctx.weights.clone(),
        };
        if s.optimizer == Optimizer::Natural {
            let fresh: Vec<&Sample> = samples[..batch.n_fresh].iter().collect();
            let up = &mut st.up;
            let step = natural_update(
                ctx,
                params,
                &mut up.theta,
                log_std,
                &fresh,
                batch.before.loss,
                &s,
            )?;
            up.failures += step.failures;
            if let Some(m) = &tie {
                m.symmetrize(params)?;
                up.theta = params.theta();
            }
            st.grad_norms = block_norms(&step.g, &blocks);
            st.n_grads = 1;
            up.natural_alpha = step.alpha;
        }
        let epochs = match s.optimizer {
            Optimizer::Adam => s.epochs,
            Optimizer::Natural => 0,
        };
        let inputs = StepInputs {
            s: &s,
            ctx,
            log_std,
            vio_data: &batch.vio_data,
            lr_theta,
            action_bound,
            tie: tie.as_ref(),
            blocks: &blocks,
        };
        let mut idx: Vec<usize> = (0..samples.len()).collect();
        'epochs: for epoch in 0..epochs {
            idx.shuffle(&mut seeds::rng(
                self.cfg.seed,
                Purpose::Ppo,
                i,
                epoch as u64,
            ));
            for chunk in idx.chunks(s.minibatch) {
                let minibatch: Vec<&Sample> = chunk.iter().map(|&j| &samples[j]).collect();
                let approx_kl = self.minibatch_step(&mut st, &inputs, params, &minibatch)?;
                if s.target_kl > 0.0 && approx_kl > s.target_kl {
                    break 'epochs;
                }
            }
        }
        st.up.grad_norms = blocks
            .iter()
            .zip(st.grad_norms)
            .map(|((name, _), gn)| (name.to_string(), gn / st.n_grads.max(1) as f64))
            .collect();
        Ok(st.up)
    }

    /// One minibatch's step, as CleanRL's: the clipped objective L_PPO at the current θ
    /// (ratio, clip fraction, approximate KL) and its gradient (eq. 8), β-mixed with L_vio's
    /// (eq. 7) and norm-clipped; one optimiser step over the parameter groups (Θ, and the
    /// bounds, cost weights and log σ where PPO trains them); each group then put back in
    /// its set (the mirror tie, admissible bounds, the weights' and σ's limits). Returns the
    /// minibatch's approximate KL (for `target_kl`).
    fn minibatch_step(
        &mut self,
        st: &mut Steps,
        inp: &StepInputs<'_>,
        params: &mut LcsParams,
        minibatch: &[&Sample],
    ) -> Result<f64, LearnError> {
        let s = inp.s;
        let learned_sigma = s.sigma_mode == SigmaMode::Learned;
        let cur_ls = if learned_sigma {
            st.up.log_std.clone()
        } else {
            inp.log_std.to_vec()
        };
        let ctx_now = MpcContext {
            weights: st.weights.clone(),
            bounds: &st.bounds,
            ..*inp.ctx
        };
        let r = ppo::ppo_loss(&ctx_now, params, &cur_ls, minibatch, s.clip, true)?;
        st.record(&r, inp.blocks);

        // eq. 7: ∇L_c = β ∇L_PPO + (1 − β) ∇L_vio.
        let mut g_theta: Vec<f64> = r.d_theta.iter().map(|g| s.beta * g).collect();
        if s.beta < 1.0 {
            let (_, g_vio) = lcs::violation_loss_and_grad(params, inp.vio_data, &self.cfg.vio)?;
            for (g, gv) in g_theta.iter_mut().zip(g_vio) {
                *g += (1.0 - s.beta) * gv;
            }
        }
        let mut g_ls: Vec<f64> = if learned_sigma {
            r.d_log_std.iter().map(|g| s.beta * g).collect()
        } else {
            vec![0.0; st.up.log_std.len()]
        };
        ppo::clip_grad_norm(&mut [&mut g_theta, &mut g_ls], s.max_grad_norm);
        // `learn_bounds`: [u_lo; u_hi] and its gradient.
        let mut bounds: Option<Vec<f64>> = s
            .learn_bounds
            .then(|| st.bounds.lo.iter().chain(&st.bounds.hi).copied().collect());
        let g_bounds: Vec<f64> = r.d_lo.iter().chain(&r.d_hi).map(|g| s.beta * g).collect();
        // `learn_cost`: in log space, dL/d log w = w dL/dw.
        let mut log_cost: Option<Vec<f64>> = (!s.learn_cost.is_empty()).then(|| {
            s.learn_cost
                .iter()
                .map(|&k| crate::cost::weight(&st.weights, k).ln())
                .collect()
        });
        let g_cost: Vec<f64> = r
            .d_cost
            .iter()
            .zip(log_cost.iter().flatten())
            .map(|(g, l)| s.beta * g * l.exp())
            .collect();

        self.opt.step(
            s,
            optimizer::Params {
                theta: &mut st.up.theta,
                log_std: learned_sigma.then_some(&mut st.up.log_std[..]),
                bounds: bounds.as_deref_mut(),
                log_cost: log_cost.as_deref_mut(),
            },
            &optimizer::Grads {
                theta: &g_theta,
                theta_lr: inp.lr_theta,
                log_std: &g_ls,
                bounds: &g_bounds,
                log_cost: &g_cost,
            },
        )?;

        params.set_theta(&st.up.theta)?;
        if let Some(m) = inp.tie {
            m.symmetrize(params)?;
            st.up.theta = params.theta();
        }
        if let Some(b) = bounds {
            let nu = st.bounds.lo.len();
            st.bounds = admissible_bounds(&b[..nu], &b[nu..], inp.action_bound, inp.tie.is_some());
            st.up.bounds = Some(st.bounds.clone());
        }
        if let Some(logw) = log_cost {
            for (k, l) in s.learn_cost.iter().zip(&logw) {
                *crate::cost::weight_mut(&mut st.weights, *k) =
                    l.clamp(MIN_LOG_WEIGHT, MAX_LOG_WEIGHT).exp();
            }
            st.up.cost = Some(st.weights.clone());
        }
        if learned_sigma {
            let floor = s.sigma_floor.ln();
            for l in &mut st.up.log_std {
                *l = l.max(floor);
            }
        }
        Ok(r.approx_kl)
    }
}

/// What the minibatch steps carry from one to the next.
struct Steps {
    up: Update,
    /// Per block of Θ, the sum of L_PPO's gradient norms, over `n_grads` gradients.
    grad_norms: Vec<f64>,
    n_grads: usize,
    /// The bounds and cost weights the next minibatch plans with.
    bounds: Bounds,
    weights: trifinger::CostWeights,
}

impl Steps {
    /// A minibatch's figures: its clip fraction, approximate KL, loss and failures, and the
    /// gradient's norm per block of Θ.
    fn record(&mut self, r: &ppo::PpoLoss, blocks: &[(&'static str, usize)]) {
        let up = &mut self.up;
        up.failures += r.failures;
        up.clip_fracs.push(r.clip_fraction);
        up.kls.push(r.approx_kl);
        up.ppo_losses.push(r.loss);
        for (gn, b) in self
            .grad_norms
            .iter_mut()
            .zip(block_norms(&r.d_theta, blocks))
        {
            *gn += b;
        }
        self.n_grads += 1;
    }
}

/// What every minibatch step of one update shares.
struct StepInputs<'a> {
    s: &'a PpoSettings,
    ctx: &'a MpcContext<'a>,
    /// log σ of the iteration (the schedule's; `learned` starts from it).
    log_std: &'a [f64],
    /// L_vio's data (eq. 7, β < 1).
    vio_data: &'a lcs::Dataset,
    /// Adam's rate per entry of Θ.
    lr_theta: &'a [f64],
    action_bound: f64,
    tie: Option<&'a lcs::LcsMirror>,
    blocks: &'a [(&'static str, usize)],
}
