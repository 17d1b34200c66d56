//! `lcsrl front`: success against planning time per step (issue 42's front). Each final model
//! of a Table I grid is evaluated on the same goals with its planner at several budgets —
//! LCS-MPC at horizons H, MPPI (PDDM's ensembles) at sample counts N — and each point's success
//! (mean and 95% t-interval over seeds) is set against the planner's CPU per closed-loop step
//! (per-thread CPU measured in the loop; the median over seeds).
//!
//! ```text
//! OUT/TASK/METHOD/seedS/H5.json   one `lcsrl eval --json` per point (resumable: kept)
//! OUT/front.md, OUT/front.json    the table
//! OUT/front-TASK.png              the picture, planning time on a log axis
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Parser};

use crate::cmd::eval::{self, EvalArgs};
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
    if !a.report_only {
        evaluate(&a)?;
    }
    let points = read_points(&a)?;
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

/// The model file and the points of each (task, method, seed) of the grid.
fn planned(a: &FrontArgs) -> Vec<(PathBuf, PathBuf, &'static str, usize)> {
    let mut v = Vec::new();
    for task in &a.tasks {
        for &s in &a.seeds.0 {
            let run = |m: &str| a.grid.join(task).join(m).join(format!("seed{s}"));
            let out =
                |m: &str, b: String| a.out.join(task).join(m).join(format!("seed{s}")).join(b);
            let model = run("lcs-rl").join("model.json");
            if model.is_file() {
                for &h in &a.horizons {
                    v.push((
                        model.clone(),
                        out("lcs-rl", format!("H{h}.json")),
                        "--horizon",
                        h,
                    ));
                }
            }
            let ens = run("pddm").join("ensemble.safetensors");
            if ens.is_file() {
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
    v
}

/// Evaluates every point not yet on disk (in this process, one after another; each
/// evaluation is parallel over its episodes).
fn evaluate(a: &FrontArgs) -> Result<()> {
    let todo: Vec<_> = planned(a).into_iter().filter(|p| !p.1.is_file()).collect();
    outln!("front         {} points to evaluate", todo.len());
    for (i, (model, json, flag, value)) in todo.iter().enumerate() {
        std::fs::create_dir_all(json.parent().expect("a point's folder"))?;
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

fn read_points(a: &FrontArgs) -> Result<Vec<Point>> {
    let mut v = Vec::new();
    for (_, json, flag, size) in planned(a) {
        if !json.is_file() {
            continue;
        }
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json)?)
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
