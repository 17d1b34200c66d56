//! The `lcsrl` command line's subcommands as a library, so that other front ends (the Python
//! package, `crates/py`) run the same code: `cmd::train::run_with`, `cmd::eval::run`, ...

pub mod cmd;
pub mod files;
pub mod opts;
pub mod plot;
