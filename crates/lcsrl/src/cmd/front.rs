//! `lcsrl front`: success against planning time per step (issue 42's front). Each final model
//! of a Table I grid is evaluated on the same goals with its planner at several budgets —
//! LCS-MPC at horizons H, MPPI (PDDM's ensembles) at sample counts N — and each point's success
//! (mean and 95% t-interval over seeds) is set against the planner's CPU per closed-loop step
//! (per-thread CPU measured in the loop; the median over seeds).
//!
//! ```text
//! OUT/TASK/METHOD/seedS/H5.json   one `lcsrl eval --json` per point (resumable: kept; the
//!                                  run's own budget copied from its final_eval.json)
//! OUT/front.md, OUT/front.json    the table
//! OUT/front-TASK.png              the picture, planning time on a log axis
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Parser};

use learn::config::TrainConfig;

use crate::cmd::eval::{self, EvalArgs};
use crate::experiment::cell::{cell_state, CellState};
use crate::experiment::final_eval;
use crate::opts::Seeds;
use crate::outln;

#[derive(Args, Debug)]
pub struct FrontArgs {
    /// The grid whose final models are evaluated (`lcsrl experiment paper --out DIR`):
    /// DIR/TASK/lcs-rl/seedS/model.json and DIR/TASK/pddm/seedS/ensemble.safetensors.
    #[arg(long, value_name = "DIR")]
    pub grid: PathBuf,
    /// Where the points, the table and the pictures go.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Tasks, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "cube,mug,wrench")]
    pub tasks: Vec<String>,
    /// Seeds (N, A-B, or a list of either).
    #[arg(long, value_parser = crate::opts::seed_set, default_value = "1-5")]
    pub seeds: Seeds,
    /// LCS-MPC's horizons, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "3,5,8", value_parser = crate::opts::count(1, 200))]
    pub horizons: Vec<usize>,
    /// MPPI's sample counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "25,50,100,200,400,700", value_parser = crate::opts::count(1, 1_000_000))]
    pub samples: Vec<usize>,
    /// Goals per point (goal set 100, as Table I's final evaluations).
    #[arg(long, default_value_t = 1000, value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub goals: usize,
    /// Only the table and pictures of the points already evaluated.
    #[arg(long)]
    pub report_only: bool,
}

/// `lcsrl eval`'s arguments parsed as its command line parses them (one validation).
#[derive(Parser)]
struct EvalOnly {
    #[command(flatten)]
    eval: EvalArgs,
}

/// One point of one seed: its method, budget label and figures.
struct Point {
    task: String,
    method: &'static str,
    /// "H5" or "N100".
    budget: String,
    /// H or N, for the order along a curve.
    size: usize,
    success: f64,
    plan_ms: f64,
}

pub fn run(a: FrontArgs) -> Result<()> {
    anyhow::ensure!(
        a.grid.is_dir(),
        "--grid {}: no such folder",
        a.grid.display()
    );
    let planned = planned(&a)?;
    if !a.report_only {
        evaluate(&a, &planned)?;
    }
    let points = read_points(&planned)?;
    anyhow::ensure!(
        !points.is_empty(),
        "no point evaluated under {} (is {} a grid with final models?)",
        a.out.display(),
        a.grid.display()
    );
    let rows = aggregate(&points);
    let md = table(&rows, &a);
    outln!("{md}");
    std::fs::create_dir_all(&a.out)?;
    std::fs::write(a.out.join("front.md"), &md)?;
    std::fs::write(
        a.out.join("front.json"),
        serde_json::to_string_pretty(&rows.iter().map(Row::json).collect::<Vec<_>>())?,
    )?;
    for task in &a.tasks {
        let mine: Vec<&Row> = rows.iter().filter(|r| &r.task == task).collect();
        if !mine.is_empty() {
            let png = a.out.join(format!("front-{task}.png"));
            crate::plot::front(&png, task, &series(&mine))?;
            outln!("picture       {}", png.display());
        }
    }
    Ok(())
}

/// A run folder's final model, unless its run is still training (a checkpoint of an
/// unfinished run: its model.json or ensemble is an intermediate one). A folder with a model and
/// no checkpoint (a model copied in) is taken as it is.
fn final_model(dir: &Path, file: &str) -> Result<Option<PathBuf>> {
    let model = dir.join(file);
    if !model.is_file() {
        return Ok(None);
    }
    Ok(match cell_state(dir, None)? {
        CellState::Partial { iter, total } => {
            outln!(
                "skipped       {} (still training: iteration {iter}/{total})",
                dir.display()
            );
            None
        }
        CellState::Fresh | CellState::Finished => Some(model),
    })
}

/// A point to evaluate: the model, the point's file, and `lcsrl eval`'s budget flag and value.
type Planned = (PathBuf, PathBuf, &'static str, usize);

/// The model file and the points of each (task, method, seed) of the grid.
fn planned(a: &FrontArgs) -> Result<Vec<Planned>> {
    let mut v = Vec::new();
    for task in &a.tasks {
        for &s in &a.seeds.0 {
            let run = |m: &str| a.grid.join(task).join(m).join(format!("seed{s}"));
            let out =
                |m: &str, b: String| a.out.join(task).join(m).join(format!("seed{s}")).join(b);
            if let Some(model) = final_model(&run("lcs-rl"), "model.json")? {
                for &h in &a.horizons {
                    v.push((
                        model.clone(),
                        out("lcs-rl", format!("H{h}.json")),
                        "--horizon",
                        h,
                    ));
                }
            }
            if let Some(ens) = final_model(&run("pddm"), "ensemble.safetensors")? {
                for &n in &a.samples {
                    v.push((
                        ens.clone(),
                        out("pddm", format!("N{n}.json")),
                        "--samples",
                        n,
                    ));
                }
            }
        }
    }
    Ok(v)
}

/// The run's own final evaluation (CELL/final_eval.json, `lcsrl experiment`'s), if it is this
/// point: of the same model on the same goals, with the planner settings the point's
/// evaluation would use (the run's configuration at this horizon or sample count).
fn same_as_final_eval(model: &Path, flag: &str, value: usize, goals: usize) -> Option<PathBuf> {
    let dir = model.parent()?;
    final_eval::cached(dir, Some(goals))?;
    let file = dir.join(final_eval::FILE);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).ok()?).ok()?;
    r["plan_cpu_ms"].as_f64()?;
    let cfg = TrainConfig::from_file(&dir.join("config.toml")).ok()?;
    let same = if flag == "--horizon" {
        // The cost weights come from the run's policy file in both evaluations.
        let mut mpc = cfg.mpc.clone();
        mpc.horizon = value;
        let mut want = serde_json::to_value(&mpc).ok()?;
        let mut got = r["mpc"].clone();
        for v in [&mut want, &mut got] {
            v.as_object_mut()?.remove("plan_cost");
        }
        r["planner"] == "lcs-mpc" && got == want
    } else {
        let mut pddm = cfg.pddm.clone();
        pddm.samples = value;
        r["planner"] == "mppi" && r["pddm"] == serde_json::to_value(&pddm).ok()?
    };
    same.then_some(file)
}

/// Evaluates every point not yet on disk (in this process, one after another; each
/// evaluation is parallel over its episodes); a point that is its run's final evaluation is
/// copied from it.
fn evaluate(a: &FrontArgs, planned: &[Planned]) -> Result<()> {
    let todo: Vec<_> = planned.iter().filter(|p| !p.1.is_file()).collect();
    outln!("front         {} points to evaluate", todo.len());
    for (i, (model, json, flag, value)) in todo.iter().enumerate() {
        std::fs::create_dir_all(json.parent().expect("a point's folder"))?;
        if let Some(fe) = same_as_final_eval(model, flag, *value, a.goals) {
            std::fs::copy(&fe, json)?;
            outln!(
                "[{}/{}]        {} (the run's {})",
                i + 1,
                todo.len(),
                json.display(),
                final_eval::FILE
            );
            continue;
        }
        let part = json.with_extension("part.json");
        let mut args = EvalOnly::try_parse_from([
            "eval".into(),
            "--model".into(),
            model.as_os_str().to_owned(),
            "--goals".into(),
            a.goals.to_string().into(),
            "--seed".into(),
            "100".into(),
            flag.into(),
            value.to_string().into(),
            "--quiet".into(),
            "--json".into(),
            part.as_os_str().to_owned(),
        ] as [std::ffi::OsString; 12])?
        .eval;
        // A model without its run's config.toml is evaluated on the grid's task folder.
        if !model.with_file_name("config.toml").is_file() {
            let task = json.ancestors().nth(3).and_then(Path::file_name);
            args.task = task.map(|t| t.to_string_lossy().into_owned());
        }
        eval::run(args).with_context(|| format!("evaluating {}", model.display()))?;
        std::fs::rename(&part, json)?;
        outln!("[{}/{}]        {}", i + 1, todo.len(), json.display());
    }
    Ok(())
}

fn read_points(planned: &[Planned]) -> Result<Vec<Point>> {
    let mut v = Vec::new();
    for (_, json, flag, size) in planned {
        let (flag, size) = (*flag, *size);
        if !json.is_file() {
            continue;
        }
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json)?)
            .with_context(|| format!("{}: not an evaluation", json.display()))?;
        let num = |k: &str| {
            r[k].as_f64()
                .with_context(|| format!("{}: no {k}", json.display()))
        };
        let task = json.ancestors().nth(3).and_then(Path::file_name);
        v.push(Point {
            task: task
                .map(|t| t.to_string_lossy().into_owned())
                .unwrap_or_default(),
            method: if flag == "--horizon" {
                "LCS-RL"
            } else {
                "PDDM"
            },
            budget: format!("{}{size}", if flag == "--horizon" { "H" } else { "N" }),
            size,
            success: num("success_rate")?,
            plan_ms: num("plan_cpu_ms")?,
        });
    }
    Ok(v)
}

/// One budget of one method on one task, over its seeds.
struct Row {
    task: String,
    method: &'static str,
    budget: String,
    size: usize,
    seeds: usize,
    /// Mean success and the 95% t-interval's half-width.
    success: (f64, f64),
    plan_ms: f64,
}

impl Row {
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "task": self.task, "method": self.method, "budget": self.budget,
            "seeds": self.seeds, "success_mean": self.success.0, "success_ci95": self.success.1,
            "plan_cpu_ms_median": self.plan_ms,
        })
    }
}

fn aggregate(points: &[Point]) -> Vec<Row> {
    let mut groups: BTreeMap<(String, &str, usize), Vec<&Point>> = BTreeMap::new();
    for p in points {
        groups
            .entry((p.task.clone(), p.method, p.size))
            .or_default()
            .push(p);
    }
    groups
        .into_iter()
        .map(|((task, method, size), ps)| {
            let success: Vec<f64> = ps.iter().map(|p| p.success).collect();
            let mut ms: Vec<f64> = ps.iter().map(|p| p.plan_ms).collect();
            Row {
                task,
                method,
                budget: ps[0].budget.clone(),
                size,
                seeds: ps.len(),
                success: learn::stats::mean_ci(&success),
                plan_ms: learn::stats::median(&mut ms),
            }
        })
        .collect()
}

fn table(rows: &[Row], a: &FrontArgs) -> String {
    let mut s = format!(
        "Success on {} goals (goal set 100) against the planner's CPU per step (median over seeds), final models of {}\n\n\
         | task | method | budget | seeds | success (%) mean ± 95% t | planner CPU per step (ms) |\n|---|---|---|---|---|---|\n",
        a.goals,
        a.grid.display()
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {} | {} | {:.1} ± {:.1} | {:.3} |\n",
            r.task,
            r.method,
            r.budget,
            r.seeds,
            100.0 * r.success.0,
            100.0 * r.success.1,
            r.plan_ms
        );
    }
    s
}

/// Each method's points of one task, ordered by budget.
fn series(rows: &[&Row]) -> Vec<crate::plot::FrontSeries> {
    let mut by: BTreeMap<&str, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        by.entry(r.method).or_default().push(r);
    }
    by.into_iter()
        .map(|(m, mut rs)| {
            rs.sort_by_key(|r| r.size);
            crate::plot::FrontSeries {
                label: m.to_string(),
                points: rs
                    .iter()
                    .map(|r| (r.plan_ms, r.success.0, r.success.1, r.budget.clone()))
                    .collect(),
            }
        })
        .collect()
}
