//! Bounds files (`--bounds`, a run's policy.json): the MPC's input bounds and a policy's
//! learned cost weights.

use std::path::Path;

use anyhow::{bail, Context, Result};

use learn::config::TrainConfig;
use learn::policy::Bounds;

/// The cost weights a policy file holds beside its bounds (a run's policy.json with
/// `ppo.learn_cost`), if any: finite and non-negative.
pub fn read_plan_cost(p: &Path) -> Result<Option<trifinger::CostWeights>> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("malformed {}", p.display()))?;
    let Some(w) = v.get("plan_cost") else {
        return Ok(None);
    };
    let w: trifinger::CostWeights = serde_json::from_value(w.clone())
        .with_context(|| format!("{}: malformed plan_cost", p.display()))?;
    let cfg = learn::config::PlanCost::from_weights(&w);
    let mut check = TrainConfig::default();
    check.mpc.plan_cost = cfg;
    check
        .validate()
        .with_context(|| format!("{}: plan_cost", p.display()))?;
    Ok(Some(w))
}

/// A bounds file: lo and hi of the task's action size, finite, lo < hi.
pub(super) fn read_bounds(p: &Path) -> Result<Bounds> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    parse_bounds(&text, &format!("bounds file {}", p.display()))
}

/// The bounds JSON `{"lo": [...], "hi": [...]}` of a text (what `--bounds FILE` holds);
/// `what` names its source in errors.
pub fn parse_bounds(text: &str, what: &str) -> Result<Bounds> {
    let b: Bounds = serde_json::from_str(text).with_context(|| format!("malformed {what}"))?;
    if b.lo.len() != trifinger::NU || b.hi.len() != trifinger::NU {
        bail!("{what}: lo and hi need {} entries each", trifinger::NU);
    }
    if b.lo.iter().chain(&b.hi).any(|v| !v.is_finite())
        || b.lo.iter().zip(&b.hi).any(|(l, h)| l >= h)
    {
        bail!("{what}: lo and hi must be finite numbers with lo < hi (a box of no width leaves the planner nothing to choose)");
    }
    Ok(b)
}
