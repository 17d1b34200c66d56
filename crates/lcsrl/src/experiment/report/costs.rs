//! One table per task of what each method costs (issue 42): the learned model's parameters,
//! the CPU of a whole run, the planner's CPU per closed-loop step and the final models'
//! success on 1000 goals, from the cells' own files.

use std::path::Path;

use super::aggregate::{Final, Group};
use super::scan::CellCurve;
use super::tables::{method_name, pct};

/// What one finished cell cost.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub(super) struct CellCost {
    /// Entries of the final model: Θ of an LCS, or the weights and biases of an ensemble.
    pub(super) params: Option<usize>,
    /// The process's CPU over the whole run, every thread, resumes summed (`cpu_s` of
    /// metrics.jsonl's last line; absent in runs of binaries before it was recorded).
    pub(super) cpu_s: Option<f64>,
    /// The planner's CPU per closed-loop step: the final evaluation's (1000 goals) where it
    /// recorded it, else the last iteration's rollouts'.
    pub(super) plan_ms: Option<f64>,
}

/// Reads a finished cell's costs; a missing or unreadable file leaves its entry empty.
pub(super) fn cell_cost(dir: &Path) -> CellCost {
    let params = if dir.join("model.json").is_file() {
        lcs::model::LcsParams::load(&dir.join("model.json"))
            .ok()
            .map(|m| m.n_params())
    } else {
        learn::pddm::Ensemble::load_safetensors(&dir.join("ensemble.safetensors"))
            .ok()
            .map(|e| {
                e.members
                    .iter()
                    .map(|m| {
                        let w: usize = m.weights.iter().map(Vec::len).sum();
                        w + m.biases.iter().map(Vec::len).sum::<usize>()
                    })
                    .sum()
            })
    };
    let last = std::fs::read_to_string(dir.join("metrics.jsonl"))
        .ok()
        .and_then(|t| {
            let line = t.lines().rev().find(|l| !l.trim().is_empty())?.to_string();
            serde_json::from_str::<serde_json::Value>(&line).ok()
        });
    let field =
        |v: &Option<serde_json::Value>, k: &str| v.as_ref()?[k].as_f64().filter(|x| x.is_finite());
    let final_eval = std::fs::read_to_string(dir.join(crate::experiment::final_eval::FILE))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    CellCost {
        params,
        cpu_s: field(&last, "cpu_s"),
        plan_ms: field(&final_eval, "plan_cpu_ms").or_else(|| field(&last, "plan_cpu_ms")),
    }
}

/// "median (k of n seeds)" of the present values, "—" when none has it.
fn summary(values: Vec<Option<f64>>, fmt: impl Fn(f64) -> String) -> String {
    let n = values.len();
    let mut present: Vec<f64> = values.into_iter().flatten().collect();
    let k = present.len();
    match learn::stats::median(&mut present) {
        _ if k == 0 => "—".into(),
        m if k == n => fmt(m),
        m => format!("{} ({k} of {n} seeds)", fmt(m)),
    }
}

/// "## What each method costs": per task, a row per method with the medians over its seeds.
pub(super) fn table_costs(
    tasks: &[String],
    groups: &[Group],
    finals: &[Final],
    cells: &[CellCurve],
) -> String {
    if cells.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "## What each method costs\n\n\
         Per task and method, medians over the finished seeds: the final model's learned \
         parameters, the CPU of the whole run (every thread, its evaluations included; \
         `cpu_s` of metrics.jsonl), the planner's CPU per closed-loop step (the final \
         evaluation's, else the last iteration's rollouts'; `plan_cpu_ms`) and the final \
         models' success (Table I's measure; mean ± 95% t). \"—\": the cells' binary did not \
         record it.\n\n",
    );
    for t in tasks {
        let rows: Vec<&Group> = groups.iter().filter(|g| &g.task == t).collect();
        if rows.is_empty() {
            continue;
        }
        md.push_str(&format!("### {}\n\n", t.replace('-', " ")));
        md.push_str("| method | seeds | learned parameters | CPU of a run | planning per step | final success |\n");
        md.push_str("|---|---|---|---|---|---|\n");
        for g in rows {
            let of: Vec<&CellCost> = cells
                .iter()
                .filter(|c| &c.task == t && c.label == g.method)
                .map(|c| &c.cost)
                .collect();
            let success = finals
                .iter()
                .find(|f| &f.task == t && f.method == g.method)
                .map_or("—".into(), |f| pct(f.mean, f.ci95, f.seeds.len()));
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                method_name(&g.method),
                of.len(),
                summary(
                    of.iter().map(|c| c.params.map(|p| p as f64)).collect(),
                    |p| { format!("{p:.0}") }
                ),
                summary(of.iter().map(|c| c.cpu_s).collect(), |s| format!(
                    "{s:.0} s"
                )),
                summary(of.iter().map(|c| c.plan_ms).collect(), |m| format!(
                    "{m:.2} ms"
                )),
                success
            ));
        }
        md.push('\n');
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_is_the_median_and_names_missing_seeds() {
        let f = |x: f64| format!("{x:.0}");
        assert_eq!(summary(vec![Some(3.0), Some(1.0), Some(2.0)], f), "2");
        assert_eq!(
            summary(vec![Some(1.0), None, Some(3.0), Some(2.0)], f),
            "2 (3 of 4 seeds)"
        );
        assert_eq!(summary(vec![None, None], f), "—");
    }
}
