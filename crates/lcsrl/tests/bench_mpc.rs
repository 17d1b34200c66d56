//! `lcsrl bench mpc` on its learned-model fixtures (issue 15): every model gets a row per
//! solver configuration, the states are re-solved without failure, the reference row's
//! objective excess is zero, and the JSON holds what the table shows.

use std::process::Command;

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

#[test]
fn learned_model_rows_for_every_fixture_and_solver() {
    let dir = std::env::temp_dir().join(format!("lcsrl-test-benchmpc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("bench.json");
    let out = Command::new(BIN)
        .env("RAYON_NUM_THREADS", "1")
        .args([
            "bench",
            "mpc",
            "--no-synthetic",
            "--no-ipopt",
            "--loop-episodes",
            "1",
            "--success-goals",
            "2",
            "--repeat",
            "2",
            "--mu-warm",
            "0.01",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["learned"]["rows"].as_array().unwrap();
    // 3 fixtures × (default, path 0.1, τw 0.01)
    assert_eq!(rows.len(), 9);
    assert!(v["synthetic"].is_null());
    for r in rows {
        assert!(r["solves"].as_u64().unwrap() >= 15, "{r}");
        assert_eq!(r["failures"], 0, "{r}");
        assert!(r["median_ms"].as_f64().unwrap() > 0.0);
        assert!(r["iterations_median"].as_f64().unwrap() >= 1.0);
        let s = r["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&s));
    }
    // Without IPOPT the first row is the objective's reference.
    assert_eq!(v["learned"]["config"]["reference"], 0);
    for r in rows.iter().step_by(3) {
        assert_eq!(r["objective_excess_median"].as_f64().unwrap(), 0.0);
    }
    let vjp = v["learned"]["vjp"].as_array().unwrap();
    assert_eq!(vjp.len(), 3);
    assert!(vjp
        .iter()
        .all(|x| x["failures"] == 0 && x["count"].as_u64().unwrap() > 0));
    let _ = std::fs::remove_dir_all(&dir);
}
