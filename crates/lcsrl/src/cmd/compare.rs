//! `lcsrl compare DIR...`: learning curves of several runs, grouped by method (mean and 95%
//! t-interval over seeds), in one PNG, and a table of peak and final success per method.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::cmd::train::task_label;
use crate::files::check_writable_file;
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

/// Two-sided 97.5% quantile of Student's t with `df` degrees of freedom.
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[df - 1],
        _ => 1.96,
    }
}

/// Mean and half-width of the 95% t-interval (0 for a single sample).
pub fn mean_ci(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, t975(n - 1) * (var / n as f64).sqrt())
}

/// One run's evaluated points: (minutes of data, success rate).
struct Run {
    method: String,
    task: String,
    points: Vec<(f64, f64)>,
}

/// (minutes of data, success rate) of every evaluated iteration in a run's metrics.jsonl.
pub fn read_points(dir: &Path) -> Result<Vec<(f64, f64)>> {
    read_key(dir, "success_rate")
}

/// (minutes of data, value of `key`) of every line of a run's metrics.jsonl that has it.
pub fn read_key(dir: &Path, key: &str) -> Result<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl"))
        .with_context(|| format!("{}: no metrics.jsonl", dir.display()))?;
    let mut points = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line).with_context(|| {
            format!(
                "{}: metrics.jsonl line {} is malformed",
                dir.display(),
                i + 1
            )
        })?;
        if let (Some(m), Some(s)) = (v["minutes_of_data"].as_f64(), v[key].as_f64()) {
            points.push((m, s));
        }
    }
    Ok(points)
}

fn read_run(dir: &Path) -> Result<Run> {
    let cfg_text = std::fs::read_to_string(dir.join("config.toml"))
        .with_context(|| format!("{}: no config.toml (is it a run folder?)", dir.display()))?;
    let cfg: toml::Value = toml::from_str(&cfg_text)
        .with_context(|| format!("{}: malformed config.toml", dir.display()))?;
    let method = cfg
        .get("method")
        .and_then(|v| v.as_str())
        .unwrap_or("?")
        .to_string();
    let task = cfg.get("task").and_then(|v| v.as_str()).unwrap_or("?");
    let task = task_label(task).to_string();
    let points = read_points(dir)?;
    if points.is_empty() {
        bail!(
            "{}: no evaluated iterations in metrics.jsonl",
            dir.display()
        );
    }
    Ok(Run {
        method,
        task,
        points,
    })
}

/// Per method: the curve over seeds, aligned by evaluation index, and peak/final statistics.
#[derive(serde::Serialize)]
pub struct MethodSummary {
    pub method: String,
    pub task: String,
    pub seeds: usize,
    pub peak_mean: f64,
    pub peak_ci95: f64,
    pub final_mean: f64,
    pub final_ci95: f64,
    pub final_minutes: f64,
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
    println!("| run | points | first | last | mean |");
    println!("|---|---|---|---|---|");
    for c in &curves {
        let pts = &c.points;
        let mean = pts.iter().map(|p| p.1).sum::<f64>() / pts.len() as f64;
        println!(
            "| {} | {} | {:.4e} | {:.4e} | {:.4e} |",
            c.label,
            pts.len(),
            pts[0].1,
            pts[pts.len() - 1].1,
            mean
        );
    }
    println!("picture: {}", args.out.display());
    Ok(())
}

pub fn run(args: CompareArgs) -> Result<()> {
    check_writable_file(&args.out, "--out")?;
    if let Some(j) = &args.json {
        check_writable_file(j, "--json")?;
    }
    if let Some(key) = &args.metric {
        return run_metric(&args, key);
    }
    let mut groups: BTreeMap<(String, String), Vec<Run>> = BTreeMap::new();
    for d in &args.runs {
        let mut r = read_run(d)?;
        if args.by_folder {
            r.method = folder_group(d);
        }
        groups
            .entry((r.method.clone(), r.task.clone()))
            .or_default()
            .push(r);
    }
    let mut curves = Vec::new();
    let mut table = Vec::new();
    for ((method, task), runs) in &groups {
        let n_pts = runs.iter().map(|r| r.points.len()).min().unwrap_or(0);
        let mut points = Vec::new();
        let mut band = Vec::new();
        for k in 0..n_pts {
            let xs: Vec<f64> = runs.iter().map(|r| r.points[k].1).collect();
            let minutes = runs.iter().map(|r| r.points[k].0).sum::<f64>() / runs.len() as f64;
            let (m, h) = mean_ci(&xs);
            points.push((minutes, m));
            band.push((minutes, (m - h).max(0.0), (m + h).min(1.0)));
        }
        // Peak: each seed's best evaluation; final: each seed's last.
        let peaks: Vec<f64> = runs
            .iter()
            .map(|r| r.points.iter().map(|p| p.1).fold(0.0, f64::max))
            .collect();
        let finals: Vec<f64> = runs.iter().map(|r| r.points.last().unwrap().1).collect();
        let (pm, ph) = mean_ci(&peaks);
        let (fm, fh) = mean_ci(&finals);
        table.push(MethodSummary {
            method: method.clone(),
            task: task.clone(),
            seeds: runs.len(),
            peak_mean: pm,
            peak_ci95: ph,
            final_mean: fm,
            final_ci95: fh,
            final_minutes: points.last().map(|p| p.0).unwrap_or(f64::NAN),
        });
        curves.push(Curve {
            label: format!("{method} ({task}, {} seeds)", runs.len()),
            points,
            band: Some(band),
        });
    }
    success_curves(
        &args.out,
        "success rate: mean and 95% t-interval over seeds",
        &curves,
    )?;
    println!("| method | task | seeds | peak success (%) | final success (%) | final minutes |");
    println!("|---|---|---|---|---|---|");
    for s in &table {
        println!(
            "| {} | {} | {} | {} | {} | {:.1} |",
            s.method,
            s.task,
            s.seeds,
            pct_pm(s.peak_mean, s.peak_ci95, s.seeds),
            pct_pm(s.final_mean, s.final_ci95, s.seeds),
            s.final_minutes
        );
    }
    println!("picture: {}", args.out.display());
    if let Some(j) = &args.json {
        lcs::io::write_atomic(j, serde_json::to_string_pretty(&table)?.as_bytes())?;
    }
    Ok(())
}

/// The name of the folder that holds run folder `d` (its parent), for `--by-folder`.
fn folder_group(d: &Path) -> String {
    let d = d.canonicalize().unwrap_or_else(|_| d.to_path_buf());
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
    fn t_interval_of_known_sample() {
        // 0.5, 0.7, 0.9: mean 0.7, sd 0.2, half-width 4.303·0.2/√3 = 0.4969.
        let (m, h) = mean_ci(&[0.5, 0.7, 0.9]);
        assert!((m - 0.7).abs() < 1e-12);
        assert!((h - 0.49687).abs() < 1e-4, "{h}");
        assert_eq!(mean_ci(&[0.3]).1, 0.0);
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
            assert_eq!(r.points, vec![(1.0, 0.5)]);
            assert_eq!(read_key(&d, "success_rate").unwrap(), vec![(1.0, 0.5)]);
            let parent = d.parent().unwrap().file_name().unwrap().to_string_lossy();
            assert_eq!(folder_group(&d), parent);
            assert!(read_key(&d, "kl_after").unwrap().is_empty());
        }
        std::fs::remove_dir_all(&d).ok();
    }
}
