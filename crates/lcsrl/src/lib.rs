//! The `lcsrl` command line's subcommands as a library, so that other front ends (the Python
//! package, `crates/py`) run the same code: `cmd::train::run_with`, `cmd::eval::run`, ...

// The arguments' doc comments are the command line's --help text, where `<method>` and
// `<task>` are placeholders, not HTML.
#![allow(rustdoc::invalid_html_tags)]

pub mod cli;
pub mod cmd;
pub mod executor;
pub mod experiment;
pub mod files;
pub mod opts;
pub mod out;
pub mod plot;
