//! Linear complementarity systems: the model (paper eq. 1), exact LCP solves for
//! prediction, and learning from transitions by the violation-based loss (paper eq. 2).

// Index loops over small vectors and matrices read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod adam;
pub mod bench;
pub mod data;
pub mod io;
pub mod lcp;
pub mod mirror;
pub mod model;
pub mod trainer;
pub mod violation;

pub use adam::Adam;
pub use data::{Dataset, Transition};
pub use lcp::{lcp_residual, lemke, solve_lcp, LcpSolution, LemkeOptions};
pub use mirror::{LcsMirror, SignedPerm};
pub use model::{Lcs, LcsDims, LcsGrad, LcsParams, BLOCKS};
pub use trainer::{train, train_tied, TrainReport};
pub use violation::{
    inner_qp, inner_solution, lcs_violation_loss_and_grad, violation_loss, violation_loss_and_grad,
    violation_loss_and_grad_subset, InnerSolution, VioConfig,
};

/// Errors of this crate; each names the problem.
#[derive(Debug, thiserror::Error)]
pub enum LcsError {
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    #[error("non-finite value: {0}")]
    NonFinite(String),
    #[error("malformed model file: {0}")]
    ModelFile(String),
    #[error("LCP solver failed: {0}")]
    Lcp(String),
    #[error("inner problem not convex: {0}")]
    NotConvex(String),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("{0}")]
    Io(String),
}
