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
