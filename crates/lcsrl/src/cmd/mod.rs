//! One module per subcommand.

pub mod bench;
pub mod bench_env;
pub mod bench_lcs;
pub mod rollout;
pub mod task;
