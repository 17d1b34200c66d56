//! One main-phase iteration (Algorithm 2), end to end.

use lcs::LcsParams;
use trifinger::Task;

use crate::config::TrainConfig;
use crate::eval::scheduled_evaluation;
use crate::gaussian::SigmaMode;
use crate::policy::solver_for;
use crate::policy::Bounds;
use crate::ppo::{self, MpcContext, Optimizer, Resolve, Sample};
use crate::run::{IterMetrics, Tally};
use crate::seeds::{self, Purpose};
use crate::LearnError;

use super::diagnostics::{diagnostics, mean};
use super::samples::Batch;
use super::update::Update;
use super::RlRun;

impl RlRun {
    /// One main-phase iteration (Algorithm 2): rollouts of π_θk, advantages, the
    /// policy-improvement steps on Θ (and log σ), V_φ's fit, the scheduled evaluation.
    pub(super) fn main_step(&mut self, task: &Task) -> Result<IterMetrics, LearnError> {
        let started = crate::run::Started::now();
        let s = self.cfg.ppo.clone();
        let bounds = self.main_phase_bounds(task, self.main_iter + 1);
        let mut params = self.params().clone();
        let log_std = self.current_log_std();
        let lr_theta = self.learning_rates(&params);

        // Algorithm 2 line 2: N̄ new rollouts of π_θk (eq. 6).
        let lcs_now = params.to_lcs();
        let rollouts = self.rollouts(task, &lcs_now, &bounds, &log_std)?;
        self.env_steps += rollouts.episodes.iter().map(|e| e.len()).sum::<usize>();

        // μ_old and the improvement steps' μ_Θ: re-solves warm from the rollout's own
        // solution (`resolve = "rollout"`) or cold (`"cold"`).
        let mut settings = self.cfg.mpc.clone();
        if s.resolve == Resolve::Rollout && s.resolve_mu_warm > 0.0 {
            settings.native.mu_init_warm = s.resolve_mu_warm;
        }
        // The solutions PPO differentiates are converged at least to `ppo.resolve_tol`.
        settings.native.tol = settings.native.tol.min(s.resolve_tol);
        solver_for(&settings)?; // an unknown name fails here, not in a worker
        let make = move || solver_for(&settings).expect("checked above");
        let ctx = MpcContext {
            weights: self.planner_weights(task),
            horizon: self.cfg.mpc.horizon,
            eps: self.cfg.mpc.epsilon,
            bounds: &bounds,
            make_solver: &make,
            grad_barrier: s.grad_barrier,
            grad_bounds: s.learn_bounds,
            grad_cost: &s.learn_cost,
        };

        // Algorithm 2 line 3: A_t by GAE (eq. 5; or a group estimator), R_t = GAE's A_t + V(x_t).
        let mut batch = self.batch(task, &rollouts, &ctx, &params, &log_std)?;

        // Algorithm 2 lines 4–7: N̄_p policy-improvement steps on L_c (eq. 7).
        let mut update = self.improve(
            &ctx,
            &mut params,
            &log_std,
            &batch,
            &lr_theta,
            task.action_bound,
        )?;
        // `learn_bounds`: the policy after the update plans within its new bounds.
        let bounds = update.bounds.clone().unwrap_or_else(|| bounds.clone());
        let after = self.loss_after(&ctx, &params, &log_std, &batch, &mut update, &bounds)?;
        self.adopt(params, &mut update);

        // Algorithm 2 lines 8–9: fit V_φ by MSE to R_t.
        let value_loss = self.fit_value(&mut batch)?;
        let lcs_new = self.params().to_lcs();
        let train_loss = lcs::violation_loss(&lcs_new, &batch.vio_data, &self.cfg.vio)?;
        let i = self.iter;
        self.iter += 1;
        self.main_iter += 1;

        // Evaluate on the fixed goals with the updated model (the mean action, no noise).
        let last = self.is_done();
        let eval_cfg = TrainConfig {
            mpc: self.mpc_settings(),
            ..self.cfg.clone()
        };
        let eval = scheduled_evaluation(task, &lcs_new, &eval_cfg, &bounds, self.iter, last)?;
        let n_last = batch
            .samples
            .len()
            .div_ceil(s.minibatch)
            .min(update.clip_fracs.len());
        let tail = |v: &[f64]| mean(&v[v.len() - n_last..]);
        let tally = Tally {
            started,
            train_loss,
            mpc_failures: rollouts.mpc_failures + batch.failures + update.failures,
            sim_failures: rollouts.sim_failures,
            rollout_success: rollouts.success_rate(),
            cpu: rollouts.cpu,
        };
        let m = IterMetrics {
            ppo_loss: Some(tail(&update.ppo_losses)),
            clip_fraction: Some(tail(&update.clip_fracs)),
            approx_kl: Some(tail(&update.kls)),
            value_loss: Some(value_loss),
            sigma: Some(mean(&log_std.iter().map(|l| l.exp()).collect::<Vec<_>>())),
            diagnostics: {
                let mut d = diagnostics(&rollouts, &batch, &update, &after);
                d.append(&mut self.handover_diag);
                d
            },
            ..tally.metrics(i, &self.clock, self.env_steps, eval, &mut self.spent)
        };
        self.metrics.push(m.clone());
        Ok(m)
    }

    /// The same batch after the update (its fresh samples, at the new θ, bounds and cost
    /// weights): has the surrogate improved, and how far did π move? With the natural step,
    /// also its figures in `update`.
    fn loss_after(
        &self,
        ctx: &MpcContext<'_>,
        params: &LcsParams,
        log_std: &[f64],
        batch: &Batch,
        update: &mut Update,
        bounds: &Bounds,
    ) -> Result<ppo::PpoLoss, LearnError> {
        let s = &self.cfg.ppo;
        let after_ls = match s.sigma_mode {
            SigmaMode::Schedule => log_std.to_vec(),
            SigmaMode::Learned => update.log_std.clone(),
        };
        let fresh: Vec<&Sample> = batch.samples[..batch.n_fresh].iter().collect();
        let ctx = MpcContext {
            bounds,
            // `learn_cost`: and with its new weights.
            weights: update.cost.clone().unwrap_or_else(|| ctx.weights.clone()),
            ..*ctx
        };
        let after = ppo::ppo_loss(&ctx, params, &after_ls, &fresh, s.clip, false)?;
        if s.optimizer == Optimizer::Natural {
            update.ppo_losses.push(after.loss);
            update.clip_fracs.push(after.clip_fraction);
            update.kls.push(after.approx_kl);
        }
        Ok(after)
    }

    /// The run takes the update's θ = [Θ, log σ], and its bounds and cost weights if learned.
    fn adopt(&mut self, params: LcsParams, update: &mut Update) {
        self.theta = std::mem::take(&mut update.theta);
        self.params = Some(params);
        self.log_std = std::mem::take(&mut update.log_std);
        if update.bounds.is_some() {
            self.main_bounds = update.bounds.clone();
        }
        if update.cost.is_some() {
            self.plan_cost = update.cost.clone();
        }
    }

    /// Algorithm 2 lines 8–9: V_φ fitted by MSE to R_t; the batch's episodes kept for reuse
    /// (`ppo.reuse_iters`). Returns the value loss.
    fn fit_value(&mut self, batch: &mut Batch) -> Result<f64, LearnError> {
        let s = &self.cfg.ppo;
        let value_loss = self.value.fit(
            &batch.feats,
            &batch.returns,
            s.value_epochs,
            s.value_minibatch,
            seeds::derive(self.cfg.seed, Purpose::Value, self.iter as u64, 0),
        )?;
        if s.reuse_iters > 0 {
            self.replay.push(std::mem::take(&mut batch.kept));
            let excess = self.replay.len().saturating_sub(s.reuse_iters);
            self.replay.drain(..excess);
        }
        Ok(value_loss)
    }
}
