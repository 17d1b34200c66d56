//! Statistics over seeds per (task, method): the curves' peak and final success, the final
//! models' success on 1000 goals, and the paper's order of tasks and methods.

use learn::stats::{align, mean_ci};

use super::scan::CellCurve;
use crate::experiment::grid::{CUBE, OBJECTS, TRANSFER_SUFFIX};

/// Per (task, method): the curve over seeds and peak/final statistics (fractions).
#[derive(serde::Serialize)]
pub(super) struct Group {
    pub(super) task: String,
    pub(super) method: String,
    pub(super) seeds: usize,
    pub(super) peak_mean: f64,
    pub(super) peak_ci95: f64,
    pub(super) final_mean: f64,
    pub(super) final_ci95: f64,
    pub(super) final_minutes: f64,
    /// Success averaged over the curve's evaluations (data efficiency, for transfer).
    pub(super) curve_mean: f64,
    pub(super) curve_mean_ci95: f64,
    #[serde(skip)]
    pub(super) curve: Vec<(f64, f64, f64, f64)>,
}

/// Mean and 95% t-interval over seeds, the curve on the iterations every seed evaluated (at
/// the largest minutes of data the seeds have there).
pub(super) fn aggregate(task: &str, method: &str, runs: &[&CellCurve]) -> Group {
    let curves: Vec<&[(i64, f64, f64)]> = runs.iter().map(|r| &r.points[..]).collect();
    let curve: Vec<(f64, f64, f64, f64)> = align(&curves)
        .into_iter()
        .map(|a| {
            let (m, h) = mean_ci(&a.values);
            (a.minutes.1, m, (m - h).max(0.0), (m + h).min(1.0))
        })
        .collect();
    // Peak: each seed's best evaluation; final: each seed's last.
    let peaks: Vec<f64> = runs
        .iter()
        .map(|r| r.points.iter().map(|p| p.2).fold(0.0, f64::max))
        .collect();
    let finals: Vec<f64> = runs.iter().map(|r| r.points.last().unwrap().2).collect();
    let means: Vec<f64> = runs
        .iter()
        .map(|r| r.points.iter().map(|p| p.2).sum::<f64>() / r.points.len() as f64)
        .collect();
    let (pm, ph) = mean_ci(&peaks);
    let (fm, fh) = mean_ci(&finals);
    let (cm, ch) = mean_ci(&means);
    Group {
        task: task.to_string(),
        method: method.to_string(),
        seeds: runs.len(),
        peak_mean: pm,
        peak_ci95: ph,
        final_mean: fm,
        final_ci95: fh,
        final_minutes: curve.last().map(|c| c.0).unwrap_or(f64::NAN),
        curve_mean: cm,
        curve_mean_ci95: ch,
        curve,
    }
}

/// Per (task, method): each seed's final model on 1000 goals (Table I's measure).
#[derive(serde::Serialize)]
pub(super) struct Final {
    pub(super) task: String,
    pub(super) method: String,
    /// Goals per evaluation (the least and the largest over the seeds; both 1000 in a grid
    /// at the paper's setting).
    pub(super) goals: (usize, usize),
    /// (seed, success) in the seeds' order, fractions.
    pub(super) seeds: Vec<(String, f64)>,
    pub(super) mean: f64,
    pub(super) ci95: f64,
    /// The lowest seed's success and that seed.
    pub(super) worst: f64,
    pub(super) worst_seed: String,
    /// Finished seeds without a 1000-goal evaluation (left out of the statistics).
    pub(super) unevaluated: Vec<String>,
}

pub(super) fn final_group(task: &str, method: &str, runs: &[&CellCurve]) -> Option<Final> {
    let evaluated: Vec<(&CellCurve, crate::experiment::final_eval::Cached)> = runs
        .iter()
        .filter_map(|r| Some((*r, r.final_eval?)))
        .collect();
    let goals = (
        evaluated.iter().map(|e| e.1.goals).min()?,
        evaluated.iter().map(|e| e.1.goals).max()?,
    );
    let mut seeds: Vec<(String, f64)> = evaluated
        .iter()
        .map(|(r, c)| (r.seed.clone(), c.success))
        .collect();
    if seeds.is_empty() {
        return None;
    }
    seeds.sort_by_key(|(s, _)| s.parse::<u64>().unwrap_or(u64::MAX));
    let xs: Vec<f64> = seeds.iter().map(|s| s.1).collect();
    let (mean, ci95) = mean_ci(&xs);
    let (worst_seed, worst) = seeds
        .iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .cloned()
        .expect("not empty");
    Some(Final {
        task: task.into(),
        method: method.into(),
        goals,
        unevaluated: runs
            .iter()
            .filter(|r| r.final_eval.is_none())
            .map(|r| r.seed.clone())
            .collect(),
        seeds,
        mean,
        ci95,
        worst,
        worst_seed,
    })
}

/// The paper's order: the cube, then the objects of Table I, then other tasks by name.
pub(super) fn task_rank(t: &str) -> (usize, String) {
    let r = if t == CUBE {
        0
    } else {
        OBJECTS.iter().position(|o| *o == t).map_or(99, |i| i + 1)
    };
    (r, t.to_string())
}

/// vio, lcs-rl, ppo, pddm, others; each base before its transfer.
pub(super) fn method_rank(m: &str) -> (usize, String, bool) {
    let (base, from) = match m.strip_suffix(TRANSFER_SUFFIX) {
        Some(b) => (b, true),
        None => (m, false),
    };
    let r = ["vio", "lcs-rl", "ppo", "pddm"]
        .iter()
        .position(|x| *x == base)
        .unwrap_or(99);
    (r, base.to_string(), from)
}

/// The group of (task, method), if any seed of it finished.
pub(super) fn find<'a>(groups: &'a [Group], task: &str, method: &str) -> Option<&'a Group> {
    groups.iter().find(|g| g.task == task && g.method == method)
}
