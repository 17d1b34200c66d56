//! `lcsrl experiment paper --executor slurm` against a real single-node Slurm, started by the
//! project's own script (scripts/slurm.sh start; a failure to start fails the test): a small
//! grid (the cube and a task file, 2 seeds, a transfer method) submitted as array jobs gives
//! the same run folders and report numbers as the local executor; a cell cancelled midway
//! (`scancel`) is reported failed by `experiment status`, and the same command resubmits only
//! what is not done, resumes the cell from its checkpoint, and still gives the same numbers.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcsrl-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The cluster of scripts/slurm.sh for one test: started (or found running) by [`Cluster::up`];
/// on drop, even after a failed assertion, stopped again if this test started it, so that the
/// suite leaves no daemons behind (a cluster that was already running is left running).
struct Cluster {
    conf: String,
    started: bool,
}

impl Cluster {
    fn up() -> Cluster {
        let o = Command::new("bash")
            .arg(repo().join("scripts/slurm.sh"))
            .arg("start")
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "scripts/slurm.sh start failed:\n{}",
            text(&o)
        );
        let out = String::from_utf8_lossy(&o.stdout);
        let conf = out
            .lines()
            .filter_map(|l| {
                l.split_once("export SLURM_CONF=")
                    .map(|x| x.1.trim().to_string())
            })
            .next_back()
            .unwrap_or_else(|| panic!("scripts/slurm.sh start printed no SLURM_CONF: {out}"));
        let started = out.contains("slurm started");
        if !started {
            eprintln!("reusing the running Slurm cluster ({conf}); it is left running");
        }
        Cluster { conf, started }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        if self.started {
            let o = Command::new("bash")
                .arg(repo().join("scripts/slurm.sh"))
                .arg("stop")
                .output();
            match o {
                Ok(o) if o.status.success() => {}
                Ok(o) => eprintln!("scripts/slurm.sh stop failed: {}", text(&o)),
                Err(e) => eprintln!("scripts/slurm.sh stop: {e}"),
            }
        }
    }
}

fn lines(p: &Path) -> usize {
    std::fs::read_to_string(p)
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

/// A cell's metrics.jsonl without its wall-clock fields.
fn metrics(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            let o = v.as_object_mut().unwrap();
            o.remove("wall_s");
            o.remove("iter_wall_s");
            o.remove("cpu_s");
            o.remove("plan_cpu_ms");
            o.remove("env_cpu_ms");
            v
        })
        .collect()
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// A report's summary.json with each cell's measured CPU and planning time removed (checked
/// present and positive first).
fn summary_without_timings(p: &Path) -> serde_json::Value {
    let mut v = json(p);
    for c in v["costs"].as_array_mut().unwrap() {
        let cost = c["cost"].as_object_mut().unwrap();
        for k in ["cpu_s", "plan_ms"] {
            let t = cost.remove(k).and_then(|t| t.as_f64());
            assert!(t.is_some_and(|t| t > 0.0), "{}: {k} missing", p.display());
        }
    }
    v
}

/// The grid's Slurm jobs that are still queued or running.
fn active_jobs(conf: &str, out: &Path) -> Vec<String> {
    let jobs = json(&out.join("slurm/jobs.json"));
    let o = Command::new("squeue")
        .args(["--me", "-h", "-r", "-o", "%i"])
        .env("SLURM_CONF", conf)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let queued: Vec<String> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| l.trim().to_string())
        .collect();
    jobs.as_object()
        .unwrap()
        .values()
        .map(|j| j.as_str().unwrap().to_string())
        .filter(|j| queued.contains(j))
        .collect()
}

fn wait_for_jobs(conf: &str, out: &Path) {
    let start = Instant::now();
    while !active_jobs(conf, out).is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(900),
            "the grid's jobs did not finish in 15 minutes: {:?}",
            active_jobs(conf, out)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

const CELLS: [&str; 6] = [
    "cube/vio/seed1",
    "cube/vio/seed2",
    "kp3000-é漢/vio/seed1",
    "kp3000-é漢/vio/seed2",
    "kp3000-é漢/vio-from-cube/seed1",
    "kp3000-é漢/vio-from-cube/seed2",
];

#[test]
fn a_grid_on_slurm_gives_the_local_numbers_and_a_cancelled_cell_resumes() {
    let cluster = Cluster::up();
    let conf = cluster.conf.clone();
    let d = tmpdir("slurm");
    // vio: 2 random rollouts, then 30 iterations of 2 MPC rollouts (a few seconds a cell).
    let cfg = d.join("cfg");
    std::fs::create_dir_all(&cfg).unwrap();
    std::fs::write(
        cfg.join("vio.toml"),
        "[warmup]\nrandom_rollouts = 2\nrandom_epochs = 20\nrollouts_per_iter = 2\n\
         epochs_per_iter = 5\niterations = 30\n[eval]\nn_goals = 3\nevery = 10\n",
    )
    .unwrap();
    // A task file whose name is not ASCII (its cells' folders and Slurm job names carry it).
    let task_file = d.join("kp3000-é漢.toml");
    std::fs::copy(repo().join("configs/cube-real-kp3000.toml"), &task_file).unwrap();
    let paper = |out: &Path, extra: &[&str]| {
        let mut c = Command::new(BIN);
        c.args([
            "experiment",
            "paper",
            "--seeds",
            "2",
            "--final-goals",
            "3",
            "--tasks",
        ])
        .arg(format!("cube,{}", task_file.display()))
        .args(["--methods", "vio,vio-from-cube", "--config-dir"])
        .arg(&cfg)
        .arg("--out")
        .arg(out)
        .args(extra)
        .env("SLURM_CONF", &conf)
        .current_dir(&d);
        c.output().unwrap()
    };

    // The local executor's numbers.
    let local = d.join("local");
    let o = paper(&local, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));

    // Submitted: one array per (task, method); the transfer waits for the cube array.
    let out = d.join("slurm");
    let o = paper(&out, &["--executor", "slurm", "--sbatch=--time=00:30:00"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("6 submitted now"), "{t}");
    assert!(t.contains("after aftercorr:"), "{t}");
    let jobs = json(&out.join("slurm/jobs.json"));
    let seed1 = jobs["cube/vio/seed1"].as_str().unwrap().to_string();
    assert!(seed1.ends_with("_1"), "{seed1}");

    // Cancel cube/vio/seed1 once it has checkpointed a few iterations.
    let cell1 = out.join("cube/vio/seed1");
    let start = Instant::now();
    while lines(&cell1.join("metrics.jsonl")) < 3 {
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "cube/vio/seed1 did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = Command::new("scancel")
        .arg(&seed1)
        .env("SLURM_CONF", &conf)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    wait_for_jobs(&conf, &out);
    let done_before = lines(&cell1.join("metrics.jsonl"));
    assert!(
        done_before < 31,
        "cube/vio/seed1 finished before the cancel"
    );

    // Status: the cancelled cell and its transfer cell failed, the other four done.
    let status = || {
        let o = Command::new(BIN)
            .args(["experiment", "status"])
            .arg(&out)
            .env("SLURM_CONF", &conf)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        text(&o)
    };
    let t = status();
    assert!(
        t.contains("4 done, 0 trained (not yet evaluated on the final goals), 0 running, 0 pending, 2 failed"),
        "{t}"
    );
    assert!(
        t.contains(&format!("cube/vio/seed1  Slurm job {seed1} ended")),
        "{t}"
    );

    // The same command submits only the two unfinished cells; the cancelled one resumes.
    let o = paper(&out, &["--executor", "slurm", "--sbatch=--time=00:30:00"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("4 done, 0 already queued, 2 submitted now"),
        "{t}"
    );
    wait_for_jobs(&conf, &out);
    let log = std::fs::read_to_string(out.join("experiment.log")).unwrap();
    assert!(log.contains("resume cube/vio/seed1 at iteration"), "{log}");
    let t = status();
    assert!(t.contains("6 done"), "{t}");
    // Each transfer cell started only after its cube cell was done.
    for s in [1, 2] {
        let done = log
            .rfind(&format!("done cube/vio/seed{s} "))
            .unwrap_or_else(|| panic!("{log}"));
        let start = log
            .rfind(&format!("start kp3000-é漢/vio-from-cube/seed{s} from"))
            .unwrap_or_else(|| panic!("{log}"));
        assert!(done < start, "{log}");
    }

    // The same numbers as the local executor's: every cell's metrics and model, the report.
    for c in CELLS {
        assert_eq!(
            metrics(&out.join(c)),
            metrics(&local.join(c)),
            "{c}: metrics differ"
        );
        assert_eq!(
            json(&out.join(c).join("model.json")),
            json(&local.join(c).join("model.json")),
            "{c}: model differs"
        );
    }
    let o = Command::new(BIN)
        .args(["experiment", "report"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    // The same results; the costs' timings are measurements, their parameter counts equal.
    assert_eq!(
        summary_without_timings(&out.join("summary.json")),
        summary_without_timings(&local.join("summary.json"))
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_submission_is_refused_before_sbatch_when_its_options_are_wrong() {
    let d = tmpdir("slurm-bad");
    let run = |extra: &[&str]| {
        let o = Command::new(BIN)
            .args(["experiment", "paper", "--seeds", "1", "--tasks", "cube"])
            .args(["--methods", "vio", "--out"])
            .arg(d.join("g"))
            .args(extra)
            .output()
            .unwrap();
        assert!(!o.status.success());
        text(&o)
    };
    let t = run(&["--executor", "slurm", "--sbatch=--array=1-3"]);
    assert!(t.contains("--array is set by the executor"), "{t}");
    let t = run(&["--executor", "slurm", "--jobs", "2"]);
    assert!(
        t.contains("--jobs is an option of the local executor"),
        "{t}"
    );
    let t = run(&["--sbatch=--partition=x"]);
    assert!(t.contains("options of --executor slurm"), "{t}");
    let t = run(&["--executor", "slurm", "--sbatch-file", "/nonexistent/opts"]);
    assert!(t.contains("/nonexistent/opts"), "{t}");
    assert!(!d.join("g/slurm").exists(), "nothing may be submitted");
}
