//! `lcsrl`: learn LCS contact models from data, plan with LCS-MPC, train by RL through the MPC.

// The arguments' doc comments are the command line's --help text, where `<method>` and
// `<task>` are placeholders, not HTML.
#![allow(rustdoc::invalid_html_tags)]

use clap::{Parser, Subcommand};

use lcsrl::cmd;

#[derive(Parser)]
#[command(
    name = "lcsrl",
    version,
    about = "LCS-RL: learned linear complementarity models, LCS-MPC and RL through the MPC (Bui & Posa, ICRA 2024)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Benchmarks: print a table and write JSON.
    #[command(subcommand)]
    Bench(cmd::bench::Bench),
    /// One episode of a scripted policy: DIR/trajectory.json and DIR/rollout.gif.
    Rollout(cmd::rollout::RolloutArgs),
    /// Built-in task files: list, show (TOML to copy and change), check a file.
    #[command(subcommand)]
    Task(cmd::task::TaskCmd),
    /// Train a model for a task (methods: vio, lcs-rl, ppo, pddm) in a resumable run folder.
    Train(cmd::train::TrainArgs),
    /// Success rate of a learned model's planner (LCS-MPC; MPPI for a PDDM ensemble) on N
    /// seeded goals, with the task and settings of the model's run.
    Eval(cmd::eval::EvalArgs),
    /// Learning curves of several runs by method (mean, 95% band) and a table.
    Compare(cmd::compare::CompareArgs),
    /// The paper's grid (methods × tasks × seeds, in parallel, resumable) and its report.
    #[command(subcommand)]
    Experiment(cmd::experiment::ExperimentCmd),
    // (subcommands: one variant per command, its code in src/cmd/<name>.rs)
}

fn main() -> std::process::ExitCode {
    // Diagnostics of the libraries (e.g. the native MPC solver's iterations:
    // RUST_LOG=mpc=trace) go to stderr; silent unless RUST_LOG asks.
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("off")).init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bench(b) => cmd::bench::run(b),
        Command::Rollout(a) => cmd::rollout::run(a),
        Command::Task(c) => cmd::task::run(c),
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Compare(a) => cmd::compare::run(a),
        Command::Experiment(c) => cmd::experiment::run(c),
    };
    match result {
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
