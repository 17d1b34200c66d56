//! Reference values for the Python package's tests, computed by the library crates directly
//! (no Python): reads a JSON request on stdin, prints a JSON answer on stdout.
//!
//! Request: `{"model": <model.json text>, "x": [[..]], "u": [[..]], "x_next": [[..]],
//! "xi": f, "gamma": f, "task": "cube", "horizon": H, "lo": [6], "hi": [6],
//! "states": [[9]], "goals": [[3]], "w": [6]}`.
//! Answer: the violation loss and dL/dΘ over the transitions, the LCS prediction (x', λ) of
//! each (x, u), and for each (state, goal) a cold LCS-MPC solve (first action, iterations)
//! with wᵀdu₀/dΘ, wᵀdu₀/dx₀ and wᵀdu₀/dx_ref; then the same states solved in order,
//! warm-started (`warm_u0`).

use std::io::Read;

use learn::config::MpcSettings;
use learn::policy::{Bounds, MpcPolicy};
use nalgebra::DVector;
use serde_json::{json, Value};

fn rows(v: &Value, key: &str) -> Vec<Vec<f64>> {
    serde_json::from_value(v[key].clone()).unwrap_or_else(|e| panic!("{key}: {e}"))
}

fn main() -> anyhow::Result<()> {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text)?;
    let req: Value = serde_json::from_str(&text)?;
    let params = lcs::LcsParams::from_json(req["model"].as_str().expect("model text"))?;
    let lcs_model = params.to_lcs();
    let (x, u, xn) = (rows(&req, "x"), rows(&req, "u"), rows(&req, "x_next"));
    let mut data = lcs::Dataset::empty(x[0].len(), u[0].len());
    for k in 0..x.len() {
        data.push(&x[k], &u[k], &xn[k])?;
    }
    let cfg = lcs::VioConfig {
        xi: req["xi"].as_f64().expect("xi"),
        gamma: req["gamma"].as_f64().expect("gamma"),
        ..Default::default()
    };
    let (loss, grad) = lcs::violation_loss_and_grad(&params, &data, &cfg)?;
    let mut pred_x = vec![];
    let mut pred_lam = vec![];
    for k in 0..x.len() {
        let (a, b) = lcs_model.predict(
            &DVector::from_column_slice(&x[k]),
            &DVector::from_column_slice(&u[k]),
        )?;
        pred_x.push(a.as_slice().to_vec());
        pred_lam.push(b.as_slice().to_vec());
    }

    let task = trifinger::Task::builtin(req["task"].as_str().expect("task"))?;
    let settings = MpcSettings {
        horizon: req["horizon"].as_u64().expect("horizon") as usize,
        ..MpcSettings::default()
    };
    let bounds = Bounds {
        lo: serde_json::from_value(req["lo"].clone())?,
        hi: serde_json::from_value(req["hi"].clone())?,
    };
    let w = DVector::from_vec(serde_json::from_value::<Vec<f64>>(req["w"].clone())?);
    let (states, goals) = (rows(&req, "states"), rows(&req, "goals"));
    let mut policy = MpcPolicy::new(lcs_model.clone(), &task.cost, &settings, &bounds)?;
    let mut cold = vec![];
    for (s, g) in states.iter().zip(&goals) {
        let goal = trifinger::Goal {
            pos: [g[0], g[1]],
            yaw: g[2],
        };
        policy.reset();
        let sol = policy.solve(s, &goal)?;
        let (gt, gx, gref) = mpc::vjp_theta_x0(policy.problem(), &sol, &params, &w)?;
        cold.push(json!({
            "u0": sol.u[0].as_slice(),
            "iterations": sol.iterations,
            "objective": sol.objective,
            "vjp_theta": gt,
            "vjp_x": gx.as_slice(),
            "vjp_x_ref": gref.as_slice(),
        }));
    }
    policy.reset();
    let mut warm = vec![];
    for (s, g) in states.iter().zip(&goals) {
        let goal = trifinger::Goal {
            pos: [g[0], g[1]],
            yaw: g[2],
        };
        warm.push(policy.solve(s, &goal)?.u[0].as_slice().to_vec());
    }
    let out = json!({
        "loss": loss,
        "grad": grad,
        "pred_x": pred_x,
        "pred_lam": pred_lam,
        "cold": cold,
        "warm_u0": warm,
    });
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}
