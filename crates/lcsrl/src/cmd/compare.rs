//! `lcsrl compare DIR...`: learning curves of several runs, grouped by method (mean and 95%
//! t-interval over seeds), in one PNG, and a table of peak and final success per method.

use crate::{errln, outln};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::cmd::train::task_label;
use crate::files::{check_outputs, check_writable_file};
use crate::plot::{metric_curves, success_curves, Curve};

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Run folders (each with config.toml and metrics.jsonl).
    #[arg(required = true, value_name = "DIR")]
    pub runs: Vec<PathBuf>,
    /// The picture to write (PNG).
    #[arg(long, default_value = "compare.png", value_name = "FILE")]
    pub out: PathBuf,
    /// Also write the table as JSON to this file (not with --metric).
    #[arg(long, value_name = "FILE", conflicts_with = "metric")]
    pub json: Option<PathBuf>,
    /// Draw this key of metrics.jsonl instead of the success rate, one line per run (e.g. a
    /// main-phase diagnostic: episode_return, surrogate_after, kl_after, mu_gap_before,
    /// pinned_fraction, explained_variance, grad_norm_B; see `learn::rl::DIAGNOSTICS`).
    #[arg(long, value_name = "KEY")]
    pub metric: Option<String>,
    /// Group the runs by the folder that holds them (e.g. runs/exp/VARIANT/seedS → VARIANT)
    /// instead of by method: variants of one method side by side.
    #[arg(long)]
    pub by_folder: bool,
    /// With --metric: a symmetric log scale (for values over many decades, such as a KL).
    #[arg(long, requires = "metric")]
    pub symlog: bool,
}

pub use learn::stats::mean_ci;

/// One run's evaluated points and what decides whether it may be averaged with another.
struct Run {
    dir: PathBuf,
    method: String,
    /// The task as the configuration names it (a built-in name or a file's path).
    task_source: String,
    /// The task's label: a built-in's name, a file's stem.
    task: String,
    seed: Option<i64>,
    /// The goal set of the evaluations: `eval.n_goals` and `eval.seed`.
    goals: String,
    /// The keys that decide when the run evaluates (warm-up and main-phase lengths,
    /// `eval.every`), as text.
    schedule: String,
    /// (iteration, minutes of data, success rate) of every evaluated iteration.
    points: Vec<(i64, f64, f64)>,
}

/// The lines of a run's metrics.jsonl, parsed.
fn read_lines(dir: &Path) -> Result<Vec<serde_json::Value>> {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl"))
        .with_context(|| format!("{}: no metrics.jsonl", dir.display()))?;
    text.lines()
        .enumerate()
        .map(|(i, line)| {
            serde_json::from_str(line).with_context(|| {
                format!(
                    "{}: metrics.jsonl line {} is malformed",
                    dir.display(),
                    i + 1
                )
            })
        })
        .collect()
}

/// (minutes of data, value of `key`) of every line of a run's metrics.jsonl that has it.
pub fn read_key(dir: &Path, key: &str) -> Result<Vec<(f64, f64)>> {
    Ok(read_lines(dir)?
        .iter()
        .filter_map(|v| Some((v["minutes_of_data"].as_f64()?, v[key].as_f64()?)))
        .collect())
}

/// The keys of a run's configuration that decide at which iterations and minutes of data it
/// is evaluated (a missing key reads "?").
const SCHEDULE_KEYS: [&str; 7] = [
    "warmup.random_rollouts",
    "warmup.iterations",
    "warmup.rollouts_per_iter",
    "eval.every",
    "ppo.warmup_minutes",
    "ppo.total_minutes",
    "ppo.rollouts_per_iter",
];

fn config_value(cfg: &toml::Value, key: &str) -> String {
    let mut v = Some(cfg);
    for part in key.split('.') {
        v = v.and_then(|v| v.get(part));
    }
    match v {
        Some(toml::Value::String(s)) => s.clone(),
        Some(v) => v.to_string(),
        None => "?".into(),
    }
}

/// (iteration, minutes of data, success rate) of every evaluated iteration of a run.
pub fn read_evaluations(dir: &Path) -> Result<Vec<(i64, f64, f64)>> {
    let mut points = Vec::new();
    for (i, v) in read_lines(dir)?.iter().enumerate() {
        if let (Some(m), Some(s)) = (v["minutes_of_data"].as_f64(), v["success_rate"].as_f64()) {
            // Old metrics without `iter` count their evaluated lines.
            points.push((v["iter"].as_i64().unwrap_or(i as i64), m, s));
        }
    }
    Ok(points)
}

fn read_run(dir: &Path) -> Result<Run> {
    let cfg_text = std::fs::read_to_string(dir.join("config.toml"))
        .with_context(|| format!("{}: no config.toml (is it a run folder?)", dir.display()))?;
    let cfg: toml::Value = toml::from_str(&cfg_text)
        .with_context(|| format!("{}: malformed config.toml", dir.display()))?;
    let task_source = config_value(&cfg, "task");
    let points = read_evaluations(dir)?;
    if points.is_empty() {
        bail!(
            "{}: no evaluated iterations in metrics.jsonl",
            dir.display()
        );
    }
    Ok(Run {
        dir: dir.to_path_buf(),
        method: config_value(&cfg, "method"),
        task: task_label(&task_source).to_string(),
        task_source,
        seed: cfg.get("seed").and_then(|v| v.as_integer()),
        goals: format!(
            "{} goals of seed {}",
            config_value(&cfg, "eval.n_goals"),
            config_value(&cfg, "eval.seed")
        ),
        schedule: SCHEDULE_KEYS
            .iter()
            .map(|k| format!("{k} = {}", config_value(&cfg, k)))
            .collect::<Vec<_>>()
            .join(", "),
        points,
    })
}

/// Runs that may be averaged: the same method (or folder), task, goal set and evaluation
/// schedule, distinct seeds.
struct Group {
    label: String,
    task: String,
    runs: Vec<Run>,
}

impl Group {
    /// The curve: the iterations every run evaluated, at the minutes of data the runs have
    /// there (the largest, when episodes cut short by simulation failures make them differ),
    /// with each run's value; notes say what was left out or differs.
    fn aligned(&self) -> (Vec<(f64, Vec<f64>)>, Vec<String>) {
        let mut notes = Vec::new();
        let curves: Vec<&[(i64, f64, f64)]> = self.runs.iter().map(|r| &r.points[..]).collect();
        let al = learn::stats::align(&curves);
        let mut out = Vec::new();
        for a in &al {
            let (lo, hi) = a.minutes;
            if hi - lo > 1e-9 {
                notes.push(format!(
                    "{}: at iteration {} the runs have {lo:.3}–{hi:.3} minutes of data \
                     (episodes cut short); plotted at {hi:.3}",
                    self.label, a.iter
                ));
            }
            out.push((hi, a.values.clone()));
        }
        let iters = &al;
        for r in &self.runs {
            let left = r.points.len() - iters.len();
            if left > 0 {
                notes.push(format!(
                    "{}: {left} evaluation(s) not in the curve (not every run of {} has them)",
                    r.dir.display(),
                    self.label
                ));
            }
        }
        (out, notes)
    }
}

/// Groups the runs by `label_of` and task; a label whose runs differ in method, goal set or
/// evaluation schedule is split (the returned notes say why); a seed given twice in a group
/// is refused.
fn group_runs(
    runs: Vec<Run>,
    label_of: impl Fn(&Run) -> String,
) -> Result<(Vec<Group>, Vec<String>)> {
    type Key = (String, String, String, String);
    let mut by_label: BTreeMap<(String, String), BTreeMap<Key, Vec<Run>>> = BTreeMap::new();
    for r in runs {
        let label = label_of(&r);
        let key = (
            r.task_source.clone(),
            r.method.clone(),
            r.goals.clone(),
            r.schedule.clone(),
        );
        by_label
            .entry((label, r.task.clone()))
            .or_default()
            .entry(key)
            .or_default()
            .push(r);
    }
    let mut groups = Vec::new();
    let mut notes = Vec::new();
    for ((label, task), parts) in by_label {
        let keys: Vec<Key> = parts.keys().cloned().collect();
        let field = |k: &Key, f: usize| [&k.0, &k.1, &k.2, &k.3][f].clone();
        // The fields in which the label's runs differ, with their distinct values.
        let differ: Vec<(usize, Vec<String>)> = (0..4)
            .map(|f| {
                let mut vals: Vec<String> = keys.iter().map(|k| field(k, f)).collect();
                vals.sort();
                vals.dedup();
                (f, vals)
            })
            .filter(|(_, vals)| vals.len() > 1)
            .collect();
        let split = keys.len() > 1;
        if split {
            const WHY: [&str; 4] = [
                "the task files differ",
                "the methods differ",
                "the goal sets differ",
                "the evaluation schedules differ",
            ];
            let why: Vec<String> = differ
                .iter()
                .map(|(f, vals)| {
                    let vals: Vec<String> = match f {
                        3 => only_differing(vals),
                        _ => vals.clone(),
                    };
                    format!("{} ({})", WHY[*f], vals.join(" / "))
                })
                .collect();
            notes.push(format!(
                "{label} ({task}) is split into {} groups that cannot be averaged: {}",
                keys.len(),
                why.join("; ")
            ));
        }
        for (key, runs) in parts {
            let mut seen: BTreeMap<i64, &Path> = BTreeMap::new();
            for r in &runs {
                let Some(seed) = r.seed else { continue };
                if let Some(other) = seen.insert(seed, &r.dir) {
                    bail!(
                        "{} and {} are both seed {seed} of {label} ({task}): a group averages \
                         distinct seeds (is it the same run twice?); give each seed once",
                        other.display(),
                        r.dir.display()
                    );
                }
            }
            let label = if split {
                let what: Vec<String> = differ
                    .iter()
                    .map(|(f, vals)| match f {
                        3 => {
                            let i = vals.iter().position(|v| *v == key.3).unwrap_or(0);
                            format!("schedule {}", i + 1)
                        }
                        _ => field(&key, *f),
                    })
                    .collect();
                format!("{label} [{}]", what.join(", "))
            } else {
                label.clone()
            };
            groups.push(Group {
                label,
                task: task.clone(),
                runs,
            });
        }
    }
    Ok((groups, notes))
}

/// Schedules ("key = value, ...") cut to the keys whose values are not the same in all.
fn only_differing(schedules: &[String]) -> Vec<String> {
    let split: Vec<Vec<&str>> = schedules.iter().map(|s| s.split(", ").collect()).collect();
    split
        .iter()
        .map(|items| {
            items
                .iter()
                .filter(|item| !split.iter().all(|other| other.contains(item)))
                .copied()
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect()
}

/// Per method: the curve over seeds, aligned by evaluated iteration (the same minutes of
/// data in every run), and peak/final statistics over the curve's points.
#[derive(serde::Serialize)]
pub struct MethodSummary {
    pub method: String,
    pub task: String,
    pub seeds: usize,
    /// The run folders averaged.
    pub runs: Vec<PathBuf>,
    pub peak_mean: f64,
    pub peak_ci95: f64,
    pub final_mean: f64,
    pub final_ci95: f64,
    pub final_minutes: f64,
    /// The curve: (minutes of data, mean success) at each point.
    pub curve: Vec<(f64, f64)>,
}

/// `--metric KEY`: one line per run of KEY against minutes of data, and a table of each
/// run's first, last and mean value.
fn run_metric(args: &CompareArgs, key: &str) -> Result<()> {
    // Every run is read (and refused if it lacks the key) before anything is printed.
    let mut curves = Vec::new();
    for d in &args.runs {
        let pts = read_key(d, key)?;
        if pts.is_empty() {
            bail!(
                "{}: no line of metrics.jsonl has the key {key:?}",
                d.display()
            );
        }
        curves.push(Curve {
            label: d.display().to_string(),
            points: pts,
            band: None,
        });
    }
    metric_curves(
        &args.out,
        &format!("{key} per iteration"),
        key,
        &curves,
        args.symlog,
    )?;
    outln!("| run | points | first | last | mean |");
    outln!("|---|---|---|---|---|");
    for c in &curves {
        let pts = &c.points;
        let mean = pts.iter().map(|p| p.1).sum::<f64>() / pts.len() as f64;
        outln!(
            "| {} | {} | {:.4e} | {:.4e} | {:.4e} |",
            c.label,
            pts.len(),
            pts[0].1,
            pts[pts.len() - 1].1,
            mean
        );
    }
    outln!("picture: {}", args.out.display());
    Ok(())
}

pub fn run(args: CompareArgs) -> Result<()> {
    check_writable_file(&args.out, "--out")?;
    let mut outputs: Vec<(&str, &Path)> = vec![("--out", &args.out)];
    if let Some(j) = &args.json {
        check_writable_file(j, "--json")?;
        outputs.push(("--json", j));
    }
    check_outputs(&outputs, &[])?;
    if let Some(key) = &args.metric {
        return run_metric(&args, key);
    }
    let runs = args
        .runs
        .iter()
        .map(|d| read_run(d))
        .collect::<Result<Vec<_>>>()?;
    let (groups, notes) = if args.by_folder {
        group_runs(runs, |r| folder_group(&r.dir))?
    } else {
        group_runs(runs, |r| r.method.clone())?
    };
    for n in &notes {
        errln!("note: {n}");
    }
    let mut curves = Vec::new();
    let mut table = Vec::new();
    for g in &groups {
        let (aligned, notes) = g.aligned();
        for n in &notes {
            errln!("note: {n}");
        }
        if aligned.is_empty() {
            bail!(
                "{}: its runs have no evaluated iteration in common",
                g.label
            );
        }
        let mut points = Vec::new();
        let mut band = Vec::new();
        for (minutes, xs) in &aligned {
            let (m, h) = mean_ci(xs);
            points.push((*minutes, m));
            band.push((*minutes, (m - h).max(0.0), (m + h).min(1.0)));
        }
        // Peak: each seed's best point of the curve; final: each seed's last.
        let n = g.runs.len();
        let peaks: Vec<f64> = (0..n)
            .map(|i| aligned.iter().map(|p| p.1[i]).fold(0.0, f64::max))
            .collect();
        let finals: Vec<f64> = aligned.last().unwrap().1.clone();
        let (pm, ph) = mean_ci(&peaks);
        let (fm, fh) = mean_ci(&finals);
        table.push(MethodSummary {
            method: g.label.clone(),
            task: g.task.clone(),
            seeds: n,
            runs: g.runs.iter().map(|r| r.dir.clone()).collect(),
            peak_mean: pm,
            peak_ci95: ph,
            final_mean: fm,
            final_ci95: fh,
            final_minutes: points.last().map(|p| p.0).unwrap_or(f64::NAN),
            curve: points.clone(),
        });
        let seeds = if n == 1 {
            "1 seed".into()
        } else {
            format!("{n} seeds")
        };
        curves.push(Curve {
            label: format!("{} ({}, {seeds})", g.label, g.task),
            points,
            band: Some(band),
        });
    }
    success_curves(
        &args.out,
        "success rate: mean and 95% t-interval over seeds",
        &curves,
    )?;
    outln!("| method | task | seeds | peak success (%) | final success (%) | final minutes |");
    outln!("|---|---|---|---|---|---|");
    for s in &table {
        outln!(
            "| {} | {} | {} | {} | {} | {:.1} |",
            s.method,
            s.task,
            s.seeds,
            pct_pm(s.peak_mean, s.peak_ci95, s.seeds),
            pct_pm(s.final_mean, s.final_ci95, s.seeds),
            s.final_minutes
        );
    }
    outln!("picture: {}", args.out.display());
    if let Some(j) = &args.json {
        lcs::io::write_atomic(j, serde_json::to_string_pretty(&table)?.as_bytes())?;
    }
    Ok(())
}

/// The name of the folder that holds run folder `d` (its parent), for `--by-folder`: as the
/// path is written (a folder of symbolic links to runs elsewhere names their group), resolved
/// only where it does not name one (`.`, `seed1`).
fn folder_group(d: &Path) -> String {
    let named = d.file_name().is_some() && d.parent().and_then(|p| p.file_name()).is_some();
    let d = if named {
        d.to_path_buf()
    } else {
        d.canonicalize().unwrap_or_else(|_| d.to_path_buf())
    };
    d.parent()
        .and_then(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "?".into())
}

/// "mean ± half-width" in percent; one seed has no interval, so only its value.
fn pct_pm(mean: f64, half: f64, seeds: usize) -> String {
    if seeds < 2 {
        format!("{:.1}", 100.0 * mean)
    } else {
        format!("{:.1} ± {:.1}", 100.0 * mean, 100.0 * half)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mean_and_interval_are_printed_in_percent() {
        assert_eq!(pct_pm(0.3, 0.0, 1), "30.0");
        assert_eq!(pct_pm(0.7, 0.49687, 3), "70.0 ± 49.7");
    }

    #[test]
    fn a_task_file_is_labelled_by_its_stem_a_builtin_by_its_name() {
        let d = std::env::temp_dir().join(format!("lcsrl-compare-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("metrics.jsonl"),
            "{\"minutes_of_data\": 1.0, \"success_rate\": 0.5}\n",
        )
        .unwrap();
        for (task, label) in [
            ("/x/cube-real-kp3000.toml", "cube-real-kp3000"),
            ("mug", "mug"),
        ] {
            let cfg = format!("task = \"{task}\"\nmethod = \"vio\"\n");
            std::fs::write(d.join("config.toml"), cfg).unwrap();
            let r = read_run(&d).unwrap();
            assert_eq!((r.task.as_str(), r.method.as_str()), (label, "vio"));
            assert_eq!(r.points, vec![(0, 1.0, 0.5)]);
            assert_eq!(read_key(&d, "success_rate").unwrap(), vec![(1.0, 0.5)]);
            let parent = d.parent().unwrap().file_name().unwrap().to_string_lossy();
            assert_eq!(folder_group(&d), parent);
            assert!(read_key(&d, "kl_after").unwrap().is_empty());
        }
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_folder_of_links_names_the_group_of_the_runs_it_links_to() {
        let d = std::env::temp_dir().join(format!("lcsrl-group-{}", std::process::id()));
        std::fs::create_dir_all(d.join("exp/lcs-rl/seed1")).unwrap();
        std::fs::create_dir_all(d.join("cmp")).unwrap();
        std::os::unix::fs::symlink("../exp/lcs-rl", d.join("cmp/upright")).unwrap();
        assert_eq!(folder_group(&d.join("cmp/upright/seed1")), "upright");
        assert_eq!(folder_group(&d.join("exp/lcs-rl/seed1/")), "lcs-rl");
        std::fs::remove_dir_all(&d).ok();
    }
}
