//! End-to-end test of `lcsrl experiment` on the real task (MuJoCo, the native MPC, the real
//! trainers, tiny schedules): a grid of 2 methods on the cube runs in parallel and writes its
//! report; a cell killed mid-run is reported as failed without stopping the other, and the
//! rerun resumes it and skips the finished one; a transfer cell starts from the cube's model;
//! `experiment report` regenerates the report alone.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime};

mod common;

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcsrl-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Tiny configurations: vio (2 random rollouts, then 8 iterations of 2 MPC rollouts) and
/// lcs-rl (80 warm-up steps, then 2 PPO iterations); 3 evaluation goals.
fn tiny_configs(d: &Path) -> PathBuf {
    let c = d.join("cfg");
    std::fs::create_dir_all(&c).unwrap();
    let warm =
        "random_rollouts = 2\nrandom_epochs = 20\nrollouts_per_iter = 2\nepochs_per_iter = 5\n";
    std::fs::write(
        c.join("vio.toml"),
        format!("[warmup]\n{warm}iterations = 8\n[eval]\nn_goals = 3\n"),
    )
    .unwrap();
    std::fs::write(
        c.join("lcs-rl.toml"),
        format!(
            "[warmup]\n{warm}iterations = 1\n[ppo]\nrollouts_per_iter = 2\nepochs = 2\nminibatch = 20\n\
             value_epochs = 3\nwarmup_minutes = {}\ntotal_minutes = {}\n[eval]\nn_goals = 3\n",
            80.0 / 600.0,
            160.0 / 600.0
        ),
    )
    .unwrap();
    c
}

fn experiment(cfg: &Path, out: &Path, tasks: &str, methods: &str) -> Command {
    experiment_seeds(cfg, out, tasks, methods, "1")
}

fn experiment_seeds(cfg: &Path, out: &Path, tasks: &str, methods: &str, seeds: &str) -> Command {
    let mut c = Command::new(BIN);
    c.args([
        "experiment",
        "paper",
        "--seeds",
        seeds,
        "--jobs",
        "2",
        "--final-goals",
        "3",
    ])
    .args(["--tasks", tasks, "--methods", methods, "--config-dir"])
    .arg(cfg)
    .arg("--out")
    .arg(out);
    c
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn mtime(p: &Path) -> SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

fn lines(p: &Path) -> usize {
    std::fs::read_to_string(p)
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

#[test]
fn grid_runs_in_parallel_resumes_a_killed_cell_skips_finished_ones_and_reports() {
    let d = tmpdir("experiment");
    let cfg = tiny_configs(&d);
    let out = d.join("grid");
    let vio = out.join("cube/vio/seed1");
    let rl = out.join("cube/lcs-rl/seed1");

    // First run: kill the vio cell's trainer once it has checkpointed 2 iterations.
    let child = experiment(&cfg, &out, "cube", "vio,lcs-rl")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let killed = loop {
        let pid = std::fs::read_to_string(vio.join("running.pid")).ok();
        if let (Some(pid), true) = (pid, lines(&vio.join("metrics.jsonl")) >= 2) {
            let k = Command::new("kill")
                .args(["-9", pid.trim()])
                .status()
                .unwrap();
            break k.success();
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the vio cell did not start"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(killed);
    let o = child.wait_with_output().unwrap();
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("FAILED cube/vio/seed1"), "{t}");
    assert!(t.contains("done cube/lcs-rl/seed1"), "{t}");
    assert!(
        lines(&vio.join("metrics.jsonl")) < 9,
        "vio finished before the kill"
    );
    // The report holds the finished cell and names the unfinished one; the finished cell's
    // final model was evaluated on the grid's final goals once trained.
    let table = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(table.contains("| LCS-RL |"), "{table}");
    assert!(t.contains("evaluated cube/lcs-rl/seed1"), "{t}");
    let fe: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rl.join("final_eval.json")).unwrap())
            .unwrap();
    assert_eq!(fe["n_goals"], 3);
    assert_eq!(fe["goals_seed"], 100);
    assert!(
        table.contains("## Table I: final models on 3 goals"),
        "{table}"
    );
    assert!(table.contains("| cube | LCS-RL | 1 | "), "{table}");
    assert!(!vio.join("final_eval.json").exists());
    assert!(table.contains("unfinished): cube/vio/seed1"), "{table}");

    // Second run: lcs-rl is skipped (its files untouched), vio resumes from its checkpoint.
    let rl_mtime = mtime(&rl.join("metrics.jsonl"));
    let first_vio_line = std::fs::read_to_string(vio.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_string();
    let o = experiment(&cfg, &out, "cube", "vio,lcs-rl")
        .output()
        .unwrap();
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("skip cube/lcs-rl/seed1 (finished)"), "{t}");
    assert!(t.contains("resume cube/vio/seed1 at iteration"), "{t}");
    assert!(
        t.contains("1 trained now, 1 already finished, 0 failed"),
        "{t}"
    );
    assert_eq!(mtime(&rl.join("metrics.jsonl")), rl_mtime);
    let m = std::fs::read_to_string(vio.join("metrics.jsonl")).unwrap();
    assert_eq!(m.lines().count(), 9);
    assert_eq!(m.lines().next().unwrap(), first_vio_line, "vio restarted");
    assert!(t.contains("evaluated cube/vio/seed1"), "{t}");
    assert!(vio.join("final_eval.json").is_file());
    for f in [
        "table1.md",
        "summary.json",
        "curves-cube.png",
        "experiment.log",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let table = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(table.contains("| L_vio only | peak 55"), "{table}");
    assert!(!table.contains("unfinished"), "{table}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["curves"].as_array().unwrap().len(), 2);
    let finals = summary["final"].as_array().unwrap();
    assert_eq!(finals.len(), 2, "{summary}");
    for f in finals {
        let s = f["seeds"][0][1].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&s) && f["worst"] == f["mean"], "{f}");
    }
    // What each method cost: Θ's entries, the run's CPU and the planner's per step, read from
    // the cells' own files (a killed and resumed cell's CPU summed over its processes).
    assert!(table.contains("## What each method costs"), "{table}");
    let costs = summary["costs"].as_array().unwrap();
    assert_eq!(costs.len(), 2, "{summary}");
    for c in costs {
        let model = lcs::model::LcsParams::load(&out.join(format!(
            "cube/{}/seed1/model.json",
            c["method"].as_str().unwrap()
        )))
        .unwrap();
        assert_eq!(c["cost"]["params"], model.n_params(), "{c}");
        let cpu = c["cost"]["cpu_s"].as_f64().unwrap();
        let plan = c["cost"]["plan_ms"].as_f64().unwrap();
        assert!(cpu > 0.0 && plan > 0.0 && plan < 1e3 * cpu, "{c}");
        assert!(
            table.contains(&format!(
                "| {} | 1 | {} | ",
                if c["method"] == "vio" {
                    "L_vio only"
                } else {
                    "LCS-RL"
                },
                model.n_params()
            )),
            "{table}"
        );
    }
    for g in summary["curves"].as_array().unwrap() {
        assert_eq!(g["seeds"], 1);
        let (p, f) = (
            g["peak_mean"].as_f64().unwrap(),
            g["final_mean"].as_f64().unwrap(),
        );
        assert!((0.0..=1.0).contains(&f) && p >= f, "{g}");
    }

    // Transfer: cube-real's vio starts from the cube's vio model (the cube cell is skipped).
    let o = experiment(&cfg, &out, "cube-real", "vio-from-cube")
        .output()
        .unwrap();
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("skip cube/vio/seed1"), "{t}");
    assert!(
        t.contains("start cube-real/vio-from-cube/seed1 from")
            && t.contains("cube/vio/seed1/model.json"),
        "{t}"
    );
    assert!(out.join("transfer-cube-real.png").is_file());
    let table = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(table.contains("## Fig. 4"), "{table}");

    // A changed configuration does not pass for the finished cell made with the old one.
    let lcsrl_cfg = cfg.join("lcs-rl.toml");
    let changed = std::fs::read_to_string(&lcsrl_cfg)
        .unwrap()
        .replace("n_goals = 3", "n_goals = 4");
    std::fs::write(&lcsrl_cfg, changed).unwrap();
    let o = experiment(&cfg, &out, "cube", "lcs-rl").output().unwrap();
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("another configuration"), "{t}");
    assert_eq!(mtime(&rl.join("metrics.jsonl")), rl_mtime);

    // The report alone; it evaluates a finished cell whose evaluation is missing or is of
    // another model (the digest), and keeps one that is current.
    for f in ["table1.md", "curves-cube.png", "transfer-cube-real.png"] {
        std::fs::remove_file(out.join(f)).unwrap();
    }
    let fe_path = rl.join("final_eval.json");
    let stale = std::fs::read_to_string(&fe_path)
        .unwrap()
        .replace(fe["model_digest"].as_str().unwrap(), "0000000000000000");
    std::fs::write(&fe_path, stale).unwrap();
    std::fs::remove_file(vio.join("final_eval.json")).unwrap();
    let xfer = out.join("cube-real/vio-from-cube/seed1/final_eval.json");
    let xfer_mtime = mtime(&xfer);
    let o = Command::new(BIN)
        .args(["experiment", "report"])
        .arg(&out)
        .output()
        .unwrap();
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("evaluating 2 finished cell(s)"), "{t}");
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&fe_path).unwrap()).unwrap();
    assert_eq!(again["model_digest"], fe["model_digest"]);
    assert_eq!(
        again["success_rate"], fe["success_rate"],
        "not the same numbers"
    );
    assert!(vio.join("final_eval.json").is_file());
    assert_eq!(mtime(&xfer), xfer_mtime);
    for f in ["table1.md", "curves-cube.png", "transfer-cube-real.png"] {
        assert!(out.join(f).is_file(), "{f} not regenerated");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn unknown_task_or_method_fails_before_anything_runs() {
    let d = tmpdir("experiment-bad");
    let cfg = tiny_configs(&d);
    let o = experiment(&cfg, &d.join("g"), "pyramid", "vio")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(text(&o).contains("pyramid"), "{}", text(&o));
    let o = experiment(&cfg, &d.join("g"), "cube", "sac")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(text(&o).contains("sac"), "{}", text(&o));
    assert!(!d.join("g/cube").exists());
    // A --config-dir that is not there is an error, not the built-in configurations.
    let o = experiment(&d.join("no-such-dir"), &d.join("g"), "cube", "vio")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        text(&o).contains("no-such-dir: no such folder"),
        "{}",
        text(&o)
    );
    assert!(!d.join("g/cube").exists());
    // A task file's stem names folders and Slurm jobs: a name that would run a command, leave
    // --out or share a built-in's folders is refused before anything is written.
    let cube = std::fs::read_to_string("../trifinger/tasks/cube.toml").unwrap();
    for name in ["$(touch pwned).toml", "...toml", "cube.toml", "a b.toml"] {
        let f = d.join(name);
        std::fs::write(&f, &cube).unwrap();
        let g = d.join("h");
        let o = experiment(&cfg, &g, f.to_str().unwrap(), "lcs-rl-from-cube")
            .output()
            .unwrap();
        assert!(!o.status.success(), "{name}");
        assert!(text(&o).contains("rename the file"), "{name}: {}", text(&o));
        let written: Vec<_> = std::fs::read_dir(&g)
            .map(|r| r.collect())
            .unwrap_or_default();
        assert!(written.is_empty(), "{name}: {written:?}");
        assert!(!d.join("pwned").exists() && !Path::new("pwned").exists());
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_second_experiment_into_a_folder_extends_its_grid_and_one_running_refuses_another() {
    let d = tmpdir("experiment-two");
    let cfg = tiny_configs(&d);
    let out = d.join("g");
    let o = experiment(&cfg, &out, "cube", "vio").output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    // Seed 2 of the same cell into the same folder: grid.json keeps seed 1 beside it.
    let o = experiment_seeds(&cfg, &out, "cube", "vio", "2")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let grid: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("grid.json")).unwrap()).unwrap();
    let seeds: Vec<u64> = grid.iter().map(|c| c["seed"].as_u64().unwrap()).collect();
    assert_eq!(seeds, [1, 2]);
    let o = Command::new(BIN)
        .args(["experiment", "status"])
        .arg(&out)
        .output()
        .unwrap();
    let t = text(&o);
    assert!(t.contains("2 total: 2 done, 0 trained"), "{t}");
    // A cell trained but not evaluated on the final goals is "trained", not "done".
    let fe = out.join("cube/vio/seed2/final_eval.json");
    let kept = std::fs::read(&fe).unwrap();
    std::fs::remove_file(&fe).unwrap();
    let o = Command::new(BIN)
        .args(["experiment", "status"])
        .arg(&out)
        .output()
        .unwrap();
    let t = text(&o);
    assert!(t.contains("2 total: 1 done, 1 trained"), "{t}");
    assert!(t.contains("trained         cube/vio/seed2"), "{t}");
    std::fs::write(&fe, kept).unwrap();
    // The same cell with another configuration is refused, naming both.
    let other = d.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::copy(cfg.join("vio.toml"), other.join("vio.toml")).unwrap();
    let o = experiment(&other, &out, "cube", "vio").output().unwrap();
    assert!(!o.status.success());
    assert!(
        text(&o).contains("cell cube/vio/seed1 is already in this experiment"),
        "{}",
        text(&o)
    );
    // While another experiment holds the folder, a second one is refused before it runs.
    let lock = std::fs::OpenOptions::new()
        .write(true)
        .open(out.join("experiment.lock"))
        .unwrap();
    lock.try_lock().unwrap();
    let o = experiment_seeds(&cfg, &out, "cube", "vio", "3")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(text(&o).contains("is in use"), "{}", text(&o));
    assert!(!out.join("cube/vio/seed3").exists());
    drop(lock);
    let _ = std::fs::remove_dir_all(&d);
}

/// metrics.jsonl without what varies between runs (wall and CPU times).
fn stable_metrics(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            let o = v.as_object_mut().unwrap();
            for k in [
                "wall_s",
                "iter_wall_s",
                "cpu_s",
                "plan_cpu_ms",
                "env_cpu_ms",
            ] {
                o.remove(k);
            }
            v
        })
        .collect()
}

#[test]
fn an_experiment_killed_at_random_moments_resumes_to_the_uninterrupted_numbers() {
    // The whole experiment process killed with -9 (its cells' trainers die with it), at
    // moments drawn from a seeded generator over the uninterrupted wall time; the same command
    // then resumes to the same metrics, models and final evaluations.
    let d = tmpdir("experiment-kills");
    let cfg = tiny_configs(&d);
    let full = d.join("full");
    let t = Instant::now();
    let o = experiment_seeds(&cfg, &full, "cube", "vio,lcs-rl", "1-2")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let wall = t.elapsed();
    let mut uniform = common::uniform(0x2545_f491_4f6c_dd1d);
    let cuts: Vec<Duration> = (0..3)
        .map(|_| wall.mul_f64(0.15 + 0.7 * uniform()))
        .collect();
    let cut = common::until_a_kill_hits(&cuts, "experiment", |k, moments| {
        let cut = d.join(format!("cut{k}"));
        let mut hits = 0;
        for &at in moments {
            let mut c = experiment_seeds(&cfg, &cut, "cube", "vio,lcs-rl", "1-2");
            hits += usize::from(common::kill_after(&mut c, at));
        }
        (hits >= 1).then_some(cut)
    });
    let o = experiment_seeds(&cfg, &cut, "cube", "vio,lcs-rl", "1-2")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    for cell in [
        "cube/vio/seed1",
        "cube/vio/seed2",
        "cube/lcs-rl/seed1",
        "cube/lcs-rl/seed2",
    ] {
        let (a, b) = (full.join(cell), cut.join(cell));
        assert_eq!(
            stable_metrics(&b.join("metrics.jsonl")),
            stable_metrics(&a.join("metrics.jsonl")),
            "{cell}"
        );
        assert_eq!(
            std::fs::read(b.join("model.json")).unwrap(),
            std::fs::read(a.join("model.json")).unwrap(),
            "{cell}"
        );
        let fe = |p: &Path| {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(p.join("final_eval.json")).unwrap())
                    .unwrap();
            (v["success_rate"].clone(), v["mean_pos_err"].clone())
        };
        assert_eq!(fe(&b), fe(&a), "{cell}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
