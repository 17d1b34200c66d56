//! The files commands write (issue 16, items 1–3), driving the real binary: a run folder has
//! one writer (a kernel lock that names its holder and goes with it), `train` writes only into
//! an empty folder or one of its own runs, and every output is checked writable before the
//! work starts.

use std::fs::{File, TryLockError};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcsrl-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// 2 random rollouts, then `iters` iterations of 2 MPC rollouts; 4 evaluation goals.
fn short_config(dir: &Path, iters: usize) -> PathBuf {
    let p = dir.join(format!("short{iters}.toml"));
    std::fs::write(
        &p,
        format!(
            "task = \"cube\"\n[warmup]\nrandom_rollouts = 2\nrandom_epochs = 20\niterations = {iters}\nrollouts_per_iter = 2\nepochs_per_iter = 5\n[eval]\nn_goals = 4\n"
        ),
    )
    .unwrap();
    p
}

fn train(cfg: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.args(["train", "--seed", "1", "--quiet", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn wait_for(what: &str, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "timed out: {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_second_writer_is_refused_naming_the_holder_and_a_kill_releases_the_lock() {
    let d = tmpdir("lock");
    let cfg = short_config(&d, 40);
    let out = d.join("run");
    let mut a = train(&cfg, &out, &[])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The lock is taken before config.toml is written.
    wait_for("config.toml", || out.join("config.toml").is_file());
    let lock = File::open(out.join("train.lock")).expect("train.lock");
    assert!(
        matches!(lock.try_lock(), Err(TryLockError::WouldBlock)),
        "train.lock is not locked by the running train"
    );
    let record = std::fs::read_to_string(out.join("train.lock")).unwrap();
    assert!(record.contains(&format!("\"pid\":{}", a.id())), "{record}");
    // A second writer, starting afresh or resuming, is refused with the holder's pid.
    for extra in [&[][..], &["--resume"][..]] {
        let o = train(&cfg, &out, extra).output().unwrap();
        let e = stderr(&o);
        assert!(!o.status.success(), "second writer {extra:?} ran");
        assert!(
            e.contains("is in use") && e.contains(&format!("pid {}", a.id())),
            "{extra:?}: {e}"
        );
    }
    assert!(
        a.try_wait().unwrap().is_none(),
        "the first train ended before the test"
    );
    // SIGKILL: the kernel releases the lock with the process.
    a.kill().unwrap();
    a.wait().unwrap();
    lock.try_lock()
        .expect("the lock is free after the holder was killed");
    drop(lock);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn train_writes_only_into_an_empty_folder_or_its_own_run() {
    let d = tmpdir("folders");
    let cfg = short_config(&d, 0);
    // A folder of the user's own is refused, its entries named, nothing written.
    let mine = d.join("mine");
    std::fs::create_dir_all(mine.join("plots")).unwrap();
    std::fs::write(mine.join("metrics.jsonl"), "my own numbers\n").unwrap();
    std::fs::write(mine.join("notes.txt"), "keep\n").unwrap();
    let o = train(&cfg, &mine, &[]).output().unwrap();
    let e = stderr(&o);
    assert!(!o.status.success());
    assert!(
        e.contains("not an lcsrl run")
            && e.contains("metrics.jsonl")
            && e.contains("notes.txt")
            && e.contains("plots/"),
        "{e}"
    );
    assert_eq!(
        std::fs::read_to_string(mine.join("metrics.jsonl")).unwrap(),
        "my own numbers\n"
    );
    assert!(!mine.join("config.toml").exists() && !mine.join("train.lock").exists());
    // A config.toml that lcsrl train did not write does not make a run folder.
    std::fs::copy(&cfg, mine.join("config.toml")).unwrap();
    let e = stderr(&train(&cfg, &mine, &["--resume"]).output().unwrap());
    assert!(e.contains("was not written by lcsrl train"), "{e}");
    // --out naming a file.
    let e = stderr(&train(&cfg, &mine.join("notes.txt"), &[]).output().unwrap());
    assert!(e.contains("is a file, not a folder"), "{e}");

    // An empty folder but for `lcsrl experiment`'s train.log is empty.
    let run = d.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("train.log"), "").unwrap();
    let o = train(&cfg, &run, &[]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    // Our finished run is not started again without --resume, and is left as it was.
    let ckpt = std::fs::read(run.join("checkpoint.json")).unwrap();
    let e = stderr(&train(&cfg, &run, &[]).output().unwrap());
    assert!(
        e.contains("already holds a run") && e.contains("--resume"),
        "{e}"
    );
    assert_eq!(std::fs::read(run.join("checkpoint.json")).unwrap(), ckpt);
    // Our run without a checkpoint (stopped before its first save) starts again.
    std::fs::remove_file(run.join("checkpoint.json")).unwrap();
    std::fs::write(run.join("eval1000.json"), "{}").unwrap();
    let o = train(&cfg, &run, &[]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(run.join("checkpoint.json").is_file());
    assert_eq!(
        std::fs::read_to_string(run.join("eval1000.json")).unwrap(),
        "{}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn every_output_is_checked_writable_before_the_work() {
    let d = tmpdir("writable");
    let file = d.join("file");
    std::fs::write(&file, "").unwrap();
    let model = d.join("model.json");
    learn::config::LcsInit::default()
        .zeros()
        .save(&model)
        .unwrap();
    let s = |p: &Path| p.to_string_lossy().into_owned();
    let bad = s(&file.join("x.json")); // its folder is a file
    let (model, file, folder, png) = (s(&model), s(&file), s(&d), s(&d.join("c.png")));
    let eval = ["eval", "--task", "cube", "--goals", "10", "--model", &model];
    // (command line, the path the error must name, the option it must name)
    let cases: Vec<(Vec<&str>, &str, &str)> = vec![
        ([&eval[..], &["--json", &bad]].concat(), &bad, "--json"),
        (
            [&eval[..], &["--episodes", &folder]].concat(),
            &folder,
            "--episodes",
        ),
        (
            vec!["bench", "env", "--steps", "400", "--json", &bad],
            &bad,
            "--json",
        ),
        (
            vec!["bench", "lcs", "--reps", "3", "--json", &bad],
            &bad,
            "--json",
        ),
        (
            vec!["rollout", "--task", "cube", "--out", &file],
            &file,
            "--out",
        ),
        (vec!["compare", "--out", &bad, &folder], &bad, "--out"),
        (
            vec!["compare", "--out", &png, "--json", &bad, &folder],
            &bad,
            "--json",
        ),
        (
            vec!["train", "--task", "cube", "--quiet", "--out", &file],
            &file,
            "--out",
        ),
    ];
    for (args, path, option) in cases {
        let o = Command::new(BIN).args(&args).output().unwrap();
        let (out, err) = (String::from_utf8_lossy(&o.stdout), stderr(&o));
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(
            err.contains(option) && err.contains(path),
            "{args:?}: the error does not name {option} and {path}: {err}"
        );
        // Nothing was computed: no result printed.
        assert!(
            !out.contains("success") && !out.contains("median") && !out.contains("=="),
            "{args:?} did the work first: {out}"
        );
    }
    assert!(!d.join("c.png").exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_run_keeps_its_task_file_and_evaluates_with_it_after_the_file_changed_or_went() {
    let d = tmpdir("task-copy");
    let task = d.join("light.toml");
    let cube = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../trifinger/tasks/cube.toml"
    ))
    .unwrap();
    std::fs::write(&task, &cube).unwrap();
    let out = d.join("run");
    let o = train(
        &short_config(&d, 1),
        &out,
        &["--task", task.to_str().unwrap()],
    )
    .output()
    .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("task.toml")).unwrap(),
        cube
    );
    // The same 6 goals evaluated from another working directory (the run's task given by the
    // absolute path it was started with): as begun, after an edit, after the file went.
    let eval = |json: &str| {
        let o = Command::new(BIN)
            .current_dir(std::env::temp_dir())
            .args(["eval", "--goals", "6", "--seed", "3", "--model"])
            .arg(out.join("model.json"))
            .arg("--json")
            .arg(d.join(json))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join(json)).unwrap()).unwrap();
        (
            v["success_rate"].clone(),
            v["mean_pos_err"].clone(),
            stderr(&o),
        )
    };
    let (s0, e0, t0) = eval("e0.json");
    assert!(!t0.contains("note:"), "{t0}");
    // A task that is far easier to succeed at: the edit would show in the figures.
    std::fs::write(
        &task,
        cube.replace("success_pos = 0.02", "success_pos = 0.2"),
    )
    .unwrap();
    let (s1, e1, t1) = eval("e1.json");
    assert!(t1.contains("has changed since the run began"), "{t1}");
    assert_eq!((s1, e1), (s0.clone(), e0.clone()));
    std::fs::remove_file(&task).unwrap();
    let (s2, e2, t2) = eval("e2.json");
    assert!(t2.contains("is not found from here"), "{t2}");
    assert_eq!((s2, e2), (s0, e0));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn an_output_onto_an_input_another_output_or_a_runs_file_is_refused_and_nothing_changes() {
    let d = tmpdir("outputs-onto-inputs");
    let out = d.join("run");
    let o = train(&short_config(&d, 1), &out, &[]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let snapshot = |p: &Path| std::fs::read(p).unwrap();
    let files = [
        "model.json",
        "checkpoint.json",
        "config.toml",
        "metrics.jsonl",
    ];
    let before: Vec<Vec<u8>> = files.iter().map(|f| snapshot(&out.join(f))).collect();
    let model = out.join("model.json");
    let m = model.to_str().unwrap();
    let dotted = format!("{}/../run/model.json", out.display());
    let json = d.join("e.json");
    let j = json.to_str().unwrap();
    let ckpt = out.join("checkpoint.json");
    let iter0 = out.join("models/iter_000.json");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["eval", "--model", m, "--json", m],
            "is the --model file",
        ),
        (
            vec!["eval", "--model", m, "--json", &dotted],
            "is the --model file",
        ),
        (
            vec!["eval", "--model", m, "--episodes", m],
            "is the --model file",
        ),
        (
            vec!["eval", "--model", m, "--json", j, "--episodes", j],
            "the same file",
        ),
        (
            vec!["eval", "--model", m, "--json", ckpt.to_str().unwrap()],
            "is a file of the run",
        ),
        (
            vec!["eval", "--model", m, "--json", iter0.to_str().unwrap()],
            "is a file of the run",
        ),
        (
            vec![
                "compare",
                out.to_str().unwrap(),
                "--out",
                ckpt.to_str().unwrap(),
            ],
            "is a file of the run",
        ),
        (
            vec!["compare", out.to_str().unwrap(), "--out", j, "--json", j],
            "the same file",
        ),
    ];
    for (args, want) in cases {
        let o = Command::new(BIN).args(&args).output().unwrap();
        assert!(!o.status.success(), "{args:?}");
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
    let after: Vec<Vec<u8>> = files.iter().map(|f| snapshot(&out.join(f))).collect();
    assert!(before == after, "a run file changed");
    assert!(!json.exists());
    // Into the run folder under a name of its own is fine (as the grid's final_eval.json).
    let o = Command::new(BIN)
        .args(["eval", "--goals", "2", "--model", m, "--json"])
        .arg(out.join("eval2.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn smaller_cases_a_flat_box_a_lost_config_and_a_model_copied_beside_the_run() {
    let d = tmpdir("smaller");
    let out = d.join("run");
    let cfg = short_config(&d, 2);
    // Stopped after its first iteration (the checkpoint of iteration 1 is there).
    let mut child = train(&cfg, &out, &[]).spawn().unwrap();
    wait_for("the first checkpoint", || {
        std::fs::read_to_string(out.join("metrics.jsonl"))
            .map(|t| t.lines().count() >= 1)
            .unwrap_or(false)
            && out.join("checkpoint.json").is_file()
    });
    let _ = child.kill();
    let _ = child.wait();
    // A resume after config.toml was deleted: written again from the checkpoint, and said so.
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    std::fs::remove_file(out.join("config.toml")).unwrap();
    let o = Command::new(BIN)
        .args(["train", "--quiet", "--resume", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("written again from checkpoint.json"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("config.toml")).unwrap(),
        config
    );
    // A bounds file with lo = hi is refused up front.
    let flat = d.join("flat.json");
    std::fs::write(&flat, r#"{"lo": [0,0,0,0,0,0], "hi": [0,0,0,0,0,0.01]}"#).unwrap();
    let o = Command::new(BIN)
        .args(["eval", "--goals", "2", "--model"])
        .arg(out.join("model.json"))
        .arg("--bounds")
        .arg(&flat)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("lo < hi"), "{}", stderr(&o));
    // An older iteration copied beside config.toml is not the latest: policy.json's bounds
    // are not taken for it; a byte-for-byte copy of model.json is the latest.
    let bounds_of = |model: &Path| {
        let j = d.join("e.json");
        let o = Command::new(BIN)
            .args(["eval", "--goals", "2", "--model"])
            .arg(model)
            .arg("--json")
            .arg(&j)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
        v["bounds_from"].as_str().unwrap().to_string()
    };
    let old = out.join("old.json");
    std::fs::copy(out.join("models/iter_000.json"), &old).unwrap();
    let same = out.join("same.json");
    std::fs::copy(out.join("model.json"), &same).unwrap();
    assert!(
        bounds_of(&old).contains("not this model's"),
        "{}",
        bounds_of(&old)
    );
    assert!(
        bounds_of(&same).ends_with("policy.json"),
        "{}",
        bounds_of(&same)
    );
    let _ = std::fs::remove_dir_all(&d);
}
