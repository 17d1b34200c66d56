//! `lcsrl rollout`: one episode of a scripted policy on a TriFinger task; writes
//! `DIR/trajectory.json` and the top-down animation `DIR/rollout.gif`.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use serde::Serialize;
use trifinger::policy::{PushPolicy, RandomPolicy};
use trifinger::render::{write_gif, Frame};
use trifinger::{Env, Goal, Task};

use lcs::io::write_atomic;

use super::train::load_task;
use crate::files::check_writable_dir;
use crate::outln;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PolicyKind {
    /// Uniform random actions in ±action_bound.
    Random,
    /// Scripted: one fingertip goes around the object and pushes it toward the goal.
    Push,
}

/// A scripted policy of either kind.
pub enum Scripted {
    Random(Box<RandomPolicy>),
    Push(PushPolicy),
}

impl Scripted {
    pub fn new(kind: PolicyKind, task: &Task, seed: u64) -> Scripted {
        match kind {
            PolicyKind::Random => Scripted::Random(Box::new(RandomPolicy::new(task, seed))),
            PolicyKind::Push => Scripted::Push(PushPolicy::new(task)),
        }
    }

    /// Call at each reset.
    pub fn reset(&mut self) {
        if let Scripted::Push(p) = self {
            p.reset();
        }
    }

    pub fn act(&mut self, x: &[f64; 9], goal: &Goal) -> [f64; 6] {
        match self {
            Scripted::Random(p) => p.act(x),
            Scripted::Push(p) => p.act(x, goal),
        }
    }
}

#[derive(Args, Debug)]
pub struct RolloutArgs {
    /// Task: a built-in name (`lcsrl task list`: cube, cube-real, cube-jp and the YCB
    /// objects) or a task TOML file (`lcsrl task show cube > my.toml`).
    #[arg(long, default_value = "cube", value_name = "NAME|FILE")]
    pub task: String,
    /// The scripted policy.
    #[arg(long, value_enum, default_value = "push")]
    pub policy: PolicyKind,
    /// Seed of the reset noise, the goal (unless --goal) and the random policy.
    #[arg(long, default_value_t = 7, value_name = "SEED")]
    pub seed: u64,
    /// Goal pose "x,y,yaw" (m, m, rad); sampled from the seed by default (eq. 11).
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,YAW")]
    pub goal: Option<String>,
    /// Output folder (created if missing): trajectory.json and rollout.gif.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Milliseconds per animation frame.
    #[arg(long, default_value_t = 200, value_name = "MS", value_parser = crate::opts::frame_ms())]
    pub frame_ms: u32,
}

#[derive(Serialize)]
struct Trajectory {
    task: String,
    policy: String,
    seed: u64,
    goal: [f64; 3],
    states: Vec<[f64; 9]>,
    actions: Vec<[f64; 6]>,
    rewards: Vec<f64>,
    success: bool,
    final_pos_err: f64,
    final_yaw_err: f64,
    total_reward: f64,
}

fn parse_goal(s: &str) -> anyhow::Result<Goal> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--goal '{s}' must be three numbers x,y,yaw"))?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        bail!("--goal '{s}' must be three finite numbers x,y,yaw");
    }
    Ok(Goal {
        pos: [v[0], v[1]],
        yaw: v[2],
    })
}

pub fn run(a: RolloutArgs) -> anyhow::Result<()> {
    let task = load_task(&a.task)?;
    let goal = a.goal.as_deref().map(parse_goal).transpose()?;
    check_writable_dir(&a.out, "--out")?;
    let mut env = Env::new(&task)?;
    let mut x = env.reset(a.seed, goal);
    let goal = env.goal();
    let mut policy = Scripted::new(a.policy, &task, a.seed);
    let mut states = vec![x];
    let mut actions = vec![];
    let mut rewards = vec![];
    let mut frames = vec![Frame::from_env(&env)];
    let mut last = None;
    for _ in 0..task.episode_len {
        let u = policy.act(&x, &goal);
        let r = env.step(&u)?;
        x = r.state;
        states.push(x);
        actions.push(u);
        rewards.push(r.reward);
        frames.push(Frame::from_env(&env));
        last = Some(r.info);
    }
    let info = last.context("the task has no steps")?;
    let traj = Trajectory {
        task: task.name.clone(),
        policy: format!("{:?}", a.policy).to_lowercase(),
        seed: a.seed,
        goal: goal.to_array(),
        states,
        actions,
        total_reward: rewards.iter().sum(),
        rewards,
        success: info.success,
        final_pos_err: info.pos_err,
        final_yaw_err: info.yaw_err,
    };
    let json = a.out.join("trajectory.json");
    write_atomic(&json, serde_json::to_string_pretty(&traj)?.as_bytes())
        .with_context(|| format!("cannot write {}", json.display()))?;
    let gif = a.out.join("rollout.gif");
    write_gif(&gif, &task, &goal, &frames, a.frame_ms).map_err(anyhow::Error::msg)?;
    outln!(
        "task {} policy {} seed {}: goal ({:.3}, {:.3}, {:.3}), final position error {:.4} m, yaw error {:.3} rad, success {}, return {:.3}",
        traj.task,
        traj.policy,
        a.seed,
        goal.pos[0],
        goal.pos[1],
        goal.yaw,
        traj.final_pos_err,
        traj.final_yaw_err,
        traj.success,
        traj.total_reward
    );
    outln!("wrote {} and {}", json.display(), gif.display());
    Ok(())
}
