//! `lcsrl eval` takes the task of the run a model belongs to (issue 16, item 4): a model
//! trained on `cube-real` is evaluated on `cube-real`, a contradicting `--task` is refused,
//! and the JSON records the model, task, goals' seed, bounds and MPC settings.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcsrl-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn eval(model: &Path, extra: &[&str]) -> Output {
    Command::new(BIN)
        .args(["eval", "--goals", "2", "--seed", "3", "--model"])
        .arg(model)
        .args(extra)
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn eval_uses_the_runs_task_and_refuses_another() {
    let d = tmpdir("eval-task");
    let cfg = d.join("cfg.toml");
    std::fs::write(
        &cfg,
        "task = \"cube-real\"\n[warmup]\nrandom_rollouts = 2\nrandom_epochs = 20\niterations = 0\n[mpc]\nhorizon = 4\n[eval]\nn_goals = 2\n",
    )
    .unwrap();
    let run = d.join("run");
    let o = Command::new(BIN)
        .args(["train", "--quiet", "--seed", "1", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    ok(&o);
    let model = run.join("model.json");

    // No --task: the run's, said in the output and recorded in the JSON with the rest.
    let j = d.join("e.json");
    let out = ok(&eval(&model, &["--json", j.to_str().unwrap()]));
    assert!(out.contains("on cube-real"), "{out}");
    assert!(out.contains("the run's task, from"), "{out}");
    let v = json(&j);
    assert_eq!(v["task"], "cube-real");
    assert_eq!(v["task_from"], "run");
    assert_eq!(v["trained_on"], "cube-real");
    assert_eq!(v["other_task"], false);
    assert_eq!(v["model"], model.to_str().unwrap());
    assert_eq!(v["run"], run.to_str().unwrap());
    assert_eq!(v["goals_seed"], 3);
    assert_eq!(v["n_goals"], 2);
    assert_eq!(v["planner"], "lcs-mpc");
    assert_eq!(v["mpc"]["horizon"], 4, "the run's [mpc]");
    assert_eq!(v["mpc"]["solver"], "native");
    let policy: Value = json(&run.join("policy.json"));
    assert_eq!(v["bounds"], policy, "the run's policy.json");
    assert!(v["success_rate"].is_number());
    assert_eq!(v["mpc"]["shrink_horizon"], false);

    // --shrink-horizon: recorded, and said in the output.
    let out = ok(&eval(
        &model,
        &["--shrink-horizon", "--json", j.to_str().unwrap()],
    ));
    assert!(out.contains("shrinking to the episode's end"), "{out}");
    assert_eq!(json(&j)["mpc"]["shrink_horizon"], true);

    // A policy file with learned cost weights (a `ppo.learn_cost` run's policy.json): the MPC
    // plans with them, said in the output and recorded; a negative weight is refused.
    let mut learned = policy.clone();
    learned["plan_cost"] = serde_json::json!({
        "tip_obj": 10.0, "obj_pos": 200.0, "obj_yaw": 3.0, "u": 200.0,
        "final_tip_obj": 6.0, "final_obj_pos": 200.0, "final_obj_yaw": 15.0
    });
    let pf = d.join("learned-policy.json");
    std::fs::write(&pf, learned.to_string()).unwrap();
    let args = [
        "--bounds",
        pf.to_str().unwrap(),
        "--json",
        j.to_str().unwrap(),
    ];
    let out = ok(&eval(&model, &args));
    assert!(
        out.contains("planner cost  stage 10 200 3 200, final 6 200 15"),
        "{out}"
    );
    assert_eq!(json(&j)["mpc"]["plan_cost"]["obj_yaw"], 3.0);
    learned["plan_cost"]["obj_yaw"] = serde_json::json!(-1.0);
    std::fs::write(&pf, learned.to_string()).unwrap();
    let o = eval(&model, &args);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("plan_cost.obj_yaw"),
        "{e}"
    );

    // A contradicting --task is refused before any evaluation.
    let o = eval(&model, &["--task", "cube"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("not the task the model was trained on") && e.contains("cube-real"),
        "{e}"
    );
    assert!(!String::from_utf8_lossy(&o.stdout).contains("success"));

    // The same task named again, or as a copy of its file, is accepted; an iteration's model
    // (in models/) belongs to the run too, with the robot's bounds (policy.json is the latest
    // iteration's).
    let copy = d.join("my-cube-real.toml");
    let show = Command::new(BIN)
        .args(["task", "show", "cube-real"])
        .output()
        .unwrap();
    std::fs::write(&copy, &show.stdout).unwrap();
    let iter_model = run.join("models").join("iter_000.json");
    for task in ["cube-real", copy.to_str().unwrap()] {
        let out = ok(&eval(
            &iter_model,
            &["--task", task, "--json", j.to_str().unwrap()],
        ));
        assert!(out.contains("on cube-real"), "{out}");
        let v = json(&j);
        assert_eq!(
            (v["task"].as_str(), v["task_from"].as_str()),
            (Some("cube-real"), Some("--task"))
        );
        assert_eq!(v["run"], run.to_str().unwrap());
        assert_eq!(v["mpc"]["horizon"], 4);
        assert!(v["bounds_from"].as_str().unwrap().contains("robot"), "{v}");
    }

    // Another task on purpose: --other-task, flagged.
    let out = ok(&eval(
        &model,
        &[
            "--task",
            "cube",
            "--other-task",
            "--json",
            j.to_str().unwrap(),
        ],
    ));
    assert!(out.contains("NOT the run's task"), "{out}");
    let v = json(&j);
    assert_eq!(
        (v["task"].as_str(), v["other_task"].as_bool()),
        (Some("cube"), Some(true))
    );

    // A model outside a run folder needs --task.
    let bare = d.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::copy(&model, bare.join("model.json")).unwrap();
    let o = eval(&bare.join("model.json"), &[]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("lies in no run folder") && e.contains("--task"),
        "{e}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn evaluation_goals_come_from_the_tasks_goal_range() {
    // A task file whose [goal] is a tenth of the paper's: every evaluation goal lies in it.
    let d = tmpdir("eval-goal-range");
    let cube = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../trifinger/tasks/cube.toml"
    ))
    .unwrap();
    let near = cube
        .replace("pos = 0.06", "pos = 0.01")
        .replace("yaw = 0.5", "yaw = 0.05");
    assert_ne!(near, cube);
    let task = d.join("cube-near.toml");
    std::fs::write(&task, near).unwrap();
    let model = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/bench/cube-lcsrl-seed1.model.json"
    ));
    let eps = d.join("eps.jsonl");
    let o = Command::new(BIN)
        .args(["eval", "--goals", "40", "--seed", "3", "--model"])
        .arg(model)
        .args(["--task", task.to_str().unwrap(), "--episodes"])
        .arg(&eps)
        .arg("--json")
        .arg(d.join("e.json"))
        .output()
        .unwrap();
    let out = ok(&o);
    // Where the loop's time went: the planner's and the environment's CPU per step.
    let r = json(&d.join("e.json"));
    for k in ["plan_cpu_ms", "env_cpu_ms"] {
        let v = r[k].as_f64().unwrap();
        assert!(v > 0.0 && v < 1000.0, "{k} = {v}");
    }
    assert!(out.contains("CPU per step  planner"), "{out}");
    let goals: Vec<Vec<f64>> = std::fs::read_to_string(&eps)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap()["goal"].clone())
        .map(|g| serde_json::from_value(g).unwrap())
        .collect();
    assert_eq!(goals.len(), 40);
    for g in &goals {
        assert!(
            g[0].abs() <= 0.01 && g[1].abs() <= 0.01 && g[2].abs() <= 0.05,
            "{g:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// A `--json` evaluation killed part-way resumes from its journal (FILE.partial): the same
/// command evaluates only the goals not journaled, with another thread count, and writes the
/// episodes and figures of an evaluation never killed; the journal goes with the record.
#[test]
fn a_killed_evaluation_resumes_from_its_journal_with_the_same_result() {
    let d = tmpdir("eval-resume");
    let model =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/bench/cube-lcsrl-seed1.model.json");
    let eval = |name: &str, threads: &str| {
        let mut c = Command::new(BIN);
        c.args([
            "eval",
            "--task",
            "cube",
            "--goals",
            "40",
            "--seed",
            "5",
            "--chunk-goals",
            "2",
        ])
        .arg("--model")
        .arg(&model)
        .arg("--json")
        .arg(d.join(format!("{name}.json")))
        .arg("--episodes")
        .arg(d.join(format!("{name}.jsonl")))
        .env("RAYON_NUM_THREADS", threads);
        c
    };
    ok(&eval("whole", "1").output().unwrap());

    let partial = d.join("killed.json.partial");
    let mut child = eval("killed", "2")
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    // Killed once the journal holds its header and two chunks.
    while std::fs::read_to_string(&partial).map_or(0, |t| t.lines().count()) < 3 {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the evaluation ended ({status}) before it could be killed part-way");
        }
        assert!(started.elapsed().as_secs() < 300, "no chunk journaled");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !d.join("killed.json").exists(),
        "a killed evaluation writes no record"
    );

    let out = ok(&eval("killed", "1").output().unwrap());
    assert!(out.contains("resuming after"), "{out}");
    assert!(!partial.exists(), "the journal goes with the record");
    let read = |f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    assert_eq!(
        read("whole.jsonl"),
        read("killed.jsonl"),
        "the same episodes"
    );
    let (a, b) = (json(&d.join("whole.json")), json(&d.join("killed.json")));
    for k in [
        "success_rate",
        "ci95",
        "mean_pos_err",
        "mean_yaw_err",
        "n_goals",
        "mpc_failures",
    ] {
        assert_eq!(a[k], b[k], "{k}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// `lcsrl front`: every point of a grid's models evaluated once (a second run evaluates
/// nothing and rewrites the same table), each point's figures those of `lcsrl eval` with the
/// same budget, the run's own budget taken from its final evaluation, a run still training
/// left out, and the table, JSON and picture written.
#[test]
fn the_front_evaluates_each_point_once_and_agrees_with_eval() {
    let d = tmpdir("front");
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/bench/cube-lcsrl-seed1.model.json");
    for s in [1, 2] {
        let run = d.join(format!("grid/cube/lcs-rl/seed{s}"));
        std::fs::create_dir_all(&run).unwrap();
        std::fs::copy(&fixture, run.join("model.json")).unwrap();
    }
    // Seed 1 is a run (its config.toml: the defaults, H = 5) with its final evaluation.
    let run1 = d.join("grid/cube/lcs-rl/seed1");
    std::fs::write(
        run1.join("config.toml"),
        "task = \"cube\"\nmethod = \"lcs-rl\"\n",
    )
    .unwrap();
    ok(&Command::new(BIN)
        .args([
            "eval", "--goals", "3", "--seed", "100", "--quiet", "--model",
        ])
        .arg(run1.join("model.json"))
        .arg("--json")
        .arg(run1.join("final_eval.json"))
        .output()
        .unwrap());
    // Seed 3 is still training: a real run's checkpoint with more minutes to go.
    let run3 = d.join("grid/cube/lcs-rl/seed3");
    let cfg = d.join("tiny.toml");
    std::fs::write(
        &cfg,
        format!(
            "[warmup]\nrandom_rollouts = 2\nrandom_epochs = 20\nrollouts_per_iter = 2\n\
             epochs_per_iter = 5\niterations = 1\n[ppo]\nrollouts_per_iter = 2\nepochs = 2\n\
             minibatch = 20\nvalue_epochs = 3\nwarmup_minutes = {}\ntotal_minutes = {}\n\
             [eval]\nn_goals = 3\n",
            80.0 / 600.0,
            120.0 / 600.0
        ),
    )
    .unwrap();
    ok(&Command::new(BIN)
        .args([
            "train", "--task", "cube", "--method", "lcs-rl", "--seed", "3", "--quiet",
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&run3)
        .output()
        .unwrap());
    let ckpt = run3.join("checkpoint.json");
    let mut c = json(&ckpt);
    c["cfg"]["ppo"]["total_minutes"] = serde_json::json!(1.0);
    std::fs::write(&ckpt, serde_json::to_string(&c).unwrap()).unwrap();
    let front = |extra: &[&str]| {
        let o = Command::new(BIN)
            .args([
                "front",
                "--tasks",
                "cube",
                "--seeds",
                "1-3",
                "--horizons",
                "2,4,5",
            ])
            .args(["--goals", "3", "--grid"])
            .arg(d.join("grid"))
            .arg("--out")
            .arg(d.join("out"))
            .args(extra)
            .output()
            .unwrap();
        ok(&o)
    };
    let first = front(&[]);
    assert!(first.contains("6 points to evaluate"), "{first}");
    assert!(first.contains("seed3 (still training"), "{first}");
    assert!(!d.join("out/cube/lcs-rl/seed3").exists());
    // Seed 1's H = 5 is its final evaluation; seed 2's (the same model) evaluated agrees.
    assert!(
        first.contains("seed1/H5.json (the run's final_eval.json)"),
        "{first}"
    );
    assert_eq!(
        json(&d.join("out/cube/lcs-rl/seed1/H5.json")),
        json(&run1.join("final_eval.json"))
    );
    for k in ["success_rate", "mean_pos_err", "mean_yaw_err"] {
        assert_eq!(
            json(&d.join("out/cube/lcs-rl/seed1/H5.json"))[k],
            json(&d.join("out/cube/lcs-rl/seed2/H5.json"))[k],
            "{k}"
        );
    }
    let point = d.join("out/cube/lcs-rl/seed2/H4.json");
    let table = json(&d.join("out/front.json"));
    let second = front(&[]);
    assert!(second.contains("0 points to evaluate"), "{second}");
    assert_eq!(json(&d.join("out/front.json")), table);
    assert!(d.join("out/front-cube.png").is_file() && d.join("out/front.md").is_file());
    let rows = table.as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for r in rows {
        assert_eq!(r["seeds"], 2);
        // The two seeds are the same model: the interval is a point.
        assert_eq!(r["success_ci95"], 0.0);
        assert!(r["plan_cpu_ms_median"].as_f64().unwrap() > 0.0);
    }
    // H = 4 as `lcsrl eval --horizon 4` gives it.
    let e = d.join("e.json");
    ok(&Command::new(BIN)
        .args([
            "eval",
            "--task",
            "cube",
            "--goals",
            "3",
            "--seed",
            "100",
            "--horizon",
            "4",
        ])
        .arg("--model")
        .arg(&fixture)
        .arg("--json")
        .arg(&e)
        .output()
        .unwrap());
    for k in ["success_rate", "mean_pos_err", "mean_yaw_err"] {
        assert_eq!(json(&point)[k], json(&e)[k], "{k}");
    }
    assert_eq!(rows[1]["success_mean"], json(&e)["success_rate"]);
    // A grid that does not exist is named.
    let o = Command::new(BIN)
        .args(["front", "--grid", "no/such/grid", "--out"])
        .arg(d.join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such/grid"));
    std::fs::remove_dir_all(&d).ok();
}
