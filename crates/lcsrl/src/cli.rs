//! The command line: `lcsrl <command>` (clap), and the dispatch of a parsed command to its
//! code in `cmd/`. `main.rs` parses and reports errors; tests parse the documentation's
//! commands with [`Cli`] (crates/lcsrl/tests/doc_commands.rs).

use clap::{Parser, Subcommand};

use crate::cmd;

/// `lcsrl`'s arguments.
#[derive(Parser)]
#[command(
    name = "lcsrl",
    version,
    about = "LCS-RL: learned linear complementarity models, LCS-MPC and RL through the MPC (Bui & Posa, ICRA 2024)"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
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
    /// Success against planning time per step (LCS-MPC's horizons, MPPI's samples) of a
    /// grid's final models: evaluated, tabulated and drawn.
    Front(cmd::front::FrontArgs),
    // (subcommands: one variant per command, its code in src/cmd/<name>.rs)
}

/// Runs a parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Bench(b) => cmd::bench::run(b),
        Command::Rollout(a) => cmd::rollout::run(a),
        Command::Task(c) => cmd::task::run(c),
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Compare(a) => cmd::compare::run(a),
        Command::Experiment(c) => cmd::experiment::run(c),
        Command::Front(a) => cmd::front::run(a),
    }
}
