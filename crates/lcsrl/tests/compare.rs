//! `lcsrl compare` (issue 16, item 5), driving the real binary on hand-made run folders: runs
//! are averaged only when they are comparable (same method, task, goal set and evaluation
//! schedule, distinct seeds), otherwise split with a note or refused; every curve point lies
//! at minutes of data that the runs have.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcsrl-compare-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A run folder: seed, `eval.n_goals`, `warmup.rollouts_per_iter`, and its evaluations as
/// (minutes of data, success rate), one per iteration.
fn run(
    dir: &Path,
    name: &str,
    seed: u64,
    n_goals: usize,
    per_iter: usize,
    pts: &[(f64, f64)],
) -> String {
    let d = dir.join(name);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(
        d.join("config.toml"),
        format!(
            "# lcsrl train: the fully resolved configuration of this run.\ntask = \"cube\"\nmethod = \"vio\"\nseed = {seed}\n[warmup]\nrollouts_per_iter = {per_iter}\n[eval]\nn_goals = {n_goals}\nseed = 2024\nevery = 1\n"
        ),
    )
    .unwrap();
    let lines: String = pts
        .iter()
        .enumerate()
        .map(|(i, (m, s))| {
            format!("{{\"iter\": {i}, \"minutes_of_data\": {m}, \"success_rate\": {s}}}\n")
        })
        .collect();
    std::fs::write(d.join("metrics.jsonl"), lines).unwrap();
    d.display().to_string()
}

fn compare(dir: &Path, runs: &[&str], extra: &[&str]) -> (Output, serde_json::Value) {
    let json = dir.join("table.json");
    let _ = std::fs::remove_file(&json);
    let o = Command::new(BIN)
        .arg("compare")
        .args(runs)
        .arg("--out")
        .arg(dir.join("c.png"))
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .unwrap();
    let table = std::fs::read_to_string(&json)
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or(serde_json::Value::Null);
    (o, table)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn the_same_seed_twice_is_refused() {
    let d = tmpdir("seed");
    let a = run(&d, "a", 1, 100, 5, &[(0.2, 0.1), (0.4, 0.2)]);
    let b = run(&d, "b", 1, 100, 5, &[(0.2, 0.3), (0.4, 0.4)]);
    let (o, _) = compare(&d, &[&a, &b], &[]);
    assert!(!o.status.success(), "two runs of seed 1 were averaged");
    let e = stderr(&o);
    assert!(
        e.contains("seed 1") && e.contains(&a) && e.contains(&b),
        "{e}"
    );
    // The same folder given twice too.
    let (o, _) = compare(&d, &[&a, &a], &[]);
    assert!(!o.status.success());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn different_goal_sets_or_schedules_are_split_saying_why() {
    let d = tmpdir("split");
    let a = run(&d, "a", 1, 100, 5, &[(0.2, 0.1), (0.4, 0.2), (0.6, 0.3)]);
    let b = run(&d, "b", 2, 50, 5, &[(0.2, 0.3), (0.4, 0.4), (0.6, 0.5)]);
    let (o, table) = compare(&d, &[&a, &b], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("goal sets differ"), "{e}");
    let t = table.as_array().unwrap();
    assert_eq!(t.len(), 2, "{table}");
    assert!(t.iter().all(|g| g["seeds"] == 1), "{table}");
    // Another evaluation schedule (10 rollouts per iteration: 0.3, 0.6 minutes).
    let c = run(&d, "c", 3, 100, 10, &[(0.3, 0.5), (0.6, 0.6)]);
    let (o, table) = compare(&d, &[&a, &c], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("evaluation schedules differ") && e.contains("warmup.rollouts_per_iter"),
        "{e}"
    );
    let t = table.as_array().unwrap();
    assert_eq!(t.len(), 2, "{table}");
    // Every curve point is at minutes of data its own runs have (no 0.25 = mean of 0.2, 0.3).
    for g in t {
        for p in g["curve"].as_array().unwrap() {
            let m = p[0].as_f64().unwrap();
            assert!(
                [0.2, 0.4, 0.6, 0.3].iter().any(|x| (x - m).abs() < 1e-12),
                "invented point at {m} min: {table}"
            );
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn comparable_seeds_are_averaged_on_the_iterations_all_have() {
    let d = tmpdir("avg");
    let a = run(&d, "a", 1, 100, 5, &[(0.2, 0.1), (0.4, 0.2), (0.6, 0.3)]);
    let b = run(&d, "b", 2, 100, 5, &[(0.2, 0.3), (0.4, 0.4)]);
    let (o, table) = compare(&d, &[&a, &b], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = table.as_array().unwrap();
    assert_eq!(t.len(), 1, "{table}");
    assert_eq!(t[0]["seeds"], 2);
    let curve: Vec<(f64, f64)> = serde_json::from_value(t[0]["curve"].clone()).unwrap();
    assert_eq!(curve.len(), 2, "{curve:?}");
    assert!((curve[1].0 - 0.4).abs() < 1e-12 && (curve[1].1 - 0.3).abs() < 1e-12);
    // The final is at the last common point, and the run's later evaluation is noted.
    assert!((t[0]["final_minutes"].as_f64().unwrap() - 0.4).abs() < 1e-12);
    assert!(stderr(&o).contains("not in the curve"), "{}", stderr(&o));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn by_folder_groups_variants_by_their_parent_folder() {
    let d = tmpdir("folder");
    std::fs::create_dir_all(d.join("x")).unwrap();
    std::fs::create_dir_all(d.join("y")).unwrap();
    let pts = [(0.2, 0.1), (0.4, 0.2)];
    let x1 = run(&d, "x/s1", 1, 100, 5, &pts);
    let x2 = run(&d, "x/s2", 2, 100, 5, &pts);
    let y1 = run(&d, "y/s1", 1, 100, 5, &pts);
    let (o, table) = compare(&d, &[&x1, &x2, &y1], &["--by-folder"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = table.as_array().unwrap();
    let got: Vec<(String, u64)> = t
        .iter()
        .map(|g| {
            (
                g["method"].as_str().unwrap().to_string(),
                g["seeds"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(got, vec![("x".into(), 2), ("y".into(), 1)]);
    std::fs::remove_dir_all(&d).ok();
}
