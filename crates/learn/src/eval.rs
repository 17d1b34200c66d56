//! Evaluation of the LCS-MPC policy on a fixed, seeded set of goals (paper §V: success at
//! the last step, eq. 12), with a Wilson 95% interval on the success rate.

use serde::{Deserialize, Serialize};

use trifinger::{Goal, Task};

use crate::collect::{Behaviour, EpisodeSpec};
use crate::config::MpcSettings;
use crate::policy::Bounds;
use crate::seeds::{self, Purpose};
use crate::stats::wilson95;
use crate::LearnError;

/// What `lcsrl eval` writes and training logs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    pub success_rate: f64,
    /// Wilson score interval at 95%.
    pub ci95: [f64; 2],
    pub mean_pos_err: f64,
    pub mean_yaw_err: f64,
    pub n_goals: usize,
    pub mpc_failures: usize,
    /// Episodes in which MuJoCo became unstable (counted as failures, errors at their last
    /// recorded state); absent when none.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub sim_failures: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The evaluation set: `n` goals from the task's goal range (eq. 11; `[goal]` of the task file,
/// the range its rollouts draw from) and episode seeds, a function of `seed` and the range
/// alone (the paper's range gives the goals of [`Goal::sample`]).
pub fn eval_specs(seed: u64, n: usize, range: &trifinger::GoalRange) -> Vec<EpisodeSpec> {
    let mut rng = seeds::rng(seed, Purpose::EvalGoals, 0, 0);
    (0..n)
        .map(|i| EpisodeSpec {
            seed: seeds::derive(seed, Purpose::EvalEpisode, 0, i as u64),
            goal: Some(Goal::sample_in(range, &mut rng)),
            noise_seed: None,
        })
        .collect()
}

/// Runs the LCS-MPC policy (no exploration noise) on every goal of the set.
pub fn evaluate(
    task: &Task,
    lcs: &lcs::Lcs,
    settings: &MpcSettings,
    bounds: &Bounds,
    seed: u64,
    n_goals: usize,
) -> Result<EvalResult, LearnError> {
    Ok(evaluate_episodes(task, lcs, settings, bounds, seed, n_goals)?.0)
}

/// [`evaluate`], also returning every episode (in goal order).
pub fn evaluate_episodes(
    task: &Task,
    lcs: &lcs::Lcs,
    settings: &MpcSettings,
    bounds: &Bounds,
    seed: u64,
    n_goals: usize,
) -> Result<(EvalResult, Vec<crate::buffer::Episode>), LearnError> {
    let (r, eps, _) = evaluate_timed(task, lcs, settings, bounds, seed, n_goals)?;
    Ok((r, eps))
}

/// [`evaluate_episodes`], also the loop's CPU: the planner's and the environment's.
pub fn evaluate_timed(
    task: &Task,
    lcs: &lcs::Lcs,
    settings: &MpcSettings,
    bounds: &Bounds,
    seed: u64,
    n_goals: usize,
) -> Result<
    (
        EvalResult,
        Vec<crate::buffer::Episode>,
        crate::collect::StepCpu,
    ),
    LearnError,
> {
    let specs = eval_specs(seed, n_goals, &task.goal);
    let (eps, cpu) = episodes_timed(task, lcs, settings, bounds, &specs)?;
    Ok((summarise(&eps), eps, cpu))
}

/// The LCS-MPC policy (no exploration noise) on the episodes `specs` (a goal set, or part of
/// one: each episode is a function of its spec alone), with the loop's CPU.
pub fn episodes_timed(
    task: &Task,
    lcs: &lcs::Lcs,
    settings: &MpcSettings,
    bounds: &Bounds,
    specs: &[EpisodeSpec],
) -> Result<(Vec<crate::buffer::Episode>, crate::collect::StepCpu), LearnError> {
    crate::collect::collect_timed(
        task,
        Behaviour::Mpc {
            lcs,
            settings,
            bounds,
            explore_std: 0.0,
        },
        specs,
    )
}

/// The evaluation of training: on the run's fixed goal set after iteration `completed`
/// (1-based) when it is due — every `eval.every` iterations starting with the first, and the
/// last one always; `None` otherwise.
pub fn scheduled_evaluation(
    task: &Task,
    lcs: &lcs::Lcs,
    cfg: &crate::config::TrainConfig,
    bounds: &Bounds,
    completed: usize,
    last: bool,
) -> Result<Option<EvalResult>, LearnError> {
    if !(last || (completed - 1).is_multiple_of(cfg.eval.every)) {
        return Ok(None);
    }
    evaluate(task, lcs, &cfg.mpc, bounds, cfg.eval.seed, cfg.eval.n_goals).map(Some)
}

pub fn summarise(eps: &[crate::buffer::Episode]) -> EvalResult {
    let n = eps.len();
    let k = eps.iter().filter(|e| e.success).count();
    let mean = |f: &dyn Fn(&crate::buffer::Episode) -> f64| {
        if n == 0 {
            f64::NAN
        } else {
            eps.iter().map(f).sum::<f64>() / n as f64
        }
    };
    EvalResult {
        success_rate: if n == 0 {
            f64::NAN
        } else {
            k as f64 / n as f64
        },
        ci95: wilson95(k, n),
        mean_pos_err: mean(&|e| e.final_pos_err),
        mean_yaw_err: mean(&|e| e.final_yaw_err),
        n_goals: n,
        mpc_failures: eps.iter().map(|e| e.mpc_failures).sum(),
        sim_failures: eps.iter().filter(|e| e.sim_failed).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eval_set_is_a_function_of_the_seed() {
        let paper = trifinger::GoalRange {
            pos: 0.06,
            yaw: 0.5,
        };
        let a = eval_specs(7, 20, &paper);
        let b = eval_specs(7, 20, &paper);
        let c = eval_specs(8, 20, &paper);
        let key = |v: &[EpisodeSpec]| {
            v.iter()
                .map(|s| (s.seed, s.goal.unwrap().pos[0].to_bits()))
                .collect::<Vec<_>>()
        };
        assert_eq!(key(&a), key(&b));
        assert_ne!(key(&a), key(&c));
    }

    #[test]
    fn eval_goals_come_from_the_tasks_range_and_the_papers_range_gives_the_papers_goals() {
        let paper = trifinger::GoalRange {
            pos: 0.06,
            yaw: 0.5,
        };
        let mut rng = seeds::rng(7, Purpose::EvalGoals, 0, 0);
        let drawn: Vec<Goal> = (0..50).map(|_| Goal::sample(&mut rng)).collect();
        let specs = eval_specs(7, 50, &paper);
        for (s, g) in specs.iter().zip(&drawn) {
            assert_eq!(s.goal.unwrap(), *g); // the goal sets of every earlier run
        }
        let near = trifinger::GoalRange {
            pos: 0.01,
            yaw: 0.05,
        };
        let specs = eval_specs(7, 200, &near);
        for s in &specs {
            let g = s.goal.unwrap();
            assert!(g.pos[0].abs() <= 0.01 && g.pos[1].abs() <= 0.01 && g.yaw.abs() <= 0.05);
        }
        assert!(specs.iter().any(|s| s.goal.unwrap().pos[0].abs() > 0.008));
    }
}
