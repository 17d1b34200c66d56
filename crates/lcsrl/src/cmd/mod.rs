//! One module per subcommand.

pub mod bench;
pub mod bench_env;
pub mod bench_lcs;
pub mod bench_mpc;
pub mod bench_pddm;
pub mod compare;
pub mod eval;
pub mod experiment;
pub mod front;
pub mod rollout;
pub mod task;
pub mod train;
