//! PDDM, the deep model-based baseline (Nagabandi et al., CoRL 2019; docs/reference.md §8).
//!
//! ```text
//! iteration 0:  `warmup.random_rollouts` random rollouts
//! iteration i:  `warmup.rollouts_per_iter` rollouts of filtered MPPI through the ensemble
//! every iteration: fit the K MLPs on all data so far (Adam, `pddm.epochs` epochs),
//!                  evaluate the MPPI planner on the fixed goal set (the other methods'
//!                  goals and schedule, `eval.*`)
//! ```
//!
//! The data schedule is the violation-loss run's (`warmup.random_rollouts`,
//! `warmup.rollouts_per_iter`, `warmup.iterations`), so curves compare at equal minutes of
//! data.
//!
//! Training uses candle (candle-core/candle-nn 0.11.1). The planner's batched forward pass
//! (N × K MLP evaluations per horizon step) runs either through candle or through a plain
//! Rust loop over the same `f32` weights (`pddm.forward = "candle" | "rust"`); both were
//! measured with `lcsrl bench pddm` (docs/benchmarks.md) and the default is the faster one there:
//! `candle` (its gemm kernels beat the auto-vectorised plain loop several times over at
//! N = 700, rows × 250 × 250).
//!
//! Every random draw comes from generators seeded by (seed, purpose, iteration, index), and
//! the run's state between iterations is [`PddmRun`]'s fields (ensemble weights as `f32`,
//! which JSON round-trips exactly; all data), so a resumed run repeats an uninterrupted one.
//! Adam's moments restart at every fit (the weights carry over).

pub mod ensemble;
pub mod mppi;
pub mod run;

use serde::{Deserialize, Serialize};

pub use ensemble::{Ensemble, FitSettings};
pub use mppi::{BatchDynamics, Mppi, MppiSettings, Objective};
pub use run::{collect_mppi, evaluate_pddm, EnsembleDynamics, PddmRun, TaskObjective};

/// The `[pddm]` section of the training TOML (docs/reference.md §8's values by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PddmSettings {
    /// Ensemble size K.
    pub ensemble: usize,
    /// Hidden layer widths (ReLU).
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub lr: f64,
    pub batch: usize,
    /// Epochs over all data per iteration.
    pub epochs: usize,
    /// MPPI horizon H.
    pub horizon: usize,
    /// MPPI samples N.
    pub samples: usize,
    /// MPPI noise σ (normalised action units, a = u / action_bound).
    pub sigma: f64,
    /// MPPI filter β.
    pub beta: f64,
    /// MPPI reward weight κ.
    pub kappa: f64,
    /// The planner's forward pass: `candle` or `rust`.
    pub forward: String,
}

impl Default for PddmSettings {
    fn default() -> Self {
        let m = MppiSettings::default();
        Self {
            ensemble: 3,
            hidden: vec![250, 250],
            lr: 1e-3,
            batch: 512,
            epochs: 40,
            horizon: m.horizon,
            samples: m.samples,
            sigma: m.sigma,
            beta: m.beta,
            kappa: m.kappa,
            forward: "candle".into(),
        }
    }
}

impl PddmSettings {
    pub fn mppi(&self) -> MppiSettings {
        MppiSettings {
            horizon: self.horizon,
            samples: self.samples,
            sigma: self.sigma,
            beta: self.beta,
            kappa: self.kappa,
        }
    }

    pub fn fit(&self) -> FitSettings {
        FitSettings {
            lr: self.lr,
            batch: self.batch,
            epochs: self.epochs,
        }
    }

    /// Whether the planner's forward pass uses candle.
    pub fn candle_forward(&self) -> bool {
        self.forward == "candle"
    }

    /// Checks every value's range, naming the key and the allowed range.
    pub fn validate(&self) -> Result<(), crate::LearnError> {
        use crate::config::{check_int, check_real, Range, MAX_COUNT};
        let bad = |why: String| Err(crate::LearnError::Config(why));
        check_int("pddm.ensemble", self.ensemble, 1, 100)?;
        if self.hidden.len() > 16 {
            return bad(format!(
                "pddm.hidden: {} layers, at most 16 are allowed",
                self.hidden.len()
            ));
        }
        for (i, &h) in self.hidden.iter().enumerate() {
            check_int(&format!("pddm.hidden[{i}]"), h, 1, 10_000)?;
        }
        check_real("pddm.lr", self.lr, Range::open_closed(0.0, 1.0))?;
        check_int("pddm.batch", self.batch, 1, 10 * MAX_COUNT)?;
        check_int("pddm.epochs", self.epochs, 0, MAX_COUNT)?;
        check_int("pddm.horizon", self.horizon, 1, 200)?;
        check_int("pddm.samples", self.samples, 1, MAX_COUNT)?;
        check_real("pddm.sigma", self.sigma, Range::closed(0.0, 100.0))?;
        check_real("pddm.beta", self.beta, Range::open_closed(0.0, 1.0))?;
        check_real("pddm.kappa", self.kappa, Range::closed(0.0, 1e6))?;
        if !["candle", "rust"].contains(&self.forward.as_str()) {
            return bad(format!(
                "pddm.forward: unknown backend {:?} (known: candle, rust)",
                self.forward
            ));
        }
        self.mppi().validate().map_err(crate::LearnError::Config)
    }
}
