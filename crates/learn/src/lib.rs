//! The algorithms: the LCS-MPC policy, rollout collection, evaluation, and the training
//! methods — the violation-loss loop (paper Algorithm 1, also Jin & Posa's whole method).

pub mod buffer;
pub mod clock;
pub mod collect;
pub mod config;
pub mod cost;
pub mod eval;
pub mod fixtures;
pub mod gaussian;
pub mod mpcbench;
pub mod pddm;
pub mod policy;
pub mod ppo;
pub mod reference;
pub mod rl;
pub mod run;
pub mod seeds;
pub mod stats;
pub mod synthbench;
pub mod value;
pub mod vio;

pub use config::TrainConfig;

/// Errors of the learning code; each names the problem.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Lcs(#[from] lcs::LcsError),
    #[error(transparent)]
    Task(#[from] trifinger::TaskError),
    #[error(transparent)]
    Mpc(#[from] mpc::MpcError),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
}

impl From<options::OptionError> for LearnError {
    fn from(e: options::OptionError) -> Self {
        LearnError::Config(e.0)
    }
}
