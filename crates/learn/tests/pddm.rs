//! PDDM (docs/reference.md §8): the ensemble learns a smooth system, filtered MPPI with the true dynamics
//! reaches a goal, and a tiny training run is deterministic and resumable.

use learn::run::Checkpoint;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use learn::config::{Method, TrainConfig};
use learn::pddm::ensemble::Sample;
use learn::pddm::{BatchDynamics, Ensemble, FitSettings, Mppi, MppiSettings, Objective, PddmRun};

/// x' = x + 0.1·[sin(2 x1) + u0, cos(x0)·u1 − 0.5 x1].
fn smooth_step(x: &[f64], u: &[f64]) -> Vec<f64> {
    vec![
        x[0] + 0.1 * ((2.0 * x[1]).sin() + u[0]),
        x[1] + 0.1 * (x[0].cos() * u[1] - 0.5 * x[1]),
    ]
}

#[test]
fn ensemble_learns_a_smooth_system_on_held_out_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut draw = |n: usize| -> Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> {
        (0..n)
            .map(|_| {
                let x: Vec<f64> = (0..2).map(|_| rng.random_range(-1.5..1.5)).collect();
                let u: Vec<f64> = (0..2).map(|_| rng.random_range(-1.0..1.0)).collect();
                let xn = smooth_step(&x, &u);
                (x, u, xn)
            })
            .collect()
    };
    let train = draw(3000);
    let test = draw(500);
    let samples: Vec<Sample<'_>> = train
        .iter()
        .map(|(x, u, xn)| Sample { x, u, x_next: xn })
        .collect();
    let mut ens = Ensemble::new(2, 2, &[64, 64], 2, 11);
    let untrained = ens.clone();
    let loss = ens
        .fit(
            &samples,
            FitSettings {
                lr: 1e-3,
                batch: 128,
                epochs: 60,
            },
            3,
        )
        .unwrap();
    assert!(loss < 0.01, "training MSE (normalised) {loss}");
    // Held-out error of Δx relative to Δx's spread, for both forward backends.
    let xs: Vec<f64> = test.iter().flat_map(|t| t.0.clone()).collect();
    let us: Vec<f64> = test.iter().flat_map(|t| t.1.clone()).collect();
    let rel_err = |e: &Ensemble, candle: bool| -> f64 {
        let pred = e.predict(&xs, &us, test.len(), candle);
        let mut worst: f64 = 0.0;
        for p in &pred {
            let (mut se, mut var) = (0.0, 0.0);
            for (r, (x, _, xn)) in test.iter().enumerate() {
                for i in 0..2 {
                    let dx = xn[i] - x[i];
                    se += (p[r * 2 + i] - xn[i]).powi(2);
                    var += dx * dx;
                }
            }
            worst = worst.max((se / var).sqrt());
        }
        worst
    };
    let before = rel_err(&untrained, false);
    let after_rust = rel_err(&ens, false);
    let after_candle = rel_err(&ens, true);
    assert!(before > 0.5, "untrained relative error {before}");
    assert!(
        after_rust < 0.1,
        "held-out relative error of Δx {after_rust}"
    );
    assert!(
        (after_rust - after_candle).abs() < 1e-4,
        "{after_rust} vs {after_candle}"
    );
}

/// A 2-D point mass: x = [p, v], u = acceleration, dt = 0.1.
struct PointMass;

impl BatchDynamics for PointMass {
    fn n_models(&self) -> usize {
        1
    }
    fn nx(&self) -> usize {
        4
    }
    fn nu(&self) -> usize {
        2
    }
    fn predict(&self, xs: &[&[f64]], u: &[f64], n: usize) -> Vec<Vec<f64>> {
        let dt = 0.1;
        let x = xs[0];
        let mut out = vec![0.0; n * 4];
        for r in 0..n {
            let (p, v, a) = (&x[r * 4..r * 4 + 2], &x[r * 4 + 2..r * 4 + 4], &u[r * 2..]);
            for i in 0..2 {
                out[r * 4 + 2 + i] = v[i] + dt * a[i];
                out[r * 4 + i] = p[i] + dt * out[r * 4 + 2 + i];
            }
        }
        vec![out]
    }
}

struct ReachGoal([f64; 2]);

impl Objective for ReachGoal {
    fn reward(&self, x: &[f64], u: &[f64]) -> f64 {
        -((x[0] - self.0[0]).powi(2) + (x[1] - self.0[1]).powi(2))
            - 0.01 * (u[0] * u[0] + u[1] * u[1])
    }
    fn terminal(&self, x: &[f64]) -> f64 {
        -10.0 * ((x[0] - self.0[0]).powi(2) + (x[1] - self.0[1]).powi(2))
            - (x[2] * x[2] + x[3] * x[3])
    }
}

#[test]
fn mppi_with_the_true_dynamics_reaches_the_goal() {
    let goal: [f64; 2] = [0.6, -0.4];
    let mut planner = Mppi::new(MppiSettings::default(), 2, 2.0);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut x = vec![0.0; 4];
    let d0 = (goal[0].powi(2) + goal[1].powi(2)).sqrt();
    for _ in 0..50 {
        let u = planner.act(&PointMass, &ReachGoal(goal), &x, &mut rng);
        assert!(
            u.iter().all(|v| v.abs() <= 2.0),
            "action {u:?} beyond the bound"
        );
        x = PointMass.predict(&[&x], &u, 1).remove(0);
    }
    let d = ((x[0] - goal[0]).powi(2) + (x[1] - goal[1]).powi(2)).sqrt();
    let speed = (x[2] * x[2] + x[3] * x[3]).sqrt();
    assert!(d < 0.05 * d0, "distance to goal {d} (from {d0})");
    assert!(speed < 0.2, "still moving at {speed}");
    assert_eq!(planner.degenerate, 0);
}

fn tiny() -> TrainConfig {
    let mut c = TrainConfig {
        method: Method::Pddm,
        seed: 3,
        ..TrainConfig::default()
    };
    c.warmup.random_rollouts = 2;
    c.warmup.rollouts_per_iter = 2;
    c.warmup.iterations = 2;
    c.eval.n_goals = 3;
    c.pddm.hidden = vec![32, 32];
    c.pddm.epochs = 3;
    c.pddm.samples = 40;
    c.pddm.horizon = 3;
    c
}

fn strip_wall(run: &PddmRun) -> Vec<String> {
    run.metrics
        .iter()
        .map(|m| {
            let mut m = m.clone();
            m.wall_s = 0.0;
            m.iter_wall_s = 0.0;
            m.cpu_s = None;
            m.plan_cpu_ms = None;
            m.env_cpu_ms = None;
            serde_json::to_string(&m).unwrap()
        })
        .collect()
}

#[test]
fn tiny_run_is_deterministic_and_resumes_identically() {
    let task = trifinger::Task::builtin("cube").unwrap();
    let mut a = PddmRun::new(tiny(), &cube()).unwrap();
    while !a.is_done() {
        a.step(&task).unwrap();
    }
    assert_eq!(a.env_steps, 6 * task.episode_len);
    assert!(a.metrics.iter().all(|m| m.success_rate.is_some()));
    // Same seed, interrupted after every iteration and restored from the checkpoint.
    let mut b = PddmRun::new(tiny(), &cube()).unwrap();
    while !b.is_done() {
        b.step(&task).unwrap();
        b = PddmRun::from_checkpoint(&b.to_checkpoint()).unwrap();
    }
    assert_eq!(strip_wall(&a), strip_wall(&b));
    assert_eq!(a.ensemble, b.ensemble);
    // Another seed gives other numbers.
    let mut cfg = tiny();
    cfg.seed = 4;
    cfg.warmup.iterations = 0;
    let mut c = PddmRun::new(cfg, &cube()).unwrap();
    c.step(&task).unwrap();
    assert_ne!(
        a.ensemble.members[0].weights[0],
        c.ensemble.members[0].weights[0]
    );
}

#[test]
fn bad_settings_and_checkpoints_are_named() {
    let e = TrainConfig::from_toml_str("method = \"pddm\"\n[pddm]\nforward = \"gpu\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("pddm.forward"), "{e}");
    let e = TrainConfig::from_toml_str("[pddm]\nsampels = 3\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("sampels"), "{e}");
    let e = PddmRun::from_checkpoint("{nope").unwrap_err().to_string();
    assert!(e.contains("malformed checkpoint"), "{e}");
    let run = PddmRun::new(tiny(), &cube()).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&run.to_checkpoint()).unwrap();
    v["ensemble"]["members"][0]["biases"][0] = serde_json::json!([1.0]);
    let e = PddmRun::from_checkpoint(&v.to_string())
        .unwrap_err()
        .to_string();
    assert!(e.contains("member 0"), "{e}");
    let e = PddmRun::new(TrainConfig::default(), &cube())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not pddm"), "{e}");
}

#[test]
fn the_planner_scores_by_the_tasks_reward() {
    use learn::pddm::TaskObjective;
    let task = trifinger::Task::builtin("cube").unwrap();
    let mut env = trifinger::Env::new(&task).unwrap();
    let x0 = env.reset(9, None);
    let obj = TaskObjective {
        weights: task.cost.clone(),
        goal: env.goal(),
    };
    let u = [0.01, -0.005, 0.0, 0.015, -0.01, 0.002];
    let step = env.step(&u).unwrap();
    // eq. 14 before the last step: r = −C(x, u).
    assert!((obj.reward(&x0, &u) - step.reward).abs() < 1e-12);
    let cf = trifinger::final_cost(&task.cost, &step.state, &env.goal());
    assert_eq!(obj.terminal(&step.state), -cf);
}

#[test]
fn the_ensemble_file_round_trips_and_bad_files_are_named() {
    let dir = std::env::temp_dir().join(format!("lcsrl-ens-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A fitted ensemble (non-trivial normalisation), saved and read back exactly.
    let mut e = Ensemble::new(2, 2, &[7, 5], 2, 11);
    let data: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> = (0..40)
        .map(|k| {
            let x = vec![k as f64 * 0.1, 1.0 - k as f64 * 0.05];
            let u = vec![(k % 3) as f64, -0.5];
            let xn = smooth_step(&x, &u);
            (x, u, xn)
        })
        .collect();
    let samples: Vec<Sample> = data
        .iter()
        .map(|(x, u, xn)| Sample { x, u, x_next: xn })
        .collect();
    e.fit(
        &samples,
        FitSettings {
            lr: 1e-3,
            batch: 16,
            epochs: 2,
        },
        3,
    )
    .unwrap();
    let path = dir.join("ensemble.safetensors");
    e.save_safetensors(&path).unwrap();
    let back = Ensemble::load_safetensors(&path).unwrap();
    assert_eq!(back, e);
    // Missing, garbage and wrong-shaped files name the problem.
    let err = Ensemble::load_safetensors(&dir.join("none.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("no such file"), "{err}");
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"not tensors").unwrap();
    let err = Ensemble::load_safetensors(&junk).unwrap_err().to_string();
    assert!(err.contains("not a safetensors file"), "{err}");
    let mut wrong = e.clone();
    wrong.norm.u.mean.push(0.0);
    wrong.norm.u.std.push(1.0);
    wrong
        .save_safetensors(&dir.join("wrong.safetensors"))
        .unwrap();
    let err = Ensemble::load_safetensors(&dir.join("wrong.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("member 0 maps"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

fn cube() -> trifinger::Task {
    trifinger::Task::builtin("cube").unwrap()
}
