//! `lcsrl rollout` end to end: the files it writes and their keys and shapes.

use std::process::Command;

#[test]
fn rollout_writes_trajectory_json_and_gif() {
    let out = std::env::temp_dir().join(format!("lcsrl-rollout-{}", std::process::id()));
    for policy in ["push", "random"] {
        let status = Command::new(env!("CARGO_BIN_EXE_lcsrl"))
            .args([
                "rollout", "--task", "cube", "--policy", policy, "--seed", "7", "--out",
            ])
            .arg(&out)
            .status()
            .unwrap();
        assert!(status.success(), "{policy}");
        let text = std::fs::read_to_string(out.join("trajectory.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["task"], "cube");
        assert_eq!(v["seed"], 7);
        assert_eq!(v["goal"].as_array().unwrap().len(), 3);
        let states = v["states"].as_array().unwrap();
        let actions = v["actions"].as_array().unwrap();
        assert_eq!(states.len(), 21);
        assert!(states.iter().all(|s| s.as_array().unwrap().len() == 9));
        assert_eq!(actions.len(), 20);
        assert!(actions.iter().all(|a| a.as_array().unwrap().len() == 6));
        assert!(v["success"].is_boolean());
        assert!(v["final_pos_err"].as_f64().unwrap() >= 0.0);
        assert!(v["final_yaw_err"].as_f64().unwrap() >= 0.0);
        let gif = std::fs::read(out.join("rollout.gif")).unwrap();
        assert_eq!(&gif[..6], b"GIF89a");
    }
    // Errors name the problem.
    let o = Command::new(env!("CARGO_BIN_EXE_lcsrl"))
        .args(["rollout", "--task", "pyramid", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown task 'pyramid'"));
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn bench_env_writes_median_and_p90() {
    let json = std::env::temp_dir().join(format!("lcsrl-bench-env-{}.json", std::process::id()));
    let o = Command::new(env!("CARGO_BIN_EXE_lcsrl"))
        .args(["bench", "env", "--steps", "200", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("median ms / step"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["steps"], 200);
    let (median, p90) = (
        v["median_ms"].as_f64().unwrap(),
        v["p90_ms"].as_f64().unwrap(),
    );
    assert!(median > 0.0 && p90 >= median, "{v}");
    assert!(
        v["scaling"].is_null(),
        "no --scaling-rounds, no scaling: {v}"
    );
    // --scaling-rounds: per round the throughput of one thread and of two at once.
    let o = Command::new(env!("CARGO_BIN_EXE_lcsrl"))
        .args([
            "bench",
            "env",
            "--steps",
            "200",
            "--scaling-rounds",
            "1",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let sc = &v["scaling"];
    assert_eq!(sc["episodes_per_thread"], 10, "{v}");
    let (one, two) = (
        sc["steps_per_s_1"][0].as_f64().unwrap(),
        sc["steps_per_s_2"][0].as_f64().unwrap(),
    );
    let ratio = sc["median_ratio"].as_f64().unwrap();
    assert!(
        one > 0.0 && two > 0.0 && (ratio - two / one).abs() < 1e-12,
        "{v}"
    );
    std::fs::remove_file(&json).ok();
    // Fewer than 200 steps is refused with a message naming the option.
    let o = Command::new(env!("CARGO_BIN_EXE_lcsrl"))
        .args(["bench", "env", "--steps", "10"])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--steps"));
}
