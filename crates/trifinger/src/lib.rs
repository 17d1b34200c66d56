//! TriFinger moving an object, simulated in MuJoCo (docs/reference.md §6, paper §V).
//!
//! State x = [p_obj (2), α_obj (1), p_tips (6)] (eq. 9), action u = Δp_tips (6), |u_i| <=
//! `action_bound` (eq. 10). [`Env`] is the Gymnasium-style interface (reset with a seed or
//! an explicit goal, step returning next state, reward, done, info); [`Task`] is the TOML
//! description of one task (built-in: `cube`, `cube-real`, `cube-jp`, and the YCB objects
//! of Table I, [`ycb`]).
//!
//! ```
//! let task = trifinger::Task::builtin("cube").unwrap();
//! let mut env = trifinger::Env::new(&task).unwrap();
//! let x0 = env.reset(7, None);
//! let r = env.step(&[0.0; 6]).unwrap();
//! assert_eq!(r.state.len(), trifinger::NX);
//! ```

// Index loops over small vectors and matrices read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod cost;
pub mod env;
pub mod model;
pub mod policy;
pub mod render;
pub mod symmetry;
pub mod task;
pub mod ycb;

pub use cost::{final_cost, stage_cost, Goal};
pub use env::{simulation_problems, Env, StepInfo, StepResult};
pub use task::{CostWeights, GoalRange, Shape, Task};

pub use mujoco_rs;

/// Dimension of the state x (eq. 9).
pub const NX: usize = 9;
/// Dimension of the action u (eq. 10).
pub const NU: usize = 6;

/// Every error of this crate; each message names the problem.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error("unknown task '{name}' (built-in tasks: {known})")]
    UnknownTask { name: String, known: String },
    #[error("cannot read task file {path}: {message}")]
    Io { path: String, message: String },
    #[error("malformed task file {source_name}: {message}")]
    Parse {
        source_name: String,
        message: String,
    },
    #[error("invalid task {source_name}: {message}")]
    Invalid {
        source_name: String,
        message: String,
    },
    #[error("action has length {got}, expected {expected} (Δp of 3 fingertips in xy)")]
    ActionLength { expected: usize, got: usize },
    #[error("action component {index} is not finite ({value})")]
    NonFiniteAction { index: usize, value: f64 },
    #[error("the episode is over (t = {t} = episode_len); call reset")]
    EpisodeOver { t: usize },
    #[error("YCB object '{name}': {message}")]
    Ycb { name: String, message: String },
    #[error("MuJoCo could not compile the generated model: {0}")]
    Model(String),
    #[error("simulation failed: {0}")]
    Simulation(String),
}

#[cfg(test)]
mod link_tests {
    use mujoco_rs::prelude::*;

    #[test]
    fn mujoco_loads_and_steps_a_falling_sphere() {
        let xml = r#"<mujoco><worldbody><body pos="0 0 1"><freejoint/>
            <geom type="sphere" size="0.1"/></body></worldbody></mujoco>"#;
        let model = MjModel::from_xml_string(xml).expect("model");
        let mut data = MjData::new(&model);
        for _ in 0..100 {
            data.step();
        }
        // Free fall for 100 default steps of 2 ms: z = 1 - g t^2 / 2 (semi-implicit Euler).
        let z = data.qpos()[2];
        assert!(
            (z - (1.0 - 0.5 * 9.81 * 0.2f64.powi(2))).abs() < 0.01,
            "z = {z}"
        );
    }
}
