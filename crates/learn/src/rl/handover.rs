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
    /// Θ_M, the model the main phase starts from: the warm-up's, or with `ppo.handover_fits`
    /// = K the best on the fixed goals (within the main phase's `bounds`) of the warm-up's and
    /// K refits of its buffer from other initial Θ (no new data). Also the diagnostics: each
    /// candidate's success (`handover_success_k`, k = 0 the warm-up's) and the one chosen.
    pub(super) fn handover_model(
        &self,
        task: &Task,
        v: &mut VioRun,
        bounds: &Bounds,
    ) -> Result<(LcsParams, BTreeMap<String, f64>), LearnError> {
        let own = v.params().clone();
        let k = self.cfg.ppo.handover_fits;
        let mut diag = BTreeMap::new();
        if k == 0 {
            return Ok((own, diag));
        }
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
        let mut candidates = vec![own];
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
            candidates.push(p);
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
        Ok((candidates.swap_remove(best), diag))
    }
}
