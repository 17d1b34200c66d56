//! `lcsrl task`: list the built-in tasks, print one's TOML (to copy and change), or check a file.

use std::path::PathBuf;

use clap::Subcommand;
use trifinger::Task;

#[derive(Subcommand, Debug)]
pub enum TaskCmd {
    /// Names of the built-in tasks.
    List,
    /// Print a built-in task's TOML file (e.g. `lcsrl task show cube > my.toml`).
    Show { name: String },
    /// Parse and validate a task file, and compile its MuJoCo model.
    Check { file: PathBuf },
}

pub fn run(c: TaskCmd) -> anyhow::Result<()> {
    match c {
        TaskCmd::List => {
            for n in Task::builtin_names() {
                println!("{n}");
            }
        }
        TaskCmd::Show { name } => print!("{}", Task::builtin_toml(&name)?),
        TaskCmd::Check { file } => {
            let task = Task::from_file(&file)?;
            trifinger::Env::new(&task)?;
            println!("{}: task '{}' is valid", file.display(), task.name);
        }
    }
    Ok(())
}
