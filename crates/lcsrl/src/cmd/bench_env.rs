//! `lcsrl bench env`: wall time of one control step of the TriFinger environment (50 OSC
//! substeps of MuJoCo), single thread, random actions.

use crate::{errln, outln};
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde::Serialize;
use trifinger::Env;

use lcs::io::write_atomic;

use super::rollout::{PolicyKind, Scripted};
use super::train::load_task;
use crate::files::check_writable_file;
use learn::stats::percentile;

#[derive(Args, Debug)]
pub struct EnvArgs {
    /// Task: a built-in name (`lcsrl task list`) or a task TOML file.
    #[arg(long, default_value = "cube", value_name = "NAME|FILE")]
    pub task: String,
    /// Control steps to time (whole episodes; at least 200).
    #[arg(long, default_value_t = 1000, value_name = "N", value_parser = crate::opts::count(1, crate::opts::MAX_COUNT))]
    pub steps: usize,
    /// Seed of the episodes' resets and goals (and of the random policy).
    #[arg(long, default_value_t = 0, value_name = "SEED")]
    pub seed: u64,
    /// Actions: random (few contacts) or push (the scripted pushing policy, in contact).
    #[arg(long, value_enum, default_value = "push")]
    pub policy: PolicyKind,
    /// Write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Also measure the machine's own two-core ceiling: rounds of the same episodes stepped
    /// by one thread, then by two threads at once (independent environments, no
    /// synchronisation), interleaved; reports the median throughput ratio (0: skip).
    #[arg(long, default_value_t = 0, value_name = "ROUNDS", value_parser = crate::opts::count(0, 1000))]
    pub scaling_rounds: usize,
}

#[derive(Serialize)]
struct EnvBench {
    task: String,
    policy: String,
    steps: usize,
    substeps_per_step: usize,
    median_ms: f64,
    p90_ms: f64,
    mean_ms: f64,
    min_ms: f64,
    max_ms: f64,
    reset_median_ms: f64,
    substeps_per_s: f64,
    /// `--scaling-rounds`: steps per second of one thread and of two threads at once, per
    /// round, and the median of their ratios.
    scaling: Option<Scaling>,
}

#[derive(Serialize)]
struct Scaling {
    episodes_per_thread: usize,
    steps_per_s_1: Vec<f64>,
    steps_per_s_2: Vec<f64>,
    median_ratio: f64,
}

/// Steps `episodes` whole episodes (seeds from `seed`) on a fresh environment; the steps.
fn episodes(
    task: &trifinger::Task,
    a: &EnvArgs,
    seed: u64,
    episodes: usize,
) -> anyhow::Result<usize> {
    let mut env = Env::new(task)?;
    let mut policy = Scripted::new(a.policy, task, seed);
    let mut n = 0;
    for e in 0..episodes as u64 {
        let mut x = env.reset(seed.wrapping_add(e), None);
        policy.reset();
        for _ in 0..task.episode_len {
            x = env.step(&policy.act(&x, &env.goal()))?.state;
            n += 1;
        }
    }
    Ok(n)
}

/// The two-core ceiling of any two-worker vector environment on this machine: per round,
/// the same work on one thread, then twice that work on two threads at once.
fn scaling(task: &trifinger::Task, a: &EnvArgs) -> anyhow::Result<Scaling> {
    let per = a.steps.div_ceil(task.episode_len).max(1);
    let (mut one, mut two) = (vec![], vec![]);
    for r in 0..a.scaling_rounds as u64 {
        let seed = a.seed.wrapping_add(10_000 * (r + 1));
        let t0 = Instant::now();
        let n = episodes(task, a, seed, per)?;
        one.push(n as f64 / t0.elapsed().as_secs_f64());
        let t0 = Instant::now();
        let n = std::thread::scope(|sc| -> anyhow::Result<usize> {
            let hs: Vec<_> = (0..2u64)
                .map(|i| sc.spawn(move || episodes(task, a, seed.wrapping_add(1_000 * i), per)))
                .collect();
            let mut n = 0;
            for h in hs {
                n += h
                    .join()
                    .map_err(|_| anyhow::anyhow!("a stepping thread panicked"))??;
            }
            Ok(n)
        })?;
        two.push(n as f64 / t0.elapsed().as_secs_f64());
        errln!(
            "  round {}: {:.0} steps/s on 1 thread, {:.0} on 2",
            r + 1,
            one[r as usize],
            two[r as usize]
        );
    }
    let mut ratios: Vec<f64> = one.iter().zip(&two).map(|(a, b)| b / a).collect();
    ratios.sort_by(f64::total_cmp);
    Ok(Scaling {
        episodes_per_thread: per,
        median_ratio: percentile(&ratios, 50.0),
        steps_per_s_1: one,
        steps_per_s_2: two,
    })
}

pub fn run(a: EnvArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.steps >= 200,
        "--steps must be at least 200 (got {})",
        a.steps
    );
    let task = load_task(&a.task)?;
    if let Some(p) = &a.json {
        check_writable_file(p, "--json")?;
    }
    let mut env = Env::new(&task)?;
    let mut policy = Scripted::new(a.policy, &task, a.seed);
    let mut step_ms = Vec::with_capacity(a.steps);
    let mut reset_ms = vec![];
    let mut episode = 0u64;
    // Warm-up episode (not timed).
    env.reset(a.seed.wrapping_add(1_000_000), None);
    policy.reset();
    for _ in 0..task.episode_len {
        env.step(&policy.act(&env.state(), &env.goal()))?;
    }
    while step_ms.len() < a.steps {
        let t0 = Instant::now();
        let mut x = env.reset(a.seed.wrapping_add(episode), None);
        policy.reset();
        reset_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        episode += 1;
        for _ in 0..task.episode_len {
            let u = policy.act(&x, &env.goal());
            let t0 = Instant::now();
            let r = env.step(&u)?;
            step_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            x = r.state;
        }
    }
    let mean = step_ms.iter().sum::<f64>() / step_ms.len() as f64;
    step_ms.sort_by(f64::total_cmp);
    reset_ms.sort_by(f64::total_cmp);
    let b = EnvBench {
        task: task.name.clone(),
        policy: format!("{:?}", a.policy).to_lowercase(),
        steps: step_ms.len(),
        substeps_per_step: task.physics.substeps,
        median_ms: percentile(&step_ms, 50.0),
        p90_ms: percentile(&step_ms, 90.0),
        mean_ms: mean,
        min_ms: step_ms[0],
        max_ms: *step_ms.last().unwrap(),
        reset_median_ms: percentile(&reset_ms, 50.0),
        substeps_per_s: task.physics.substeps as f64 / (mean * 1e-3),
        scaling: if a.scaling_rounds > 0 {
            Some(scaling(&task, &a)?)
        } else {
            None
        },
    };
    outln!(
        "bench env: task {}, policy {}, {} control steps of {} OSC substeps, one thread",
        b.task,
        b.policy,
        b.steps,
        b.substeps_per_step
    );
    outln!("{:<22} {:>10}", "quantity", "value");
    outln!("{:<22} {:>10.3}", "median ms / step", b.median_ms);
    outln!("{:<22} {:>10.3}", "p90 ms / step", b.p90_ms);
    outln!("{:<22} {:>10.3}", "mean ms / step", b.mean_ms);
    outln!("{:<22} {:>10.3}", "min ms / step", b.min_ms);
    outln!("{:<22} {:>10.3}", "max ms / step", b.max_ms);
    outln!("{:<22} {:>10.3}", "median ms / reset", b.reset_median_ms);
    outln!("{:<22} {:>10.0}", "substeps / s", b.substeps_per_s);
    if let Some(sc) = &b.scaling {
        let med = |v: &[f64]| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            percentile(&v, 50.0)
        };
        outln!(
            "two-core ceiling, {} rounds of {} episodes per thread:",
            sc.steps_per_s_1.len(),
            sc.episodes_per_thread
        );
        outln!(
            "{:<22} {:>10.0}",
            "steps / s, 1 thread",
            med(&sc.steps_per_s_1)
        );
        outln!(
            "{:<22} {:>10.0}",
            "steps / s, 2 threads",
            med(&sc.steps_per_s_2)
        );
        outln!("{:<22} {:>9.2}x", "median ratio", sc.median_ratio);
    }
    if let Some(path) = &a.json {
        write_atomic(path, serde_json::to_string_pretty(&b)?.as_bytes())?;
        outln!("wrote {}", path.display());
    }
    Ok(())
}
