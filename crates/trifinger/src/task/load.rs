//! Loading a task: the built-in tasks, TOML files and text, and back to TOML.

use std::path::Path;

use super::Task;
use crate::TaskError;

/// Built-in tasks: (name, TOML text).
const BUILTIN: &[(&str, &str)] = &[
    ("cube", include_str!("../../tasks/cube.toml")),
    ("cube-real", include_str!("../../tasks/cube-real.toml")),
    ("cube-jp", include_str!("../../tasks/cube-jp.toml")),
    ("sugar-box", include_str!("../../tasks/sugar-box.toml")),
    ("fish-can", include_str!("../../tasks/fish-can.toml")),
    ("mug", include_str!("../../tasks/mug.toml")),
    ("wrench", include_str!("../../tasks/wrench.toml")),
    ("clamp", include_str!("../../tasks/clamp.toml")),
    ("banana", include_str!("../../tasks/banana.toml")),
];

impl Task {
    /// Names of the built-in tasks.
    pub fn builtin_names() -> &'static [&'static str] {
        &[
            "cube",
            "cube-real",
            "cube-jp",
            "sugar-box",
            "fish-can",
            "mug",
            "wrench",
            "clamp",
            "banana",
        ]
    }

    /// A built-in task by name.
    pub fn builtin(name: &str) -> Result<Task, TaskError> {
        Task::parse(
            Task::builtin_toml(name)?,
            &format!("built-in task '{name}'"),
        )
    }

    /// The TOML text of a built-in task (to copy and change).
    pub fn builtin_toml(name: &str) -> Result<&'static str, TaskError> {
        BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| TaskError::UnknownTask {
                name: name.to_string(),
                known: Task::builtin_names().join(", "),
            })
    }

    /// A task from a TOML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Task, TaskError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| TaskError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Task::parse(&text, &path.display().to_string())
    }

    /// A task from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Task, TaskError> {
        Task::parse(text, "task TOML")
    }

    /// The task as TOML (round-trips through [`Task::from_toml_str`]).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Task always serialises to TOML")
    }

    fn parse(text: &str, source: &str) -> Result<Task, TaskError> {
        let mut task: Task = toml::from_str(text).map_err(|e| TaskError::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })?;
        task.object.shape.resolve()?;
        task.validate().map_err(|message| TaskError::Invalid {
            source_name: source.to_string(),
            message,
        })?;
        Ok(task)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_names_list_every_builtin_file() {
        let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, Task::builtin_names());
        for n in names {
            assert_eq!(Task::builtin(n).unwrap().name, n, "the file's name field");
        }
    }
}
