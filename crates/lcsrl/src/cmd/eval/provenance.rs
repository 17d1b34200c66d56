//! The run a model lies in, its configuration and the task to evaluate on, and where the
//! input bounds come from.

use crate::errln;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use learn::config::TrainConfig;
use trifinger::Task;

use super::EvalArgs;
use crate::cmd::train::{load_task, run_task, task_label};

/// The run a model belongs to and the settings taken from it.
pub(super) struct Provenance {
    pub(super) run: Option<PathBuf>,
    /// The model is the run's latest (RUN/model.json, not RUN/models/iter_NNN.json).
    pub(super) latest: bool,
    pub(super) config_path: Option<PathBuf>,
    pub(super) cfg: Option<TrainConfig>,
    pub(super) task: Task,
    pub(super) task_source: String,
    pub(super) task_from: &'static str,
    pub(super) other_task: bool,
}

/// The run folder of a run's config.toml (where its copy of a task file lies).
pub(super) fn run_dir(config: &Option<PathBuf>) -> PathBuf {
    config
        .as_deref()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// The run folder a model lies in, and whether the model is the run's latest (RUN/model.json or
/// a byte-for-byte copy beside it, not a file of its `models/`): its folder if that holds
/// config.toml, or the run above `models/` (models/iter_NNN.json).
pub(super) fn run_folder_of(model: &Path) -> Option<(PathBuf, bool)> {
    let dir = model
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if dir.join("config.toml").is_file() {
        // The latest model is RUN/model.json, or a file beside it with the same bytes (another
        // file there, a copy of an older iteration say, is not what policy.json's bounds are for).
        let latest = model.file_name().is_some_and(|n| n == "model.json")
            || std::fs::read(model).ok() == std::fs::read(dir.join("model.json")).ok();
        return Some((dir.to_path_buf(), latest));
    }
    let up = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    (dir.file_name().is_some_and(|n| n == "models") && up.join("config.toml").is_file())
        .then(|| (up.to_path_buf(), false))
}

/// The run, its configuration and the task to evaluate on; `--task` against the run's is
/// checked here.
pub(super) fn provenance(args: &EvalArgs) -> Result<Provenance> {
    let (run, latest) = match run_folder_of(&args.model) {
        Some((r, l)) => (Some(r), l),
        None => (None, false),
    };
    let config_path = args
        .config
        .clone()
        .or_else(|| run.as_ref().map(|r| r.join("config.toml")));
    let cfg = match &config_path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(
                TrainConfig::from_toml_str(&text)
                    .with_context(|| format!("run configuration {}", p.display()))?,
            )
        }
        None => None,
    };
    let (task, task_source, task_from, other_task) = match (&cfg, &args.task) {
        (None, None) => bail!(
            "--model {} lies in no run folder (no config.toml beside it or above models/), so \
             its task is not known: name it with --task NAME|FILE (or the run's configuration \
             with --config)",
            args.model.display()
        ),
        (None, Some(t)) => (load_task(t)?, t.clone(), "--task", false),
        (Some(c), None) => {
            let task = run_task(&run_dir(&config_path), &c.task).with_context(|| {
                format!(
                    "the run's task {:?} ({}) cannot be loaded here; name the same task with --task",
                    c.task,
                    shown(&config_path)
                )
            })?;
            (task, c.task.clone(), "run", false)
        }
        (Some(c), Some(t)) => {
            let given = load_task(t)?;
            let same = match run_task(&run_dir(&config_path), &c.task) {
                Ok(trained) => trained == given,
                Err(e) => {
                    // The run's task file is not where it was (a relative path from another
                    // folder, say): only the names can be compared.
                    let same = task_label(&c.task) == task_label(t);
                    if same {
                        errln!(
                            "warning: the run's task {:?} cannot be loaded here ({e:#}); taking --task {t} for it (same name)",
                            c.task
                        );
                    }
                    same
                }
            };
            if !same && !args.other_task {
                bail!(
                    "--task {t} is not the task the model was trained on: {:?} ({}); drop --task \
                     to evaluate on the run's task, or add --other-task to evaluate on another \
                     task on purpose",
                    c.task,
                    shown(&config_path)
                );
            }
            if !same {
                errln!(
                    "WARNING: evaluating on {t}, not on the run's task {:?} (--other-task)",
                    c.task
                );
            }
            (given, t.clone(), "--task", !same)
        }
    };
    Ok(Provenance {
        run,
        latest,
        config_path,
        cfg,
        task,
        task_source,
        task_from,
        other_task,
    })
}

pub(super) fn shown(p: &Option<PathBuf>) -> String {
    p.as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default()
}

/// The bounds file to use and how the output describes the bounds.
pub(super) fn bounds_file(args: &EvalArgs, prov: &Provenance) -> (Option<PathBuf>, String) {
    if let Some(b) = &args.bounds {
        return (Some(b.clone()), format!("{} (--bounds)", b.display()));
    }
    let robot = format!(
        "robot ±{} m (the task's action_bound)",
        prov.task.action_bound
    );
    let Some(run) = &prov.run else {
        return (None, robot);
    };
    let policy = run.join("policy.json");
    if prov.latest && policy.is_file() {
        (Some(policy.clone()), policy.display().to_string())
    } else if policy.is_file() {
        (
            None,
            format!(
                "{robot}; the run's {} holds its latest iteration's bounds, not this model's (give them with --bounds)",
                policy.display()
            ),
        )
    } else {
        (None, robot)
    }
}
