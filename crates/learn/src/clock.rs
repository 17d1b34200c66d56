//! Minutes of data (docs/reference.md §6): one environment step is one control step of the
//! task (`physics.timestep × physics.substeps`, 0.1 s in every built-in task). A run takes its
//! clock from the task it is made for and refuses to step on a task with another one.

use serde::{Deserialize, Serialize};

use crate::LearnError;

/// The task's control step and episode length, as a run counts its data.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskClock {
    /// Seconds per environment step.
    #[serde(default = "legacy_control_dt")]
    pub control_dt: f64,
    /// Environment steps per episode.
    #[serde(default = "legacy_episode_len")]
    pub episode_len: usize,
}

/// Checkpoints written before the clock was stored: every task then had 0.1 s steps and
/// 20-step episodes.
fn legacy_control_dt() -> f64 {
    0.1
}
fn legacy_episode_len() -> usize {
    20
}

impl TaskClock {
    pub fn of(task: &trifinger::Task) -> Self {
        Self {
            control_dt: task.control_dt(),
            episode_len: task.episode_len,
        }
    }

    /// Minutes of data in `env_steps` environment steps.
    pub fn minutes(&self, env_steps: usize) -> f64 {
        env_steps as f64 * self.control_dt / 60.0
    }

    /// Environment steps in `minutes` of data (rounded).
    pub fn steps(&self, minutes: f64) -> usize {
        (minutes * 60.0 / self.control_dt).round() as usize
    }

    /// An error naming the difference when `task` counts its data otherwise (a run resumed or
    /// stepped on another task than the one it was made for).
    pub fn check(&self, task: &trifinger::Task) -> Result<(), LearnError> {
        let other = Self::of(task);
        if other != *self {
            return Err(LearnError::Config(format!(
                "task '{}' has {} s control steps and {}-step episodes; this run was made for \
                 {} s and {} steps",
                task.name, other.control_dt, other.episode_len, self.control_dt, self.episode_len
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cube_counts_600_steps_per_minute_and_a_slower_task_fewer() {
        let mut task = trifinger::Task::builtin("cube").unwrap();
        let c = TaskClock::of(&task);
        assert_eq!(c.steps(1.0), 600);
        assert_eq!(c.steps(30.0), 18_000);
        assert_eq!(c.minutes(3600), 6.0);
        assert!(c.check(&task).is_ok());
        task.physics.substeps = 100;
        let slow = TaskClock::of(&task);
        assert_eq!(slow.steps(1.0), 300);
        let e = c.check(&task).unwrap_err().to_string();
        assert!(e.contains("0.2 s control steps"), "{e}");
    }
}
