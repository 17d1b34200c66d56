//! The configuration of a training run: one TOML file, every key with a default (the
//! baseline's settings, docs/reference.md §2–3, §5), unknown keys rejected with their name.

use options::Options;
use serde::{Deserialize, Serialize};

use crate::LearnError;

pub mod legacy;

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
    /// PDDM: an MLP ensemble planned through by filtered MPPI (docs/reference.md §8, `crate::pddm`).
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

/// The whole run: its task, method and seed, and one section per part of the method. Every
/// option is declared once, on its field (doc, default, range; `options::Options`), and the
/// options reference docs/options.md is generated from the declarations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "")]
pub struct TrainConfig {
    /// A built-in task name (`cube`, `cube-real`, the objects) or a path to a task TOML file.
    #[option(default = "cube".into())]
    pub task: String,
    /// `vio` (violation loss only, Algorithm 1), `lcs-rl`, `ppo` (PPO only) or `pddm`.
    #[option(default = Method::Vio)]
    pub method: Method,
    /// The run's seed: every random draw derives from it.
    #[option(default = 0, range = "[0, TOML_INT_MAX]")]
    pub seed: u64,
    #[option(section)]
    pub lcs: LcsInit,
    #[option(section)]
    pub warmup: Warmup,
    #[option(section)]
    pub mpc: MpcSettings,
    #[option(section)]
    pub vio: lcs::VioConfig,
    #[option(section)]
    pub eval: EvalSettings,
    /// Algorithm 2 (methods `lcs-rl`, `ppo`).
    #[option(section)]
    pub ppo: crate::ppo::PpoSettings,
    /// The PDDM baseline (method `pddm`).
    #[option(section)]
    pub pddm: crate::pddm::PddmSettings,
}

/// The largest integer a TOML file holds (2^63 − 1): the range of seeds.
pub const TOML_INT_MAX: u64 = i64::MAX as u64;

/// The learned model's shape and initialisation (docs/reference.md §1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "lcs")]
pub struct LcsInit {
    /// nλ, the number of complementarity variables.
    #[option(default = 5, range = "[1, 100]")]
    pub n_lambda: usize,
    /// s in F = G Gᵀ + s·I + H − Hᵀ.
    #[option(default = 0.1, range = "(0.0, 1e3]")]
    pub s: f64,
    /// Learn c (the baseline fixes c = 0).
    #[option(default = false)]
    pub learn_c: bool,
    /// Initial entries of Θ uniform in ± this.
    #[option(default = 1e-3, range = "[0.0, 10.0]")]
    pub init_scale: f64,
    /// Keep Θ exactly mirror-equivariant (`lcs::mirror`): the task's reflection on x and u,
    /// the contact variables paired (0 1)(2 3)…, Θ projected onto the symmetric parameters at
    /// the start and after every violation-loss and PPO step. Only for mirror-symmetric tasks.
    /// Absent: resolved when the run is made, like `warmup.mirror_data` (on for `lcs-rl` on a
    /// mirror-symmetric task, off otherwise; docs/results.md, issue 14's seventh round).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror_tied: Option<bool>,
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

    /// The reflection Θ is tied to (`mirror_tied`), or None.
    pub fn tie(&self) -> Option<lcs::LcsMirror> {
        (self.mirror_tied == Some(true)).then(|| trifinger_mirror(self.n_lambda))
    }
}

/// The TriFinger task's reflection (`trifinger::symmetry`) as an LCS reflection with nλ
/// contact variables paired.
pub fn trifinger_mirror(n_lambda: usize) -> lcs::LcsMirror {
    use trifinger::symmetry::{mirror_action, mirror_state};
    let x = lcs::SignedPerm::of_map(trifinger::NX, |v| mirror_state(v).to_vec())
        .expect("the state's reflection is a signed permutation");
    let u = lcs::SignedPerm::of_map(trifinger::NU, |v| mirror_action(v).to_vec())
        .expect("the action's reflection is a signed permutation");
    lcs::LcsMirror::with_paired_lambdas(x, u, n_lambda)
}

/// The random phase's policy ([`Warmup::random_policy`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RandomPolicy {
    /// Each action uniform in ±action_bound.
    #[default]
    Uniform,
    /// Pushes toward random points, with uniform noise.
    Push,
}

/// Algorithm 1's schedule (docs/reference.md §5: the baseline's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "warmup")]
pub struct Warmup {
    /// Rollouts of the random policy before the first fit (at least 1 but for `ppo`).
    #[option(default = 5, range = "[0, MAX_COUNT]")]
    pub random_rollouts: usize,
    /// The random phase's policy: `"uniform"` (each action uniform in ±action_bound, the
    /// paper's) or `"push"` (a fingertip pushes the object through its centre toward a
    /// random point of the paper's goal range (±6 cm), independent of the episode's goal, with uniform noise
    /// of half the bound on every action: contacts in every push direction; issue 38).
    #[option(default = RandomPolicy::Uniform)]
    pub random_policy: RandomPolicy,
    /// Violation-loss epochs of the first fit.
    #[option(default = 400, range = "[0, MAX_COUNT]")]
    pub random_epochs: usize,
    /// Iterations of collect-then-fit.
    #[option(default = 35, range = "[0, MAX_COUNT]")]
    pub iterations: usize,
    /// MPC rollouts collected per iteration (N; at least 1 when `iterations` > 0).
    #[option(default = 5, range = "[0, MAX_COUNT]")]
    pub rollouts_per_iter: usize,
    /// Violation-loss epochs per iteration (N_p).
    #[option(default = 15, range = "[0, MAX_COUNT]")]
    pub epochs_per_iter: usize,
    /// The buffer keeps the latest this many rollouts.
    #[option(default = 200, range = "[1, MAX_COUNT]")]
    pub buffer_rollouts: usize,
    /// Std of the Gaussian exploration noise added to MPC actions during collection (m).
    #[option(default = 0.0, range = "[0.0, 1.0]")]
    pub explore_std: f64,
    /// The MPC that collects the warm-up's rollouts weighs the object's yaw (`obj_yaw` and
    /// `final_obj_yaw` of the planner's weights, `[mpc.plan_cost]` on the task's) this many
    /// times, so that it attempts the goals' turns and its data hold them. Only the
    /// collection: the evaluations, the main phase and the saved model plan with the weights
    /// unscaled (issue 38).
    #[option(default = 1.0, range = "(0.0, 100.0]")]
    pub collect_yaw_scale: f64,
    /// Trust-region input bounds: mean ± k_std·growth^iter × std of the buffer's actions,
    /// intersected with the robot's bounds. `false` uses the robot's bounds alone.
    #[option(default = true)]
    pub trust_region: bool,
    /// The trust region's k_std.
    #[option(default = 0.9, range = "(0.0, 1e3]")]
    pub trust_k_std: f64,
    /// The trust region's growth per iteration.
    #[option(default = 1.001, range = "(0.0, 10.0]")]
    pub trust_growth: f64,
    /// Widen the trust region so that it always contains u = 0 (a fingertip may stop).
    /// The baseline's region does not: once the buffer's mean action is far from zero, a
    /// finger is forced to keep moving one way and sweeps into the object's path.
    #[option(default = false)]
    pub trust_include_zero: bool,
    /// The trust region for MPC iterations 1..=this only, the robot's bounds after it (0: the
    /// trust region on every iteration, the baseline's), so that the warm-up's last
    /// iterations collect and fit data within the bounds LCS-RL's main phase plans with.
    #[option(default = 0, range = "[0, MAX_COUNT]")]
    pub trust_until_iter: usize,
    /// Fit the violation loss to the buffer's transitions and their reflections in the
    /// x–z plane (`trifinger::symmetry`: y → −y, fingertips 1 and 2 swapped), and centre the
    /// trust region on both: the data of every direction serve its mirror image too. Only
    /// for tasks whose object is mirror-symmetric (checked when the run starts). Absent: set
    /// when the run is made ([`TrainConfig::resolve_for`]) — on for `lcs-rl` on a
    /// mirror-symmetric task, off otherwise —, and written so in its config.toml.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror_data: Option<bool>,
}

/// The methods that use the task's mirror symmetry by default on a mirror-symmetric task
/// (`warmup.mirror_data` and `lcs.mirror_tied` absent): LCS-RL (docs/results.md, issue 14's
/// sixth and seventh rounds). The baselines stay the paper's.
pub const MIRROR_BY_DEFAULT: [Method; 1] = [Method::LcsRl];

impl Warmup {
    /// Whether the warm-up fits the reflected data (`mirror_data` as resolved; off where it
    /// was never resolved, as in checkpoints made before the key existed).
    pub fn mirrored(&self) -> bool {
        self.mirror_data == Some(true)
    }
}

/// LCS-MPC settings (docs/reference.md §3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "mpc")]
pub struct MpcSettings {
    /// H, the steps planned ahead.
    #[option(default = 5, range = "[1, mpc::problem::MAX_HORIZON]")]
    pub horizon: usize,
    /// Relaxation ε of λ∘s = ε·1.
    #[option(default = 1e-5, range = "(0.0, 1.0]")]
    pub epsilon: f64,
    /// The MPC's solver: `"native"` (this crate's interior point) or `"ipopt"`.
    #[option(default = Solver::Native)]
    pub solver: Solver,
    /// Plan min(H, steps left in the episode) steps ahead, so that the final cost C_f falls
    /// on the episode's last state, where success is judged (eq. 12), instead of beyond it.
    /// Off by default (the paper's MPC plans H steps ahead at every step).
    #[option(default = false)]
    pub shrink_horizon: bool,
    /// The native solver's options (`[mpc.native]`, [`mpc::NativeOptions`]; before issue 40
    /// the `mpc.native_*` keys, which still load: [`legacy`]).
    #[option(section)]
    pub native: mpc::NativeOptions,
    /// The planner's own cost weights (`[mpc.plan_cost]`): each key given replaces the
    /// task's `[cost]` weight of that name in the MPC's C and C_f (eq. 3) only. The reward
    /// (eq. 14) and the success test keep the task's weights. Empty by default: the MPC plans
    /// with the task's cost, as in the paper.
    #[serde(skip_serializing_if = "PlanCost::is_empty")]
    #[option(section)]
    pub plan_cost: PlanCost,
}

/// The MPC's solver (`mpc.solver`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Solver {
    /// The native interior point (`mpc::NativeSolver`, the `[mpc.native]` options).
    #[default]
    Native,
    /// IPOPT through `mpc::ipopt` (its default options).
    Ipopt,
}

impl Solver {
    /// Every solver, by name.
    pub const ALL: [Solver; 2] = [Solver::Native, Solver::Ipopt];

    /// The name a configuration gives it.
    pub fn name(self) -> &'static str {
        match self {
            Solver::Native => "native",
            Solver::Ipopt => "ipopt",
        }
    }
}

impl std::fmt::Display for Solver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Solver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("unknown solver {s:?} (known: native, ipopt)"))
    }
}

/// Weights of eq. 13 that the MPC plans with in place of the task's ([`MpcSettings::plan_cost`];
/// the keys of a task's `[cost]`, each optional).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "mpc.plan_cost")]
pub struct PlanCost {
    /// The planner's weight of fingertips to the object (in place of the task's `[cost] tip_obj`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[option(range = "[0.0, 1e9]")]
    pub tip_obj: Option<f64>,
    /// The planner's weight of the object's position (in place of the task's `[cost] obj_pos`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[option(range = "[0.0, 1e9]")]
    pub obj_pos: Option<f64>,
    /// The planner's weight of the object's yaw (in place of the task's `[cost] obj_yaw`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[option(range = "[0.0, 1e9]")]
    pub obj_yaw: Option<f64>,
    /// The planner's weight of ‖u‖² (in place of the task's `[cost] u`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[option(range = "[0.0, 1e9]")]
    pub u: Option<f64>,
    /// The planner's weight of fingertips to the object, final step (in place of the task's `[cost] final_tip_obj`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[option(range = "[0.0, 1e9]")]
    pub final_tip_obj: Option<f64>,
    /// The planner's weight of the object's position, final step (in place of the task's `[cost] final_obj_pos`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[option(range = "[0.0, 1e9]")]
    pub final_obj_pos: Option<f64>,
    /// The planner's weight of the object's yaw, final step (in place of the task's `[cost] final_obj_yaw`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[option(range = "[0.0, 1e9]")]
    pub final_obj_yaw: Option<f64>,
}

impl PlanCost {
    /// No weight replaced.
    pub fn is_empty(&self) -> bool {
        self.entries().iter().all(|(_, v)| v.is_none())
    }

    /// (key, value) in the order of a task's `[cost]`.
    fn entries(&self) -> [(&'static str, Option<f64>); 7] {
        [
            ("tip_obj", self.tip_obj),
            ("obj_pos", self.obj_pos),
            ("obj_yaw", self.obj_yaw),
            ("u", self.u),
            ("final_tip_obj", self.final_tip_obj),
            ("final_obj_pos", self.final_obj_pos),
            ("final_obj_yaw", self.final_obj_yaw),
        ]
    }

    /// Every weight replaced by `w`'s.
    pub fn from_weights(w: &trifinger::CostWeights) -> Self {
        Self {
            tip_obj: Some(w.tip_obj),
            obj_pos: Some(w.obj_pos),
            obj_yaw: Some(w.obj_yaw),
            u: Some(w.u),
            final_tip_obj: Some(w.final_tip_obj),
            final_obj_pos: Some(w.final_obj_pos),
            final_obj_yaw: Some(w.final_obj_yaw),
        }
    }

    /// The weights the MPC plans with: the task's, with the keys given here replaced.
    pub fn apply(&self, task: &trifinger::CostWeights) -> trifinger::CostWeights {
        trifinger::CostWeights {
            tip_obj: self.tip_obj.unwrap_or(task.tip_obj),
            obj_pos: self.obj_pos.unwrap_or(task.obj_pos),
            obj_yaw: self.obj_yaw.unwrap_or(task.obj_yaw),
            u: self.u.unwrap_or(task.u),
            final_tip_obj: self.final_tip_obj.unwrap_or(task.final_tip_obj),
            final_obj_pos: self.final_obj_pos.unwrap_or(task.final_obj_pos),
            final_obj_yaw: self.final_obj_yaw.unwrap_or(task.final_obj_yaw),
        }
    }
}

/// Evaluation during training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Options)]
#[serde(deny_unknown_fields, default)]
#[options(section = "eval")]
pub struct EvalSettings {
    /// Number of fixed, seeded goals evaluated at every iteration.
    #[option(default = 100, range = "[1, MAX_COUNT]")]
    pub n_goals: usize,
    /// Seed of the goal set (independent of the run's seed, so runs compare on the same goals).
    #[option(default = 2024, range = "[0, TOML_INT_MAX]")]
    pub seed: u64,
    /// Evaluate every this many iterations (the last iteration is always evaluated).
    #[option(default = 1, range = "[1, MAX_COUNT]")]
    pub every: usize,
}

/// The allowed range of a configuration value (declared on the option's field,
/// `#[option(range = ...)]`, or checked by [`check_real`] where it depends on another).
pub use options::Range;

/// `key = v` must be a finite number in `r`; the error names the key, the value and the range.
pub fn check_real(key: &str, v: f64, r: Range) -> Result<(), LearnError> {
    Ok(options::check_real(key, v, r)?)
}

/// `key = v` must be an integer in [lo, hi]; the error names the key, the value and the range.
pub fn check_int(key: &str, v: usize, lo: usize, hi: usize) -> Result<(), LearnError> {
    Ok(options::check_int(key, v as u64, lo as u64, hi as u64)?)
}

/// The most rollouts, goals or samples of one kind a run may ask for: far above any
/// experiment, low enough that a mistyped value is an error rather than an allocation that
/// cannot succeed or a run that never ends.
pub const MAX_COUNT: usize = 1_000_000;

/// The key that the TOML error at byte `offset` of `text` is about: `section.key` from the
/// line's `key =` and the last `[section]` header above it.
fn key_at(text: &str, offset: usize) -> Option<(String, usize)> {
    let offset = offset.min(text.len());
    let mut section = String::new();
    let mut start = 0;
    for (n, line) in text.split_inclusive('\n').enumerate() {
        let end = start + line.len();
        let t = line.trim();
        if t.starts_with('[') && !t.starts_with("[[") {
            section = t
                .trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string();
        }
        if offset < end || end == text.len() {
            let (key, _) = line.split_once('=')?;
            let key = key.trim();
            let bare = |c: char| c.is_ascii_alphanumeric() || "_-.".contains(c);
            if key.is_empty() || !key.chars().all(bare) {
                return None;
            }
            let full = if section.is_empty() {
                key.to_string()
            } else {
                format!("{section}.{key}")
            };
            return Some((full, n + 1));
        }
        start = end;
    }
    None
}

impl TrainConfig {
    /// Parses a TOML configuration; an unknown or mistyped key is named in the error.
    pub fn from_toml_str(text: &str) -> Result<Self, LearnError> {
        if let Some(cfg) = legacy::from_old_toml(text)? {
            cfg.validate()?;
            return Ok(cfg);
        }
        let cfg: TrainConfig = toml::from_str(text).map_err(|e| {
            let msg = e
                .message()
                .replace("expected u64", "expected an integer in [0, 2^63 - 1]")
                .replace("expected usize", "expected an integer in [0, 2^63 - 1]")
                .replace(
                    "number too large to fit in target type",
                    "number too large (an integer is at most 2^63 - 1)",
                );
            let msg = msg.trim();
            match e.span().and_then(|s| key_at(text, s.start)) {
                Some((key, line)) => LearnError::Config(format!("{key} (line {line}): {msg}")),
                None => LearnError::Config(e.to_string()),
            }
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn from_file(path: &std::path::Path) -> Result<Self, LearnError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| LearnError::Config(format!("reading {}: {e}", path.display())))?;
        Self::from_toml_str(&text).map_err(|e| match e {
            LearnError::Config(m) => LearnError::Config(format!("{}: {m}", path.display())),
            e => e,
        })
    }

    /// The fully resolved configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("configuration serialises")
    }

    /// Sets what the configuration leaves to the task: `warmup.mirror_data` and
    /// `lcs.mirror_tied` when absent (see [`MIRROR_BY_DEFAULT`]). A run's configuration is resolved when it is made, so a
    /// checkpoint holds the choice.
    pub fn resolve_for(&mut self, task: &trifinger::Task) {
        let by_default = MIRROR_BY_DEFAULT.contains(&self.method)
            && trifinger::symmetry::mirror_asymmetry(task).is_none();
        self.warmup.mirror_data.get_or_insert(by_default);
        self.lcs.mirror_tied.get_or_insert(by_default);
    }

    /// Whether a run made with configuration `made` (from its checkpoint) is the run this
    /// configuration, resolved for the same task, asks for. A run made before
    /// `warmup.mirror_data` or `lcs.mirror_tied` existed did not mirror.
    pub fn same_run(&self, made: &TrainConfig) -> bool {
        let mut made = made.clone();
        made.warmup.mirror_data.get_or_insert(false);
        made.lcs.mirror_tied.get_or_insert(false);
        *self == made
    }

    /// Checks what depends on the task: `warmup.mirror_data`, `ppo.mirror_samples` and
    /// `lcs.mirror_tied` need a mirror-symmetric object.
    pub fn check_task(&self, task: &trifinger::Task) -> Result<(), LearnError> {
        for (key, on) in [
            ("warmup.mirror_data", self.warmup.mirror_data == Some(true)),
            ("ppo.mirror_samples", self.ppo.mirror_samples),
            ("lcs.mirror_tied", self.lcs.mirror_tied == Some(true)),
        ] {
            if let (true, Some(why)) = (on, trifinger::symmetry::mirror_asymmetry(task)) {
                return Err(LearnError::Config(format!(
                    "{key} = true needs a mirror-symmetric object: {why}"
                )));
            }
        }
        Ok(())
    }

    /// Checks values that parse but make no sense, naming the key and the allowed range
    /// (the table of docs/validation.md).
    pub fn validate(&self) -> Result<(), LearnError> {
        // Every declared range (each section's `check_ranges`), then what depends on another
        // value.
        self.check_ranges()?;
        let bad = |key: &str, why: &str| Err(LearnError::Config(format!("{key}: {why}")));
        let w = &self.warmup;
        // Every method but the PPO-only baseline fits its first model to random rollouts.
        let min_random = usize::from(self.method != Method::Ppo);
        check_int(
            "warmup.random_rollouts",
            w.random_rollouts,
            min_random,
            MAX_COUNT,
        )?;
        check_int(
            "warmup.rollouts_per_iter",
            w.rollouts_per_iter,
            usize::from(w.iterations > 0),
            MAX_COUNT,
        )?;
        let m = &self.mpc;
        if m.native.acceptable_tol < m.native.tol {
            return bad(
                "mpc.native.acceptable_tol",
                &format!(
                    "{} is below mpc.native.tol = {}",
                    m.native.acceptable_tol, m.native.tol
                ),
            );
        }
        self.ppo.validate()?;
        if m.shrink_horizon && self.ppo.resolve == crate::ppo::Resolve::Cold {
            // Cold re-solves take no horizon from the rollout's solution.
            return bad(
                "mpc.shrink_horizon",
                "needs ppo.resolve = \"rollout\" (each sample re-solved with the horizon it was planned with)",
            );
        }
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
