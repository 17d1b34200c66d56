//! Every method's metrics, bit for bit, against a reference (issue 17: refactors keep every
//! number). `tests/reference/METHOD.toml` is a short run's configuration (seed 3 on `cube`)
//! and `METHOD.jsonl` its metrics.jsonl without the wall times, as written by `lcsrl train
//! --task cube --config tests/reference/METHOD.toml --seed 3` at commit 2885702 (before the
//! runs took their clock from the task); `lcs-rl-mirror` (the mirrored warm-up, LCS-RL's
//! default on the cube since issue 14's sixth round) and `lcs-rl-tied` (Θ tied to the reflection,
//! the default since the seventh) were written when those defaults were made, `lcs-rl-active-set`
//! (the MPC's input bounds by the active set first, with its backoff; issue 15) when that
//! option was. A
//! change that is meant to change the numbers
//! rewrites them: `LCSRL_BLESS=1 cargo test --release -p learn --test reference_metrics`, and
//! says so in its commit.

use std::path::PathBuf;

use learn::run::Run;
use learn::TrainConfig;

fn reference(method: &str) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/reference");
    let mut cfg = TrainConfig::from_file(&dir.join(format!("{method}.toml"))).unwrap();
    cfg.task = "cube".into();
    cfg.seed = 3;
    let task = trifinger::Task::builtin("cube").unwrap();
    let mut run = Run::new(cfg, &task).unwrap();
    let mut lines = Vec::new();
    while !run.is_done() {
        let m = run.step(&task).unwrap();
        let mut v = serde_json::to_value(&m).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("wall_s");
        o.remove("iter_wall_s");
        o.remove("cpu_s");
        o.remove("plan_cpu_ms");
        o.remove("env_cpu_ms");
        lines.push(v);
    }
    let path = dir.join(format!("{method}.jsonl"));
    if std::env::var_os("LCSRL_BLESS").is_some() {
        let text: Vec<String> = lines.iter().map(|v| v.to_string()).collect();
        std::fs::write(&path, text.join("\n") + "\n").unwrap();
        return;
    }
    let want: Vec<serde_json::Value> = std::fs::read_to_string(&path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), want.len(), "{method}: iterations");
    for (k, (got, want)) in lines.iter().zip(&want).enumerate() {
        assert_eq!(
            got,
            want,
            "{method}: iteration {k} differs from {}",
            path.display()
        );
    }
}

#[test]
fn violation_loss_metrics_equal_the_reference() {
    reference("vio");
}

#[test]
fn lcs_rl_metrics_equal_the_reference() {
    reference("lcs-rl");
}

#[test]
fn lcs_rl_metrics_with_the_mirrored_warm_up_equal_the_reference() {
    reference("lcs-rl-mirror");
}

#[test]
fn lcs_rl_metrics_with_the_tied_model_equal_the_reference() {
    reference("lcs-rl-tied");
}

#[test]
fn lcs_rl_metrics_with_the_active_set_mpc_equal_the_reference() {
    reference("lcs-rl-active-set");
}

#[test]
fn ppo_only_metrics_equal_the_reference() {
    reference("ppo");
}

#[test]
fn pddm_metrics_equal_the_reference() {
    reference("pddm");
}
