//! `lcsrl task`: list the built-in tasks, print one's TOML (to copy and change), or check a file.

use crate::{out, outln};
use std::path::PathBuf;

use anyhow::bail;
use clap::Subcommand;
use trifinger::Task;

#[derive(Subcommand, Debug)]
pub enum TaskCmd {
    /// Names of the built-in tasks.
    List,
    /// Print a built-in task's TOML file (e.g. `lcsrl task show cube > my.toml`).
    Show { name: String },
    /// Check a task file: parse and validate it (every value's range), check that its values
    /// make sense for a table-top task (sizes, masses, frictions, gains, timestep, the fingers'
    /// reach; the list is printed), compile its MuJoCo model and simulate 3 seeded episodes
    /// of zero actions (stable, finite, the object resting on the table). Exits non-zero,
    /// naming every problem, when one fails.
    Check { file: PathBuf },
}

pub fn run(c: TaskCmd) -> anyhow::Result<()> {
    match c {
        TaskCmd::List => {
            for n in Task::builtin_names() {
                outln!("{n}");
            }
        }
        TaskCmd::Show { name } => out!("{}", Task::builtin_toml(&name)?),
        TaskCmd::Check { file } => {
            let task = Task::from_file(&file)?;
            let mut problems = task.sanity_problems();
            if problems.is_empty() {
                problems = trifinger::simulation_problems(&task)?;
            }
            outln!("checked:");
            for c in trifinger::task::SANITY_CHECKS {
                outln!("  - {c}");
            }
            if !problems.is_empty() {
                bail!(
                    "{}: task '{}' fails the checks (see above):\n  - {}",
                    file.display(),
                    task.name,
                    problems.join("\n  - ")
                );
            }
            outln!("{}: task '{}' is valid", file.display(), task.name);
        }
    }
    Ok(())
}
