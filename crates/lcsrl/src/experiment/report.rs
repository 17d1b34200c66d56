//! The report of an experiment folder, whichever executor made its cells: learning curves
//! per task (mean and 95% t-interval over seeds), Table I, the cube's Fig. 3 and the transfer
//! of Fig. 4 beside the paper's figures (DIR/table1.md, DIR/summary.json, DIR/*.png).

use crate::errln;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use super::cell::{cell_state, CellState};
use super::grid::{CUBE, OBJECTS, TRANSFER_SUFFIX};
use learn::stats::{align, mean_ci};

use crate::cmd::compare::read_evaluations;
use crate::plot::{success_curves, Curve};

/// One finished run's evaluations: (iteration, minutes of data, success rate), and its
/// final model's success on 1000 goals ([`super::final_eval`]).
struct CellCurve {
    task: String,
    label: String,
    seed: String,
    points: Vec<(i64, f64, f64)>,
    final_eval: Option<super::final_eval::Cached>,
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
                    seed: name(&s).trim_start_matches("seed").to_string(),
                    points,
                    final_eval: super::final_eval::cached(&s, None),
                });
            }
        }
    }
    Ok((cells, unfinished))
}

/// The finished cells of DIR whose final model is not yet evaluated on 1000 goals.
fn unevaluated(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for t in sorted_subdirs(dir) {
        for m in sorted_subdirs(&t) {
            for s in sorted_subdirs(&m) {
                if s.join("config.toml").is_file()
                    && matches!(cell_state(&s, None), Ok(CellState::Finished))
                    && super::final_eval::cached(&s, None).is_none()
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
    let goals = super::grid::load_grid(dir)
        .ok()
        .and_then(|c| c.first().map(|c| c.final_goals))
        .unwrap_or(super::final_eval::GOALS);
    super::final_eval::evaluate_all(&todo, goals, cores, 1, &exe, |d, r| {
        let rel = d.strip_prefix(dir).unwrap_or(d).display().to_string();
        match r {
            Ok(s) => errln!("evaluated {rel}: {:.1}%", 100.0 * s),
            Err(e) => errln!("not evaluated {rel}: {e:#}"),
        }
    });
    Ok(())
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

/// Per (task, method): each seed's final model on 1000 goals (Table I's measure).
#[derive(serde::Serialize)]
struct Final {
    task: String,
    method: String,
    /// Goals per evaluation (the least and the largest over the seeds; both 1000 in a grid
    /// at the paper's setting).
    goals: (usize, usize),
    /// (seed, success) in the seeds' order, fractions.
    seeds: Vec<(String, f64)>,
    mean: f64,
    ci95: f64,
    /// The lowest seed's success and that seed.
    worst: f64,
    worst_seed: String,
    /// Finished seeds without a 1000-goal evaluation (left out of the statistics).
    unevaluated: Vec<String>,
}

fn final_group(task: &str, method: &str, runs: &[&CellCurve]) -> Option<Final> {
    let evaluated: Vec<(&CellCurve, super::final_eval::Cached)> = runs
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

/// The paper's final figure of (task, method) as text, where it gives one.
fn paper_final(task: &str, method: &str) -> String {
    if task == CUBE {
        return match method {
            "lcs-rl" => "71.4".into(),
            "vio" => "≈ 30".into(),
            "ppo" => "≈ 10".into(),
            "pddm" => "≈ 20".into(),
            _ => "–".into(),
        };
    }
    let k = match method {
        "lcs-rl" => 3,
        "vio" => 2,
        _ => return "–".into(),
    };
    PAPER_TABLE1
        .iter()
        .find(|(n, _)| *n == task)
        .map(|(_, v)| format!("{:.1} ± {:.1}", v[k].0, v[k].1))
        .unwrap_or("–".into())
}

/// Table I as the paper measures it: each seed's final model on 1000 goals.
fn table_final(finals: &[Final]) -> String {
    if finals.is_empty() {
        return String::new();
    }
    let (lo, hi) = (
        finals.iter().map(|f| f.goals.0).min().unwrap_or(0),
        finals.iter().map(|f| f.goals.1).max().unwrap_or(0),
    );
    let goals = if lo == hi {
        lo.to_string()
    } else {
        format!("{lo}–{hi}")
    };
    let mut md = format!(
        "## Table I: final models on {goals} goals\n\n\
         Each seed's final model on {goals} goals of goal set {seed} (`lcsrl eval --model \
         CELL/model.json --goals {goals} --seed {seed}`, cached as CELL/{file}); mean ± half-width \
         of the 95% t-interval over seeds, the worst seed, and the paper's final figure (10 \
         seeds, 1000 goals).\n\n",
        seed = super::final_eval::GOALS_SEED,
        file = super::final_eval::FILE
    );
    md.push_str("| task | method | seeds | final success per seed (%) | mean ± 95% t | worst seed | paper (final) |\n");
    md.push_str("|---|---|---|---|---|---|---|\n");
    for f in finals {
        let per: Vec<String> = f
            .seeds
            .iter()
            .map(|s| format!("{:.1}", 100.0 * s.1))
            .collect();
        let ids: Vec<u64> = f.seeds.iter().filter_map(|s| s.0.parse().ok()).collect();
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} (seed {}) | {} |\n",
            f.task.replace('-', " "),
            method_name(&f.method),
            crate::cmd::experiment::seed_list(&ids),
            per.join(" "),
            pct(f.mean, f.ci95, f.seeds.len()),
            100.0 * f.worst,
            f.worst_seed,
            paper_final(&f.task, &f.method)
        ));
    }
    let missing: Vec<String> = finals
        .iter()
        .filter(|f| !f.unevaluated.is_empty())
        .map(|f| format!("{}/{} seeds {}", f.task, f.method, f.unevaluated.join(",")))
        .collect();
    if !missing.is_empty() {
        md.push_str(&format!(
            "\nNot evaluated on 1000 goals: {}\n",
            missing.join("; ")
        ));
    }
    md.push('\n');
    md.push_str(&table_halves(finals));
    md
}

/// The seed protocol's check (docs/seeds.md) for every group holding seeds 1–10: the mean of
/// seeds 6–10 against the 95% t-interval of seeds 1–5.
fn table_halves(finals: &[Final]) -> String {
    let of = |f: &Final, ids: std::ops::RangeInclusive<u64>| -> Option<Vec<f64>> {
        ids.map(|i| {
            f.seeds
                .iter()
                .find(|s| s.0.parse::<u64>().ok() == Some(i))
                .map(|s| s.1)
        })
        .collect()
    };
    let rows: Vec<String> = finals
        .iter()
        .filter_map(|f| {
            let (a, b) = (of(f, 1..=5)?, of(f, 6..=10)?);
            let (ma, ha) = mean_ci(&a);
            let (mb, _) = mean_ci(&b);
            let inside = (mb - ma).abs() <= ha;
            Some(format!(
                "| {} | {} | {} | {:.1} | {} |\n",
                f.task.replace('-', " "),
                method_name(&f.method),
                pct(ma, ha, a.len()),
                100.0 * mb,
                if inside { "yes" } else { "**no**" }
            ))
        })
        .collect();
    if rows.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "### Seeds 6–10 against seeds 1–5\n\n\
         The seed protocol's check (docs/seeds.md): does the mean of seeds 6–10 lie within the \
         95% t-interval of seeds 1–5?\n\n\
         | task | method | seeds 1–5: mean ± 95% t | seeds 6–10: mean | inside |\n|---|---|---|---|---|\n",
    );
    for r in rows {
        md.push_str(&r);
    }
    md.push('\n');
    md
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

/// Curves, table1.md and summary.json of DIR from its finished cells (after evaluating on
/// 1000 goals those that lack it).
pub fn report(dir: &Path) -> Result<Report> {
    evaluate_finished(dir)?;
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
    let mut finals: Vec<Final> = by
        .iter()
        .filter_map(|((t, m), runs)| final_group(t, m, runs))
        .collect();
    finals.sort_by_key(|f| (task_rank(&f.task), method_rank(&f.method)));
    let mut tasks: Vec<String> = Vec::new();
    for g in &groups {
        if !tasks.contains(&g.task) {
            tasks.push(g.task.clone());
        }
    }
    let pictures = draw_curves(dir, &tasks, &groups)?;

    let mut md = table_final(&finals);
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
    let json = serde_json::json!({ "curves": &groups, "final": &finals });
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
    md.push_str(
        "## Curves' Table I (100 fixed goals): the objects, violation loss only against LCS-RL\n\n",
    );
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

#[cfg(test)]
mod tests {
    use super::*;

    fn group(task: &str, xs: &[f64]) -> Final {
        Final {
            task: task.into(),
            method: "lcs-rl".into(),
            goals: (1000, 1000),
            seeds: xs
                .iter()
                .enumerate()
                .map(|(i, x)| ((i + 1).to_string(), *x))
                .collect(),
            mean: 0.0,
            ci95: 0.0,
            worst: 0.0,
            worst_seed: String::new(),
            unevaluated: vec![],
        }
    }

    #[test]
    fn the_halves_check_compares_seeds_6_to_10_with_the_interval_of_1_to_5() {
        let same = group(
            "cube",
            &[0.9, 0.92, 0.88, 0.91, 0.89, 0.9, 0.91, 0.89, 0.9, 0.9],
        );
        let shifted = group(
            "mug",
            &[0.9, 0.92, 0.88, 0.91, 0.89, 0.6, 0.61, 0.59, 0.6, 0.6],
        );
        let short = group("wrench", &[0.9, 0.92, 0.88]);
        let t = table_halves(&[same, shifted, short]);
        assert!(
            t.contains("| cube | LCS-RL | 90.0 ± 2.0 (5) | 90.0 | yes |"),
            "{t}"
        );
        assert!(
            t.contains("| mug | LCS-RL | 90.0 ± 2.0 (5) | 60.0 | **no** |"),
            "{t}"
        );
        assert!(!t.contains("wrench"), "{t}");
        assert_eq!(table_halves(&[group("cube", &[0.9; 5])]), "");
    }
}
