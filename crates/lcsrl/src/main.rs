//! `lcsrl`: learn LCS contact models from data, plan with LCS-MPC, train by RL through the MPC.

use clap::Parser;

use lcsrl::cli::Cli;

fn main() -> std::process::ExitCode {
    // Diagnostics of the libraries (e.g. the native MPC solver's iterations:
    // RUST_LOG=mpc=trace) go to stderr; silent unless RUST_LOG asks.
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("off")).init();
    match lcsrl::cli::run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // The message and its causes, without the stack trace that anyhow adds when
            // RUST_BACKTRACE is set: a user-facing error names the problem, not the code.
            lcsrl::errln!("Error: {e}");
            for cause in e.chain().skip(1) {
                lcsrl::errln!("  caused by: {cause}");
            }
            std::process::ExitCode::FAILURE
        }
    }
}
