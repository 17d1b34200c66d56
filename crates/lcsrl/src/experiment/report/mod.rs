//! The report of an experiment folder, whichever executor made its cells: learning curves
//! per task (mean and 95% t-interval over seeds), Table I, the cube's Fig. 3 and the transfer
//! of Fig. 4 beside the paper's figures (DIR/table1.md, DIR/summary.json, DIR/*.png).
//!
//! The parts: `scan` reads the finished cells, `aggregate` makes the statistics over seeds,
//! `tables` and `paper` write the tables beside the paper's numbers, `costs` what each method
//! costs per task, `pictures` the curves.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use crate::experiment::grid::CUBE;

mod aggregate;
mod costs;
mod paper;
mod pictures;
mod scan;
mod tables;

use aggregate::{aggregate, final_group, method_rank, task_rank, Final, Group};
use pictures::draw_curves;
pub use scan::evaluate_finished;
use scan::{eval_goals, scan, CellCurve};
use tables::{table_cube, table_final, table_objects, table_transfer};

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
    md.push_str(&costs::table_costs(&tasks, &groups, &finals, &cells));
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
    let costs: Vec<serde_json::Value> = cells
        .iter()
        .map(|c| serde_json::json!({"task": c.task, "method": c.label, "seed": c.seed, "cost": c.cost}))
        .collect();
    let json = serde_json::json!({ "curves": &groups, "final": &finals, "costs": costs });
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
