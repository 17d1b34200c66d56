//! End-to-end tests of `lcsrl train` and `lcsrl eval` on the real task (MuJoCo, the native
//! MPC, the violation-loss trainer): determinism by seed, resume after a kill, config errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

/// A short schedule: 2 random rollouts, then `iters` iterations of 2 MPC rollouts.
fn short_config(dir: &Path, iters: usize) -> PathBuf {
    let p = dir.join("short.toml");
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        &p,
        format!(
            "task = \"cube\"\n[warmup]\nrandom_rollouts = 2\nrandom_epochs = 40\niterations = {iters}\nrollouts_per_iter = 2\nepochs_per_iter = 5\n[eval]\nn_goals = 6\n"
        ),
    )
    .unwrap();
    p
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcsrl-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn train(cfg: &Path, out: &Path, seed: u64, extra: &[&str]) -> std::process::Output {
    Command::new(BIN)
        .args(["train", "--seed", &seed.to_string(), "--quiet", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("lcsrl runs")
}

/// metrics.jsonl without the wall-clock field.
fn metrics(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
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

/// `lcsrl eval` of a model file on `goals` cube goals of goal seed `seed`; its JSON output.
fn eval_json(model: &Path, goals: usize, seed: u64, json: &Path) -> serde_json::Value {
    let o = Command::new(BIN)
        .args(["eval", "--task", "cube", "--goals", &goals.to_string()])
        .args(["--seed", &seed.to_string(), "--model"])
        .arg(model)
        .arg("--json")
        .arg(json)
        .output()
        .expect("lcsrl runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

#[test]
fn same_seed_same_metrics_and_outputs_exist() {
    let d = tmpdir("det");
    let cfg = short_config(&d, 2);
    let (a, b) = (d.join("a"), d.join("b"));
    for out in [&a, &b] {
        let o = train(&cfg, out, 11, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (ma, mb) = (metrics(&a), metrics(&b));
    assert_eq!(ma.len(), 3);
    assert_eq!(ma, mb);
    for f in [
        "config.toml",
        "metrics.jsonl",
        "model.json",
        "models/iter_002.json",
        "curve.png",
        "policy.json",
    ] {
        assert!(a.join(f).is_file(), "{f} missing");
    }
    for key in [
        "iter",
        "env_steps",
        "minutes_of_data",
        "success_rate",
        "mean_pos_err",
        "mean_yaw_err",
        "train_loss",
        "mpc_failures",
    ] {
        assert!(ma[2].get(key).is_some(), "metrics lack {key}");
    }
    assert_eq!(ma[2]["env_steps"], 2 * 20 + 2 * 2 * 20);
    // A different seed gives a different run.
    let c = d.join("c");
    assert!(train(&cfg, &c, 12, &[]).status.success());
    assert_ne!(metrics(&c), ma);
    // The model evaluates from the command line.
    let r = eval_json(&a.join("model.json"), 6, 3, &d.join("eval.json"));
    for key in [
        "success_rate",
        "ci95",
        "mean_pos_err",
        "mean_yaw_err",
        "n_goals",
    ] {
        assert!(r.get(key).is_some(), "eval json lacks {key}");
    }
    assert_eq!(r["n_goals"], 6);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn resume_after_kill_gives_the_uninterrupted_result() {
    let d = tmpdir("resume");
    let cfg = short_config(&d, 5);
    let full = d.join("full");
    assert!(train(&cfg, &full, 5, &[]).status.success());

    let cut = d.join("cut");
    let mut child = Command::new(BIN)
        .args(["train", "--seed", "5", "--quiet", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&cut)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill once two iterations are checkpointed (or the run finished first).
    let start = Instant::now();
    loop {
        let n = std::fs::read_to_string(cut.join("metrics.jsonl"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if n >= 2 || start.elapsed() > Duration::from_secs(300) {
            break;
        }
        if let Ok(Some(_)) = child.try_wait() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    let done = std::fs::read_to_string(cut.join("metrics.jsonl"))
        .map(|t| t.lines().count())
        .unwrap_or(0);
    assert!(
        done < 6,
        "the run finished ({done} iterations) before it could be killed"
    );
    // A fresh start into the same folder is refused; --resume continues.
    let o = train(&cfg, &cut, 5, &[]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
    // A flag that differs from the run's own is refused; the run's own seed is no change.
    let resume = |extra: &[&str]| {
        Command::new(BIN)
            .args(["train", "--quiet", "--resume", "--out"])
            .arg(&cut)
            .args(extra)
            .output()
            .unwrap()
    };
    let o = resume(&["--seed", "6"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("differs from the run's own"));
    let o = resume(&["--seed", "5"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(metrics(&cut), metrics(&full));
    assert_eq!(
        std::fs::read_to_string(cut.join("model.json")).unwrap(),
        std::fs::read_to_string(full.join("model.json")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn malformed_config_names_the_key() {
    let d = tmpdir("badcfg");
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("bad.toml");
    std::fs::write(&p, "[warmup]\nrolouts_per_iter = 3\n").unwrap();
    let o = train(&p, &d.join("out"), 1, &[]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("rolouts_per_iter"), "{e}");
    std::fs::write(&p, "[mpc]\nhorizon = -1\n").unwrap();
    let o = train(&p, &d.join("out"), 1, &[]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("horizon"));
    let o = Command::new(BIN)
        .args(["train", "--task", "pyramid", "--quiet", "--out"])
        .arg(d.join("o2"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("pyramid"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_pddm_run_trains_and_its_ensemble_evaluates_to_the_runs_own_figures() {
    let d = tmpdir("pddm-eval");
    std::fs::create_dir_all(&d).unwrap();
    let cfg = d.join("pddm.toml");
    std::fs::write(
        &cfg,
        "task = \"cube\"\nmethod = \"pddm\"\n[warmup]\nrandom_rollouts = 2\niterations = 1\nrollouts_per_iter = 2\n[eval]\nn_goals = 4\nseed = 77\n[pddm]\nepochs = 2\nsamples = 40\nhidden = [16, 16]\n",
    )
    .unwrap();
    let out = d.join("run");
    let o = train(&cfg, &out, 5, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let last = metrics(&out).pop().unwrap();
    // `lcsrl eval` on the run's ensemble (its config.toml beside it) and the run's goal set
    // repeats the run's last evaluation exactly.
    let ensemble = out.join("ensemble.safetensors");
    let r = eval_json(&ensemble, 4, 77, &d.join("eval.json"));
    for key in ["success_rate", "mean_pos_err", "mean_yaw_err"] {
        assert_eq!(
            r[key], last[key],
            "{key}: eval {} vs run {}",
            r[key], last[key]
        );
    }
    // MPPI's samples: the run's own (40) repeat it; fewer plan the same goals otherwise
    // (seeded alike, a different number of candidates); `--samples` is refused for an LCS
    // model.
    let with = |n: &str, json: &str| {
        let o = Command::new(BIN)
            .args([
                "eval",
                "--goals",
                "4",
                "--seed",
                "77",
                "--samples",
                n,
                "--model",
            ])
            .arg(&ensemble)
            .arg("--json")
            .arg(d.join(json))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join(json)).unwrap()).unwrap();
        v
    };
    let own = with("40", "own.json");
    assert_eq!(own["mean_pos_err"], last["mean_pos_err"]);
    let few = with("3", "few.json");
    assert_ne!(few["mean_pos_err"], last["mean_pos_err"]);
    let o = Command::new(BIN)
        .args(["eval", "--goals", "1", "--samples", "3", "--model"])
        .arg(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("fixtures/bench/cube-lcsrl-seed1.model.json"),
        )
        .args(["--task", "cube"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--samples is MPPI's"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // LCS-only options are refused for an ensemble.
    let o = Command::new(BIN)
        .args(["eval", "--goals", "1", "--solver", "ipopt", "--model"])
        .arg(&ensemble)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("apply to LCS models"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::remove_dir_all(&d).ok();
}

/// Kills `lcsrl train` (SIGKILL) at `cuts` moments of its run and resumes it each time until
/// it is done; returns the number of kills that hit a live process.
fn train_with_kills(cfg: &Path, out: &Path, seed: u64, cuts: &[Duration]) -> usize {
    let mut hits = 0;
    let mut first = true;
    for &at in cuts {
        let mut c = Command::new(BIN);
        c.args(["train", "--seed", &seed.to_string(), "--quiet", "--config"])
            .arg(cfg)
            .arg("--out")
            .arg(out);
        if !first {
            c.arg("--resume");
        }
        if common::kill_after(&mut c, at) {
            hits += 1;
        }
        // A kill before the first checkpoint leaves nothing to resume: start again.
        first = !out.join("checkpoint.json").is_file();
    }
    let mut extra = vec![];
    if !first {
        extra.push("--resume");
    }
    let o = train(cfg, out, seed, &extra);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    hits
}

#[test]
fn kills_at_random_moments_resume_to_the_uninterrupted_numbers() {
    // vio and lcs-rl (warm-up, hand-over, PPO), each killed at moments drawn from a seeded
    // generator over its uninterrupted wall time: mid-fit, mid-rollout, mid-write.
    let d = tmpdir("random-kills");
    let vio = short_config(&d.join("vio"), 4);
    let rl = d.join("rl.toml");
    std::fs::write(
        &rl,
        format!(
            "task = \"cube\"\nmethod = \"lcs-rl\"\n[warmup]\nrandom_rollouts = 2\nrandom_epochs = 20\n\
             rollouts_per_iter = 2\nepochs_per_iter = 5\niterations = 2\n[ppo]\nrollouts_per_iter = 2\n\
             epochs = 2\nminibatch = 20\nvalue_epochs = 3\nwarmup_minutes = {}\ntotal_minutes = {}\n\
             [eval]\nn_goals = 3\n",
            80.0 / 600.0,
            200.0 / 600.0
        ),
    )
    .unwrap();
    let mut uniform = common::uniform(0x9e37_79b9_7f4a_7c15);
    for (name, cfg) in [("vio", &vio), ("lcs-rl", &rl)] {
        let full = d.join(format!("{name}-full"));
        let t = Instant::now();
        let o = train(cfg, &full, 4, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let wall = t.elapsed();
        let cuts: Vec<Duration> = (0..4)
            .map(|_| wall.mul_f64(0.1 + 0.8 * uniform()))
            .collect();
        let cut = common::until_a_kill_hits(&cuts, name, |k, moments| {
            let cut = d.join(format!("{name}-cut{k}"));
            (train_with_kills(cfg, &cut, 4, moments) >= 1).then_some(cut)
        });
        assert_eq!(metrics(&cut), metrics(&full), "{name}");
        for f in ["model.json", "policy.json"] {
            assert_eq!(
                std::fs::read(cut.join(f)).ok(),
                std::fs::read(full.join(f)).ok(),
                "{name}: {f}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}
