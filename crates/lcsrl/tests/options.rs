//! The command line's conventions (issue 16, item 7): one way to name a task
//! (`--task NAME|FILE`) in every command, choices as values that `--help` lists and clap
//! checks, and help texts that say what each option takes.

use std::path::PathBuf;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

fn lcsrl(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcsrl-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn every_command_takes_a_task_file_in_task() {
    let d = tmpdir("task-file");
    let cube = stdout(&lcsrl(&["task", "show", "cube"]));
    assert!(cube.contains("name = \"cube\""));
    let file = d.join("my-cube.toml");
    std::fs::write(&file, cube.replace("name = \"cube\"", "name = \"my-cube\"")).unwrap();
    let f = file.to_str().unwrap();
    let out = d.join("r");
    let o = lcsrl(&[
        "rollout",
        "--task",
        f,
        "--policy",
        "random",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let traj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("trajectory.json")).unwrap())
            .unwrap();
    assert_eq!(traj["task"], "my-cube");
    let o = lcsrl(&["bench", "env", "--steps", "200", "--task", f]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("task my-cube"), "{}", stdout(&o));
    // The old second option is gone (no silent precedence of one over the other).
    let o = lcsrl(&["rollout", "--task-file", f, "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--task-file"), "{}", stderr(&o));
    // A missing task file is named.
    let o = lcsrl(&["bench", "env", "--task", "no/such.toml"]);
    assert!(!o.status.success() && stderr(&o).contains("no/such.toml"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn choices_are_listed_and_checked_and_help_says_what_options_take() {
    let top = stdout(&lcsrl(&["--help"]));
    assert!(top.contains("vio, lcs-rl, ppo, pddm"), "{top}");
    assert!(!top.contains("methods: vio)"), "{top}");
    let train = stdout(&lcsrl(&["train", "-h"]));
    assert!(
        train.contains("[possible values: vio, lcs-rl, ppo, pddm]"),
        "{train}"
    );
    assert!(
        train.contains("--task <NAME|FILE>") && train.contains("--out <DIR>"),
        "{train}"
    );
    // A bad choice is a usage error (exit code 2) naming the values, before anything runs.
    let d = tmpdir("choices");
    let out = d.join("never");
    let o = lcsrl(&["train", "--method", "sac", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("lcs-rl"), "{}", stderr(&o));
    assert!(!out.exists());
    let eval = stdout(&lcsrl(&["eval", "-h"]));
    assert!(eval.contains("[possible values: native, ipopt]"), "{eval}");
    assert!(
        eval.contains("--bounds <FILE>") && eval.contains("a JSON file"),
        "{eval}"
    );
    assert!(eval.contains("--task <NAME|FILE>"), "{eval}");
    let o = lcsrl(&["eval", "--model", "m.json", "--solver", "osqp"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let grid = stdout(&lcsrl(&["experiment", "paper", "-h"]));
    assert!(
        grid.contains("lcs-rl-from-cube") && grid.contains("[possible values"),
        "{grid}"
    );
    let o = lcsrl(&[
        "experiment",
        "paper",
        "--seeds",
        "1",
        "--methods",
        "sac",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!out.exists());
    // Seeds out of range are refused by the command line, before anything is written.
    for (args, what) in [
        (
            &["train", "--seed", "9223372036854775808"][..],
            "9223372036854775808",
        ),
        (&["experiment", "paper", "--seeds", "0"][..], "outside"),
        (
            &["experiment", "paper", "--seeds", "5-3"][..],
            "above its last",
        ),
        (&["experiment", "paper", "--seeds", "1-3,2"][..], "twice"),
    ] {
        let mut a: Vec<&str> = args.to_vec();
        a.extend(["--out", out.to_str().unwrap()]);
        let o = lcsrl(&a);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(what), "{args:?}: {}", stderr(&o));
        assert!(!out.exists());
    }
    for cmd in [
        &["rollout", "-h"][..],
        &["bench", "env", "-h"][..],
        &["bench", "pddm", "-h"][..],
    ] {
        let h = stdout(&lcsrl(cmd));
        assert!(h.contains("--task <NAME|FILE>"), "{cmd:?}: {h}");
    }
    std::fs::remove_dir_all(&d).ok();
}
