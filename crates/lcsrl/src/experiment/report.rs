//! The report of an experiment folder, whichever executor made its cells: learning curves
//! per task (mean and 95% t-interval over seeds), Table I, the cube's Fig. 3 and the transfer
//! of Fig. 4 beside the paper's figures (DIR/table1.md, DIR/summary.json, DIR/*.png).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use super::cell::{cell_state, CellState};
use super::grid::{CUBE, OBJECTS, TRANSFER_SUFFIX};
use learn::stats::{align, mean_ci};

use crate::cmd::compare::read_evaluations;
use crate::plot::{success_curves, Curve};

/// One finished run's evaluations: (iteration, minutes of data, success rate).
struct CellCurve {
    task: String,
    label: String,
    points: Vec<(i64, f64, f64)>,
}

/// Per (task, method): the curve over seeds and peak/final statistics (fractions).
#[derive(serde::Serialize)]
struct Group {
    task: String,
    method: String,
    seeds: usize,
    peak_mean: f64,
    peak_ci95: f64,
    final_mean: f64,
    final_ci95: f64,
    final_minutes: f64,
    /// Success averaged over the curve's evaluations (data efficiency, for transfer).
    curve_mean: f64,
    curve_mean_ci95: f64,
    #[serde(skip)]
    curve: Vec<(f64, f64, f64, f64)>,
}

fn sorted_subdirs(d: &Path) -> Vec<PathBuf> {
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
fn scan(dir: &Path) -> Result<(Vec<CellCurve>, Vec<String>)> {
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
                    points,
                });
            }
        }
    }
    Ok((cells, unfinished))
}

/// Mean and 95% t-interval over seeds, the curve on the iterations every seed evaluated (at
/// the largest minutes of data the seeds have there).
fn aggregate(task: &str, method: &str, runs: &[&CellCurve]) -> Group {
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

/// The paper's order: the cube, then the objects of Table I, then other tasks by name.
fn task_rank(t: &str) -> (usize, String) {
    let r = if t == CUBE {
        0
    } else {
        OBJECTS.iter().position(|o| *o == t).map_or(99, |i| i + 1)
    };
    (r, t.to_string())
}

/// vio, lcs-rl, ppo, pddm, others; each base before its transfer.
fn method_rank(m: &str) -> (usize, String, bool) {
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

fn to_curve(g: &Group) -> Curve {
    Curve {
        label: format!("{} ({} seeds)", g.method, g.seeds),
        points: g.curve.iter().map(|c| (c.0, c.1)).collect(),
        band: Some(g.curve.iter().map(|c| (c.0, c.2, c.3)).collect()),
    }
}

/// Table I of the paper (docs/reference.md §7): peak vio, peak LCS-RL, final vio, final LCS-RL (mean ±
/// 95%, percent, 10 seeds, 1000 goals).
const PAPER_TABLE1: [(&str, [(f64, f64); 4]); 6] = [
    (
        "sugar-box",
        [(87.5, 9.2), (95.9, 2.4), (44.3, 26.2), (95.9, 2.4)],
    ),
    (
        "fish-can",
        [(59.1, 7.3), (69.9, 8.1), (38.8, 13.1), (69.9, 8.1)],
    ),
    ("mug", [(32.5, 8.4), (44.6, 3.9), (10.0, 6.3), (44.6, 3.9)]),
    (
        "wrench",
        [(45.5, 8.7), (60.0, 6.5), (11.5, 8.6), (59.5, 6.6)],
    ),
    (
        "clamp",
        [(24.7, 5.3), (39.3, 9.7), (6.1, 5.6), (38.7, 10.2)],
    ),
    (
        "banana",
        [(28.4, 5.8), (35.5, 5.3), (7.5, 6.6), (35.5, 5.3)],
    ),
];

/// The paper's cube (Fig. 3, docs/reference.md §7), as text.
const PAPER_CUBE: [(&str, &str); 4] = [
    ("vio", "peak 55 after 7 min, final ≈ 30"),
    ("lcs-rl", "65 at 25 min, final 71.4"),
    ("ppo", "final ≈ 10"),
    ("pddm", "final ≈ 20"),
];

fn method_name(m: &str) -> String {
    let (base, from) = match m.strip_suffix(TRANSFER_SUFFIX) {
        Some(b) => (b, " from the cube"),
        None => (m, ""),
    };
    let b = match base {
        "vio" => "L_vio only",
        "lcs-rl" => "LCS-RL",
        "ppo" => "PPO only",
        "pddm" => "PDDM",
        other => other,
    };
    format!("{b}{from}")
}

/// "mean ± half-width (seeds)" in percent; a single seed has no interval.
fn pct(m: f64, h: f64, seeds: usize) -> String {
    if seeds < 2 {
        format!("{:.1} (1)", 100.0 * m)
    } else {
        format!("{:.1} ± {:.1} ({seeds})", 100.0 * m, 100.0 * h)
    }
}

pub struct Report {
    /// Table I, the cube, transfer (what table1.md holds, without the pictures).
    pub tables: String,
    pub markdown: String,
    pub pictures: Vec<PathBuf>,
}

/// Curves, table1.md and summary.json of DIR from its finished cells.
pub fn report(dir: &Path) -> Result<Report> {
    let (cells, unfinished) = scan(dir)?;
    if cells.is_empty() {
        bail!("{}: no finished cells to report on", dir.display());
    }
    let mut by: BTreeMap<(String, String), Vec<&CellCurve>> = BTreeMap::new();
    for c in &cells {
        by.entry((c.task.clone(), c.label.clone()))
            .or_default()
            .push(c);
    }
    let mut groups: Vec<Group> = by
        .iter()
        .map(|((t, m), runs)| aggregate(t, m, runs))
        .collect();
    groups.sort_by_key(|g| (task_rank(&g.task), method_rank(&g.method)));
    let mut tasks: Vec<String> = Vec::new();
    for g in &groups {
        if !tasks.contains(&g.task) {
            tasks.push(g.task.clone());
        }
    }
    let pictures = draw_curves(dir, &tasks, &groups)?;

    let mut md = String::new();
    let goals = eval_goals(dir);
    md.push_str(&format!(
        "Success rate (%): mean ± half-width of the 95% t-interval over seeds (number of seeds in brackets), \
         each model evaluated on {goals} fixed goals during training; peak = each seed's best evaluation, \
         final = its last. The paper: 10 seeds, 1000 goals.\n\n"
    ));
    md.push_str(&table_objects(&tasks, &groups));
    if tasks.iter().any(|t| t == CUBE) {
        md.push_str(&table_cube(&groups));
    }
    md.push_str(&table_transfer(&groups));
    if !unfinished.is_empty() {
        md.push_str(&format!(
            "Not included (unfinished): {}\n\n",
            unfinished.join(", ")
        ));
    }
    let tables = md.clone();
    let mut full = String::from("# The paper's experiments: our numbers beside the paper's\n\n");
    full.push_str(&md);
    full.push_str("## Curves\n\n");
    for p in &pictures {
        let f = p.file_name().unwrap().to_string_lossy();
        full.push_str(&format!("![{f}]({f})\n\n"));
    }
    lcs::io::write_atomic(&dir.join("table1.md"), full.as_bytes())?;
    let json = &groups;
    lcs::io::write_atomic(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    Ok(Report {
        tables,
        markdown: full,
        pictures,
    })
}

/// The group of (task, method), if any seed of it finished.
fn find<'a>(groups: &'a [Group], task: &str, method: &str) -> Option<&'a Group> {
    groups.iter().find(|g| g.task == task && g.method == method)
}

/// A table entry: the group's peak or final success, mean ± t-interval (seeds).
fn ours(g: Option<&Group>, peak: bool) -> String {
    match g {
        Some(g) if peak => pct(g.peak_mean, g.peak_ci95, g.seeds),
        Some(g) => pct(g.final_mean, g.final_ci95, g.seeds),
        None => "–".into(),
    }
}

/// Pictures: per task the from-scratch methods; per transferred method scratch vs cube.
fn draw_curves(dir: &Path, tasks: &[String], groups: &[Group]) -> Result<Vec<PathBuf>> {
    let mut pictures = Vec::new();
    for t in tasks {
        let scratch: Vec<Curve> = groups
            .iter()
            .filter(|g| &g.task == t && !g.method.ends_with(TRANSFER_SUFFIX))
            .map(to_curve)
            .collect();
        if !scratch.is_empty() {
            let p = dir.join(format!("curves-{t}.png"));
            success_curves(
                &p,
                &format!("{t}: success, mean and 95% t-interval over seeds"),
                &scratch,
            )?;
            pictures.push(p);
        }
        let mut transfer = Vec::new();
        for g in groups.iter().filter(|g| &g.task == t) {
            if let Some(base) = g.method.strip_suffix(TRANSFER_SUFFIX) {
                if let Some(s) = find(groups, t, base) {
                    transfer.push(to_curve(s));
                }
                transfer.push(to_curve(g));
            }
        }
        if !transfer.is_empty() {
            let p = dir.join(format!("transfer-{t}.png"));
            success_curves(
                &p,
                &format!("{t}: from scratch and from the cube's LCS (95% t-interval)"),
                &transfer,
            )?;
            pictures.push(p);
        }
    }
    Ok(pictures)
}

/// Table I: the objects, violation loss only against LCS-RL, beside the paper's.
fn table_objects(tasks: &[String], groups: &[Group]) -> String {
    let objects: Vec<&String> = tasks.iter().filter(|t| *t != CUBE).collect();
    let mut md = String::new();
    if objects.is_empty() {
        return md;
    }
    md.push_str("## Table I: the objects, violation loss only against LCS-RL\n\n");
    md.push_str(
        "| object | | peak, L_vio only | peak, LCS-RL | final, L_vio only | final, LCS-RL |\n",
    );
    md.push_str("|---|---|---|---|---|---|\n");
    for t in &objects {
        let paper = PAPER_TABLE1.iter().find(|(n, _)| n == t).map(|(_, v)| v);
        let p = |k: usize| {
            paper
                .map(|v| format!("{:.1} ± {:.1}", v[k].0, v[k].1))
                .unwrap_or("–".into())
        };
        md.push_str(&format!(
            "| {} | paper | {} | {} | {} | {} |\n",
            t.replace('-', " "),
            p(0),
            p(1),
            p(2),
            p(3)
        ));
        let (v, l) = (find(groups, t, "vio"), find(groups, t, "lcs-rl"));
        md.push_str(&format!(
            "| | ours | {} | {} | {} | {} |\n",
            ours(v, true),
            ours(l, true),
            ours(v, false),
            ours(l, false)
        ));
    }
    md.push('\n');
    md
}

/// Fig. 3: the cube's methods beside the paper's figures.
fn table_cube(groups: &[Group]) -> String {
    let mut md = String::from("## Fig. 3: the cube\n\n");
    md.push_str(
        "| method | paper | ours: peak | ours: final | minutes of data |\n|---|---|---|---|---|\n",
    );
    for g in groups.iter().filter(|g| g.task == CUBE) {
        let paper = PAPER_CUBE
            .iter()
            .find(|(n, _)| *n == g.method)
            .map(|(_, s)| *s)
            .unwrap_or("–");
        md.push_str(&format!(
            "| {} | {paper} | {} | {} | {:.1} |\n",
            method_name(&g.method),
            ours(Some(g), true),
            ours(Some(g), false),
            g.final_minutes
        ));
    }
    md.push('\n');
    md
}

/// Fig. 4: transfer from the cube's learned LCS, scratch against from-cube per object.
fn table_transfer(groups: &[Group]) -> String {
    let transfers: Vec<&Group> = groups
        .iter()
        .filter(|g| g.method.ends_with(TRANSFER_SUFFIX))
        .collect();
    let mut md = String::new();
    if transfers.is_empty() {
        return md;
    }
    md.push_str("## Fig. 4: transfer from the cube's learned LCS (same seed)\n\n");
    md.push_str("The paper: starting from the cube's model speeds up every object and ends higher on all but the sugar box. \
                 \"Mean over the run\" averages each seed's evaluations (higher = learns faster).\n\n");
    md.push_str("| object | method | peak: scratch | peak: from cube | final: scratch | final: from cube | mean over the run: scratch | from cube |\n");
    md.push_str("|---|---|---|---|---|---|---|---|\n");
    for g in transfers {
        let base = g.method.trim_end_matches(TRANSFER_SUFFIX);
        let s = find(groups, &g.task, base);
        let mean = |g: Option<&Group>| {
            g.map(|g| pct(g.curve_mean, g.curve_mean_ci95, g.seeds))
                .unwrap_or("–".into())
        };
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
            g.task.replace('-', " "),
            method_name(base),
            ours(s, true),
            ours(Some(g), true),
            ours(s, false),
            ours(Some(g), false),
            mean(s),
            mean(Some(g))
        ));
    }
    md.push('\n');
    md
}

/// The evaluation's goal count of the cells (from their config.toml), e.g. "100" or "6–100".
fn eval_goals(dir: &Path) -> String {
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
