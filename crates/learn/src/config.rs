//! The configuration of a training run: one TOML file, every key with a default (the
//! baseline's settings, SPEC §2–3, §5), unknown keys rejected with their name.

use serde::{Deserialize, Serialize};

use crate::LearnError;

/// Which training method a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Violation loss only (Jin & Posa; the paper's Algorithm 1 alone).
    Vio,
    /// LCS-RL: the warm-up (Algorithm 1) then PPO through the MPC (Algorithm 2).
    LcsRl,
    /// Algorithm 2 from the initial parameters, without warm-up (the PPO-only baseline).
    Ppo,
    /// PDDM: an MLP ensemble planned through by filtered MPPI (SPEC §8, `crate::pddm`).
    Pddm,
}

impl std::str::FromStr for Method {
    type Err = LearnError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "vio" => Ok(Method::Vio),
            "lcs-rl" => Ok(Method::LcsRl),
            "ppo" => Ok(Method::Ppo),
            "pddm" => Ok(Method::Pddm),
            other => Err(LearnError::Config(format!(
                "unknown method {other:?} (known: vio, lcs-rl, ppo, pddm)"
            ))),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Method::Vio => "vio",
            Method::LcsRl => "lcs-rl",
            Method::Ppo => "ppo",
            Method::Pddm => "pddm",
        })
    }
}

/// The whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// A built-in task name (`cube`, `cube-real`) or a path to a task TOML file.
    pub task: String,
    pub method: Method,
    pub seed: u64,
    pub lcs: LcsInit,
    pub warmup: Warmup,
    pub mpc: MpcSettings,
    pub vio: lcs::VioConfig,
    pub eval: EvalSettings,
    /// Algorithm 2 (methods `lcs-rl`, `ppo`).
    pub ppo: crate::ppo::PpoSettings,
    /// The PDDM baseline (method `pddm`).
    pub pddm: crate::pddm::PddmSettings,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            task: "cube".into(),
            method: Method::Vio,
            seed: 0,
            lcs: LcsInit::default(),
            warmup: Warmup::default(),
            mpc: MpcSettings::default(),
            vio: lcs::VioConfig::default(),
            eval: EvalSettings::default(),
            ppo: crate::ppo::PpoSettings::default(),
            pddm: crate::pddm::PddmSettings::default(),
        }
    }
}

/// The learned model's shape and initialisation (SPEC §1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LcsInit {
    /// nλ, the number of complementarity variables.
    pub n_lambda: usize,
    /// s in F = G Gᵀ + s·I + H − Hᵀ.
    pub s: f64,
    /// Learn c (the baseline fixes c = 0).
    pub learn_c: bool,
    /// Initial entries of Θ uniform in ± this.
    pub init_scale: f64,
}

impl LcsInit {
    /// The learned LCS's dimensions on the TriFinger task: nx = 9, nu = 6, nλ = `n_lambda`.
    pub fn dims(&self) -> lcs::LcsDims {
        lcs::LcsDims {
            nx: trifinger::NX,
            nu: trifinger::NU,
            nl: self.n_lambda,
        }
    }

    /// All-zero parameters of the configured shape (Θ's layout and length).
    pub fn zeros(&self) -> lcs::LcsParams {
        lcs::LcsParams::zeros(self.dims(), self.s, self.learn_c)
    }
}

impl Default for LcsInit {
    fn default() -> Self {
        Self {
            n_lambda: 5,
            s: 0.1,
            learn_c: false,
            init_scale: 1e-3,
        }
    }
}

/// Algorithm 1's schedule (SPEC §5: the baseline's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Warmup {
    /// Rollouts of the uniform random policy before the first fit.
    pub random_rollouts: usize,
    /// Violation-loss epochs of the first fit.
    pub random_epochs: usize,
    /// Iterations of collect-then-fit.
    pub iterations: usize,
    /// MPC rollouts collected per iteration (N).
    pub rollouts_per_iter: usize,
    /// Violation-loss epochs per iteration (N_p).
    pub epochs_per_iter: usize,
    /// The buffer keeps the latest this many rollouts.
    pub buffer_rollouts: usize,
    /// Std of the Gaussian exploration noise added to MPC actions during collection (m).
    pub explore_std: f64,
    /// Trust-region input bounds: mean ± k_std·growth^iter × std of the buffer's actions,
    /// intersected with the robot's bounds. `false` uses the robot's bounds alone.
    pub trust_region: bool,
    pub trust_k_std: f64,
    pub trust_growth: f64,
    /// Widen the trust region so that it always contains u = 0 (a fingertip may stop).
    /// The baseline's region does not: once the buffer's mean action is far from zero, a
    /// finger is forced to keep moving one way and sweeps into the object's path.
    pub trust_include_zero: bool,
}

impl Default for Warmup {
    fn default() -> Self {
        Self {
            random_rollouts: 5,
            random_epochs: 400,
            iterations: 35,
            rollouts_per_iter: 5,
            epochs_per_iter: 15,
            buffer_rollouts: 200,
            explore_std: 0.0,
            trust_region: true,
            trust_k_std: 0.9,
            trust_growth: 1.001,
            trust_include_zero: false,
        }
    }
}

/// LCS-MPC settings (SPEC §3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcSettings {
    pub horizon: usize,
    /// Relaxation ε of λ∘s = ε·1.
    pub epsilon: f64,
    /// `native` or `ipopt`.
    pub solver: String,
    /// The native solver's initial barrier parameter when warm-started from the previous
    /// plan (a small value stays near the previous local optimum; IPOPT restarts at 0.1).
    pub native_mu_warm: f64,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            horizon: 5,
            epsilon: 1e-5,
            solver: "native".into(),
            native_mu_warm: 0.1,
        }
    }
}

/// Evaluation during training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSettings {
    /// Number of fixed, seeded goals evaluated at every iteration.
    pub n_goals: usize,
    /// Seed of the goal set (independent of the run's seed, so runs compare on the same goals).
    pub seed: u64,
    /// Evaluate every this many iterations (the last iteration is always evaluated).
    pub every: usize,
}

impl Default for EvalSettings {
    fn default() -> Self {
        Self {
            n_goals: 100,
            seed: 2024,
            every: 1,
        }
    }
}

impl TrainConfig {
    /// Parses a TOML configuration; an unknown or mistyped key is named in the error.
    pub fn from_toml_str(text: &str) -> Result<Self, LearnError> {
        let cfg: TrainConfig =
            toml::from_str(text).map_err(|e| LearnError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn from_file(path: &std::path::Path) -> Result<Self, LearnError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| LearnError::Config(format!("reading {}: {e}", path.display())))?;
        Self::from_toml_str(&text)
            .map_err(|e| LearnError::Config(format!("{}: {e}", path.display())))
    }

    /// The fully resolved configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("configuration serialises")
    }

    /// Checks values that parse but make no sense, naming the key.
    pub fn validate(&self) -> Result<(), LearnError> {
        let bad = |key: &str, why: &str| Err(LearnError::Config(format!("{key}: {why}")));
        if self.lcs.n_lambda == 0 {
            return bad("lcs.n_lambda", "must be at least 1");
        }
        if !(self.lcs.s > 0.0 && self.lcs.s.is_finite()) {
            return bad("lcs.s", "must be positive");
        }
        if !(self.lcs.init_scale >= 0.0 && self.lcs.init_scale.is_finite()) {
            return bad("lcs.init_scale", "must be non-negative");
        }
        if self.mpc.horizon == 0 {
            return bad("mpc.horizon", "must be at least 1");
        }
        if !(self.mpc.epsilon > 0.0 && self.mpc.epsilon.is_finite()) {
            return bad("mpc.epsilon", "must be positive");
        }
        if !["native", "ipopt"].contains(&self.mpc.solver.as_str()) {
            return bad(
                "mpc.solver",
                &format!(
                    "unknown solver {:?} (known: native, ipopt)",
                    self.mpc.solver
                ),
            );
        }
        if self.warmup.rollouts_per_iter == 0 && self.warmup.iterations > 0 {
            return bad("warmup.rollouts_per_iter", "must be at least 1");
        }
        if self.warmup.buffer_rollouts == 0 {
            return bad("warmup.buffer_rollouts", "must be at least 1");
        }
        if !(self.warmup.explore_std >= 0.0 && self.warmup.explore_std.is_finite()) {
            return bad("warmup.explore_std", "must be non-negative");
        }
        if !(self.warmup.trust_k_std > 0.0 && self.warmup.trust_growth > 0.0) {
            return bad("warmup.trust_k_std / trust_growth", "must be positive");
        }
        if !(self.mpc.native_mu_warm > 0.0 && self.mpc.native_mu_warm.is_finite()) {
            return bad("mpc.native_mu_warm", "must be positive");
        }
        if self.eval.every == 0 {
            return bad("eval.every", "must be at least 1");
        }
        self.ppo.validate()?;
        self.pddm.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_toml() {
        let c = TrainConfig::default();
        assert_eq!(TrainConfig::from_toml_str(&c.to_toml()).unwrap(), c);
    }

    #[test]
    fn unknown_key_is_named() {
        let e = TrainConfig::from_toml_str("[warmup]\niterationz = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("iterationz"), "{e}");
    }

    #[test]
    fn wrong_type_is_named() {
        let e = TrainConfig::from_toml_str("[mpc]\nhorizon = \"five\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("horizon"), "{e}");
    }

    #[test]
    fn bad_value_is_named() {
        let e = TrainConfig::from_toml_str("[mpc]\nsolver = \"osqp\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("mpc.solver"), "{e}");
    }
}
