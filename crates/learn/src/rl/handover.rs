//! From the warm-up to the main phase: Θ_M, the model the main phase starts from.

use std::collections::BTreeMap;

use lcs::LcsParams;
use trifinger::Task;

use crate::policy::Bounds;
use crate::seeds::{self, Purpose};
use crate::vio::VioRun;
use crate::LearnError;

use super::RlRun;

impl RlRun {
    /// Θ_M, the model the main phase starts from: the warm-up's, or the best on the fixed
    /// goals (within the main phase's `bounds`) of the warm-up's, K refits of its buffer from
    /// other initial Θ (`ppo.handover_fits` = K) and its models at its evaluations
    /// (`ppo.handover_best`); no new data. Also the diagnostics: each candidate's success
    /// (`handover_success_k`: k = 0 the warm-up's, then the refits, then the evaluated
    /// iterates) and the one chosen (`handover_chosen`, and `handover_iter` for an iterate).
    pub(super) fn handover_model(
        &self,
        task: &Task,
        v: &mut VioRun,
        bounds: &Bounds,
    ) -> Result<(LcsParams, BTreeMap<String, f64>), LearnError> {
        let own = v.params().clone();
        let k = self.cfg.ppo.handover_fits;
        let mut diag = BTreeMap::new();
        if k == 0 && self.warmup_snapshots.is_empty() {
            return Ok((own, diag));
        }
        let mut candidates = vec![own];
        if k > 0 {
            candidates.extend(self.refits(v, k)?);
        }
        let n_fitted = candidates.len();
        let mut iters = Vec::new();
        for (i, theta) in &self.warmup_snapshots {
            if *theta != v.theta {
                let mut p = self.cfg.lcs.zeros();
                p.set_theta(theta)?;
                candidates.push(p);
                iters.push(*i);
            }
        }
        let settings = self.mpc_settings();
        let (mut best, mut best_s) = (0, f64::NEG_INFINITY);
        for (j, p) in candidates.iter().enumerate() {
            let r = crate::eval::evaluate(
                task,
                &p.to_lcs(),
                &settings,
                bounds,
                self.cfg.eval.seed,
                self.cfg.eval.n_goals,
            )?;
            diag.insert(format!("handover_success_{j}"), r.success_rate);
            if r.success_rate > best_s {
                (best, best_s) = (j, r.success_rate);
            }
        }
        diag.insert("handover_chosen".into(), best as f64);
        if best >= n_fitted {
            diag.insert("handover_iter".into(), iters[best - n_fitted] as f64);
        }
        Ok((candidates.swap_remove(best), diag))
    }

    /// `ppo.handover_fits` = K: the violation loss fitted K more times to the warm-up's
    /// buffer, each from another initial Θ and for as many epochs as the warm-up's fits summed.
    fn refits(&self, v: &VioRun, k: usize) -> Result<Vec<LcsParams>, LearnError> {
        let w = &self.cfg.warmup;
        // As many epochs as the warm-up's fits had in all.
        let epochs = w.random_epochs + v.iter.saturating_sub(1) * w.epochs_per_iter;
        let data = lcs::Dataset::new(
            trifinger::NX,
            trifinger::NU,
            &v.buffer.transitions(w.mirrored()),
        )?;
        let dims = self.cfg.lcs.dims();
        let tie = self.cfg.lcs.tie();
        let mut out = Vec::with_capacity(k);
        for j in 1..=k as u64 {
            let mut p = LcsParams::random(
                dims,
                self.cfg.lcs.s,
                self.cfg.lcs.learn_c,
                self.cfg.lcs.init_scale,
                seeds::derive(self.cfg.seed, Purpose::Init, 1, j),
            );
            if let Some(m) = &tie {
                m.symmetrize(&mut p)?;
            }
            lcs::train_tied(
                &mut p,
                &data,
                epochs,
                &self.cfg.vio,
                seeds::derive(self.cfg.seed, Purpose::Train, v.iter as u64, j),
                tie.as_ref(),
            )?;
            out.push(p);
        }
        Ok(out)
    }
}
