//! The finished cells of an experiment folder: their evaluations, their final models'
//! evaluation on 1000 goals, the goal count of their training evaluations.

use crate::errln;
use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::cmd::compare::read_evaluations;
use crate::experiment::cell::{cell_state, CellState};

/// One finished run's evaluations: (iteration, minutes of data, success rate), and its
/// final model's success on 1000 goals ([`crate::experiment::final_eval`]).
pub(super) struct CellCurve {
    pub(super) task: String,
    pub(super) label: String,
    pub(super) seed: String,
    pub(super) points: Vec<(i64, f64, f64)>,
    pub(super) final_eval: Option<crate::experiment::final_eval::Cached>,
    pub(super) cost: super::costs::CellCost,
}

pub(super) fn sorted_subdirs(d: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(d)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    v
}

/// Finished cells of `DIR/<task>/<method>/seed<k>/` (and how many unfinished were left out).
pub(super) fn scan(dir: &Path) -> Result<(Vec<CellCurve>, Vec<String>)> {
    let mut cells = Vec::new();
    let mut unfinished = Vec::new();
    for t in sorted_subdirs(dir) {
        for m in sorted_subdirs(&t) {
            for s in sorted_subdirs(&m) {
                let is_seed = s
                    .file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("seed"));
                if !is_seed || !s.join("config.toml").is_file() {
                    continue;
                }
                let rel = s.strip_prefix(dir).unwrap_or(&s).display().to_string();
                if !matches!(cell_state(&s, None), Ok(CellState::Finished)) {
                    unfinished.push(rel);
                    continue;
                }
                let points = read_evaluations(&s)?;
                if points.is_empty() {
                    unfinished.push(rel);
                    continue;
                }
                let name = |p: &Path| p.file_name().unwrap().to_string_lossy().to_string();
                cells.push(CellCurve {
                    task: name(&t),
                    label: name(&m),
                    seed: name(&s).trim_start_matches("seed").to_string(),
                    points,
                    final_eval: crate::experiment::final_eval::cached(&s, None),
                    cost: super::costs::cell_cost(&s),
                });
            }
        }
    }
    Ok((cells, unfinished))
}

/// The finished cells of DIR whose final model is not yet evaluated on 1000 goals.
pub(super) fn unevaluated(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for t in sorted_subdirs(dir) {
        for m in sorted_subdirs(&t) {
            for s in sorted_subdirs(&m) {
                if s.join("config.toml").is_file()
                    && matches!(cell_state(&s, None), Ok(CellState::Finished))
                    && crate::experiment::final_eval::cached(&s, None).is_none()
                {
                    out.push(s);
                }
            }
        }
    }
    out
}

/// Evaluates DIR's finished cells that lack their final evaluation (1000 goals), one per
/// core, printing each result; the cells that could not be evaluated are named and left out
/// of the 1000-goal table.
pub fn evaluate_finished(dir: &Path) -> Result<()> {
    let todo = unevaluated(dir);
    if todo.is_empty() {
        return Ok(());
    }
    let exe = std::env::current_exe()?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    errln!(
        "evaluating {} finished cell(s) on their final models, {} at once",
        todo.len(),
        cores.min(todo.len())
    );
    // The grid's own count where DIR is a grid's folder (`experiment paper --final-goals`).
    let goals = crate::experiment::grid::load_grid(dir)
        .ok()
        .and_then(|c| c.first().map(|c| c.final_goals))
        .unwrap_or(crate::experiment::final_eval::GOALS);
    crate::experiment::final_eval::evaluate_all(&todo, goals, cores, 1, &exe, |d, r| {
        let rel = d.strip_prefix(dir).unwrap_or(d).display().to_string();
        match r {
            Ok(s) => errln!("evaluated {rel}: {:.1}%", 100.0 * s),
            Err(e) => errln!("not evaluated {rel}: {e:#}"),
        }
    });
    Ok(())
}

/// The evaluation's goal count of the cells (from their config.toml), e.g. "100" or "6–100".
pub(super) fn eval_goals(dir: &Path) -> String {
    let mut ns: Vec<i64> = Vec::new();
    for t in sorted_subdirs(dir) {
        for m in sorted_subdirs(&t) {
            for s in sorted_subdirs(&m) {
                let n = std::fs::read_to_string(s.join("config.toml"))
                    .ok()
                    .and_then(|x| x.parse::<toml::Table>().ok())
                    .and_then(|v| v.get("eval")?.get("n_goals")?.as_integer());
                if let Some(n) = n {
                    ns.push(n);
                }
            }
        }
    }
    ns.sort();
    ns.dedup();
    match (ns.first(), ns.last()) {
        (Some(a), Some(b)) if a == b => a.to_string(),
        (Some(a), Some(b)) => format!("{a}–{b}"),
        _ => "?".into(),
    }
}
