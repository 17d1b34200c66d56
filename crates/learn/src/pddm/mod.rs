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
//! (N × K MLP evaluations per horizon step) runs either through candle's matrix kernel, the
//! `gemm` crate called directly on one thread ([`Mlp::forward_gemm`](ensemble::Mlp::forward_gemm),
//! the same bits as candle's tensors), or through a plain Rust loop over the same `f32`
//! weights (`pddm.forward = "candle" | "rust"`); both were measured with `lcsrl bench pddm`
//! (docs/benchmarks.md) and the default is the faster one there: `candle` (its gemm kernels
//! beat the auto-vectorised plain loop several times over at N = 700, rows × 250 × 250).
//! Evaluations and rollouts run their episodes in parallel, one planner per thread: candle's
//! tensors there would nest its own thread pools inside, whose spinning workers took half the
//! CPU of a 2-thread evaluation.
//!
//! Every random draw comes from generators seeded by (seed, purpose, iteration, index), and
//! the run's state between iterations is [`PddmRun`]'s fields (ensemble weights as `f32`,
//! which JSON round-trips exactly; all data), so a resumed run repeats an uninterrupted one.
//! Adam's moments restart at every fit (the weights carry over).

pub mod ensemble;
pub mod mppi;
pub mod run;

use options::Options;
use serde::{Deserialize, Serialize};

use crate::config::MAX_COUNT;

pub use ensemble::{Ensemble, FitSettings};
pub use mppi::{BatchDynamics, Mppi, MppiSettings, Objective};
pub use run::{collect_mppi, evaluate_pddm, EnsembleDynamics, PddmRun, TaskObjective};

/// The `[pddm]` section of the training TOML (docs/reference.md §8's values by default);
/// each option's doc, default and range declared on its field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "pddm")]
pub struct PddmSettings {
    /// Ensemble size K.
    #[option(default = 3, range = "[1, 100]")]
    pub ensemble: usize,
    /// Hidden layer widths (ReLU): at most 16 layers, each of 1 to 10 000 units.
    #[option(default = vec![250, 250])]
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    #[option(default = 1e-3, range = "(0.0, 1.0]")]
    pub lr: f64,
    /// Transitions per minibatch of the fit.
    #[option(default = 512, range = "[1, 10 * MAX_COUNT]")]
    pub batch: usize,
    /// Epochs over all data per iteration.
    #[option(default = 40, range = "[0, MAX_COUNT]")]
    pub epochs: usize,
    /// MPPI horizon H.
    #[option(default = 7, range = "[1, mpc::problem::MAX_HORIZON]")]
    pub horizon: usize,
    /// MPPI samples N.
    #[option(default = 700, range = "[1, MAX_COUNT]")]
    pub samples: usize,
    /// MPPI noise σ (normalised action units, a = u / action_bound).
    #[option(default = 0.9, range = "[0.0, 100.0]")]
    pub sigma: f64,
    /// MPPI filter β.
    #[option(default = 0.7, range = "(0.0, 1.0]")]
    pub beta: f64,
    /// MPPI reward weight κ.
    #[option(default = 10.0, range = "[0.0, 1e6]")]
    pub kappa: f64,
    /// The planner's forward pass: `"candle"` or `"rust"` (the same f32 weights).
    #[option(default = Forward::Candle)]
    pub forward: Forward,
}

/// The planner's forward pass through the ensemble (`pddm.forward`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Forward {
    /// candle's batched matrix kernel (`gemm`, one thread per planner; the faster one
    /// measured, docs/benchmarks.md).
    Candle,
    /// A plain Rust loop.
    Rust,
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
        self.forward == Forward::Candle
    }

    /// Checks every value's range, naming the key and the allowed range.
    pub fn validate(&self) -> Result<(), crate::LearnError> {
        let bad = |why: String| Err(crate::LearnError::Config(why));
        self.check_ranges()?;
        if self.hidden.len() > 16 {
            return bad(format!(
                "pddm.hidden: {} layers, at most 16 are allowed",
                self.hidden.len()
            ));
        }
        for (i, &h) in self.hidden.iter().enumerate() {
            crate::config::check_int(&format!("pddm.hidden[{i}]"), h, 1, 10_000)?;
        }
        self.mppi().validate().map_err(crate::LearnError::Config)
    }
}
