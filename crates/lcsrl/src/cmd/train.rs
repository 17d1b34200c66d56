//! `lcsrl train`: a training run in a run folder, resumable.
//!
//! The folder holds `config.toml` (the resolved configuration), `metrics.jsonl` (one line
//! per iteration), `model.json` (the latest LCS), `models/iter_NNN.json`, `policy.json`
//! (the MPC's input bounds), `curve.png` and `checkpoint.json` (the whole run state); a
//! `pddm` run writes `ensemble.safetensors` instead of the LCS files. Every
//! file is written atomically; `--resume` continues from the checkpoint.

use crate::{errln, outln};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use lcs::io::write_atomic;
use learn::config::{Method, TrainConfig};
use learn::run::IterMetrics;
use learn::run::Run;

use crate::executor::{Callback, Executor, Observe};
use crate::files::{foreign_folder_error, inspect_run_folder, Folder, RunLock, CONFIG_HEADER};
use crate::plot::{success_curves, Curve};

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Task: a built-in name (`lcsrl task list`) or a task TOML file [config: task].
    #[arg(long, value_name = "NAME|FILE")]
    pub task: Option<String>,
    /// Training method [config: method; default: vio].
    #[arg(long, value_enum)]
    pub method: Option<MethodArg>,
    /// Run seed, 0 to 2⁶³ − 1 [config: seed; default: 0].
    #[arg(long, value_name = "SEED", value_parser = crate::opts::run_seed())]
    pub seed: Option<u64>,
    /// Run folder: new, empty, or one of lcsrl train's own runs (see docs/usage.md's folder
    /// rules); locked while this process writes it.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// A TOML configuration (keys of config.toml; omitted keys take their defaults).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Continue the run in --out from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Start a new run from this learned LCS (a model.json) instead of the random
    /// initialisation.
    #[arg(long, value_name = "FILE", conflicts_with = "resume")]
    pub init_model: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// `--method`: the methods of `learn::config::Method`, as clap values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Violation loss only (the paper's Algorithm 1).
    Vio,
    /// The violation-loss warm-up, then PPO through the MPC (Algorithm 2).
    LcsRl,
    /// PPO through the MPC from the initial parameters, no warm-up.
    Ppo,
    /// The PDDM baseline: an MLP ensemble planned through by filtered MPPI.
    Pddm,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Method {
        match m {
            MethodArg::Vio => Method::Vio,
            MethodArg::LcsRl => Method::LcsRl,
            MethodArg::Ppo => Method::Ppo,
            MethodArg::Pddm => Method::Pddm,
        }
    }
}

fn checkpoint_path(out: &Path) -> PathBuf {
    out.join("checkpoint.json")
}

/// The resolved configuration: file (or defaults), then command-line overrides.
fn resolve_config(args: &TrainArgs) -> Result<TrainConfig> {
    resolve_config_on(TrainConfig::default(), args)
}

/// The configuration file if given, else `base`, then the command-line overrides.
fn resolve_config_on(base: TrainConfig, args: &TrainArgs) -> Result<TrainConfig> {
    let mut cfg = match &args.config {
        Some(p) => TrainConfig::from_file(p)?,
        None => base,
    };
    if let Some(t) = &args.task {
        cfg.task = t.clone();
    }
    if let Some(m) = args.method {
        cfg.method = m.into();
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// `--task NAME|FILE`: a task file if the value ends in `.toml` or has a `/`, else a built-in
/// task's name, else (no such name) an existing file of that name.
pub fn load_task(name: &str) -> Result<trifinger::Task> {
    if is_task_file(name) {
        Ok(trifinger::Task::from_file(Path::new(name))?)
    } else {
        Ok(trifinger::Task::builtin(name)?)
    }
}

/// RUN/task.toml: a copy of the task file a run was started with (a built-in task needs none).
pub const TASK_COPY: &str = "task.toml";

/// The task of the run in `out`, whose configuration names `spec`: a built-in task, or the
/// run's own copy of its task file (RUN/task.toml), so that a resume or an evaluation after the
/// file was edited, moved, or from another working directory uses the task the run began
/// with, and says so when the file given no longer matches. A run from before the copies were
/// kept reads the file itself.
pub fn run_task(out: &Path, spec: &str) -> Result<trifinger::Task> {
    let copy = out.join(TASK_COPY);
    if !is_task_file(spec) || !copy.is_file() {
        return load_task(spec);
    }
    let kept =
        std::fs::read_to_string(&copy).with_context(|| format!("reading {}", copy.display()))?;
    match std::fs::read_to_string(spec) {
        Ok(now) if now == kept => {}
        Ok(_) => errln!(
            "note: the task file {spec} has changed since the run began; the run's own copy {} is used",
            copy.display()
        ),
        Err(_) => errln!(
            "note: the task file {spec} is not found from here; the run's own copy {} is used",
            copy.display()
        ),
    }
    trifinger::Task::from_toml_str(&kept)
        .with_context(|| format!("the run's copy of its task, {}", copy.display()))
}

/// Whether `--task` names a task file rather than a built-in task ([`load_task`]'s rule).
pub fn is_task_file(name: &str) -> bool {
    let builtin = trifinger::Task::builtin_names().contains(&name);
    name.ends_with(".toml")
        || name.contains('/')
        || name.contains(std::path::MAIN_SEPARATOR)
        || (!builtin && Path::new(name).is_file())
}

/// A task's name in run folders, pictures and tables: a built-in task's name, or a task file's
/// stem (`--task my/cube-heavy.toml` is `cube-heavy`; the grid runs it in DIR/cube-heavy/).
/// [`check_task_label`] says whether it can name a folder.
pub fn task_label(task: &str) -> &str {
    if !is_task_file(task) {
        return task;
    }
    match Path::new(task).file_stem().and_then(|s| s.to_str()) {
        Some(stem) if !stem.is_empty() => stem,
        _ => task,
    }
}

/// A task's label names folders under the experiment's root and reaches the Slurm job
/// scripts, so it must be a plain name: letters and digits (Unicode's), `-`, `_` and `.`, not starting
/// with `.` or `-`; and a task file may not take a built-in task's name (its cells would share
/// the built-in's folders, e.g. with the cube cells of transfer).
pub fn check_task_label(task: &str) -> Result<&str> {
    let label = task_label(task);
    let plain = !label.is_empty()
        && !label.starts_with(['.', '-'])
        && label
            .chars()
            .all(|c| c.is_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if !plain {
        bail!(
            "task {task:?}: its name {label:?} would name the cells' folders and Slurm jobs; a task's \
             name (a task file's stem) must be letters, digits, '-', '_' or '.', not starting \
             with '.' or '-': rename the file"
        );
    }
    if is_task_file(task) && trifinger::Task::builtin_names().contains(&label) {
        bail!(
            "task file {task:?} has the name of the built-in task {label:?}: its cells would share \
             the built-in's folders; rename the file (e.g. {label}-mine.toml)"
        );
    }
    Ok(label)
}

pub fn run(args: TrainArgs) -> Result<()> {
    run_with(args, |_| Ok(()))
}

/// [`run`], calling `on_iteration` after each iteration has been saved (the Python package's
/// progress callback); an error it returns stops the run there, resumable.
pub fn run_with(
    args: TrainArgs,
    on_iteration: impl FnMut(&IterMetrics) -> Result<()>,
) -> Result<()> {
    let out = &args.out;
    // What can be checked without the folder is checked first: a new run's configuration,
    // task and initial model.
    let fresh = if args.resume {
        None
    } else {
        let cfg = resolve_config(&args)?;
        // An unknown task, or one the configuration cannot run, fails before anything is
        // written.
        let task = load_task(&cfg.task)?;
        let mut run = Run::new(cfg, &task)?;
        if let Some(m) = &args.init_model {
            let params = lcs::LcsParams::load(m)?;
            run = run.with_initial_model(params)?;
        }
        Some(run)
    };
    if args.resume {
        restore_config(out)?;
    }
    match inspect_run_folder(out)? {
        Folder::Foreign(found) => return Err(foreign_folder_error(out, &found)),
        Folder::Missing | Folder::Empty if args.resume => bail!(
            "--resume: {} holds no checkpoint.json to resume from",
            out.display()
        ),
        _ => {}
    }
    // From here on this process is the folder's only writer (the lock is released when it
    // ends, however it ends).
    let _lock = RunLock::acquire(out)?;
    let ckpt = checkpoint_path(out);
    let state = match fresh {
        None => resume_run(&args, &ckpt)?,
        Some(run) => start_run(out, &ckpt, run)?,
    };
    let task = run_task(out, &state.cfg().task)?;

    let bar = progress_bar(&args, &state);
    // The run only steps; saving, the callback, the bar and the summary observe it.
    Executor::new(state, &task)
        .add_observer(RunFolder { out, task: &task })
        .add_observer(Callback(on_iteration))
        .add_observer(Progress(bar))
        .add_observer(Summary { out })
        .run()?;
    Ok(())
}

/// Writes each iteration into the run folder ([`save_iteration`]).
struct RunFolder<'a> {
    out: &'a Path,
    task: &'a trifinger::Task,
}

impl Observe for RunFolder<'_> {
    fn observe_iter(&mut self, run: &mut Run, m: &IterMetrics) -> Result<()> {
        save_iteration(self.out, run, self.task, m)
    }
}

/// The progress bar: iterations, minutes of data and the last success rate.
struct Progress(ProgressBar);

impl Observe for Progress {
    fn observe_iter(&mut self, run: &mut Run, m: &IterMetrics) -> Result<()> {
        self.0.set_position(run.iter() as u64);
        self.0.set_message(format!(
            "{:.1} min data, success {}",
            m.minutes_of_data,
            m.success_rate
                .map(|s| format!("{:.0}%", 100.0 * s))
                .unwrap_or("-".into())
        ));
        Ok(())
    }
    fn observe_final(&mut self, _run: &Run) -> Result<()> {
        self.0.finish_and_clear();
        Ok(())
    }
}

/// The one-screen summary at the end.
struct Summary<'a> {
    out: &'a Path,
}

impl Observe for Summary<'_> {
    fn observe_iter(&mut self, _run: &mut Run, _m: &IterMetrics) -> Result<()> {
        Ok(())
    }
    fn observe_final(&mut self, run: &Run) -> Result<()> {
        print_summary(self.out, run);
        Ok(())
    }
}

/// `--resume`: the run of the folder's checkpoint, checked against the configuration given
/// (if any).
fn resume_run(args: &TrainArgs, ckpt: &Path) -> Result<Run> {
    if !ckpt.is_file() {
        bail!(
            "--resume: {} holds no checkpoint.json to resume from",
            args.out.display()
        );
    }
    let text =
        std::fs::read_to_string(ckpt).with_context(|| format!("reading {}", ckpt.display()))?;
    let run = Run::from_checkpoint(&text)?;
    if args.config.is_some() || args.task.is_some() || args.method.is_some() || args.seed.is_some()
    {
        // Without --config, the flags given are compared on top of the run's own
        // configuration (--seed S with the run's seed resumes it).
        let mut asked = resolve_config_on(run.cfg().clone(), args)?;
        asked.resolve_for(&load_task(&asked.task)?);
        if !asked.same_run(run.cfg()) {
            bail!(
                "--resume: the configuration given differs from the run's own ({}); resume without --config/--task/--method/--seed or start a new --out",
                args.out.join("config.toml").display()
            );
        }
    }
    Ok(run)
}

/// A new run: the folder's config.toml, models/ and the copy of a task file written.
fn start_run(out: &Path, ckpt: &Path, run: Run) -> Result<Run> {
    if ckpt.exists() {
        bail!(
            "{} already holds a run; pass --resume to continue it or choose another --out",
            out.display()
        );
    }
    std::fs::create_dir_all(out.join("models"))
        .with_context(|| format!("creating {}", out.display()))?;
    write_atomic(
        &out.join("config.toml"),
        state_config_toml(run.cfg()).as_bytes(),
    )?;
    let spec = &run.cfg().task;
    if is_task_file(spec) {
        let text = std::fs::read_to_string(spec)
            .with_context(|| format!("reading the task file {spec}"))?;
        write_atomic(&out.join(TASK_COPY), text.as_bytes())?;
    }
    Ok(run)
}

/// The progress bar of the iterations (hidden with --quiet).
fn progress_bar(args: &TrainArgs, state: &Run) -> ProgressBar {
    let total = state.total_iterations() as u64;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} it  {elapsed_precise}  {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix(format!(
        "train {} on {}",
        state.cfg().method,
        state.cfg().task
    ));
    bar.set_position(state.iter() as u64);
    bar
}

/// `--resume` of a folder whose config.toml is gone but whose checkpoint.json is a run's:
/// config.toml is written again from the checkpoint's configuration (it is what the checkpoint
/// resumes with anyway), and said so.
fn restore_config(out: &Path) -> Result<()> {
    let (config, ckpt) = (out.join("config.toml"), checkpoint_path(out));
    if config.exists() || !ckpt.is_file() {
        return Ok(());
    }
    let text =
        std::fs::read_to_string(&ckpt).with_context(|| format!("reading {}", ckpt.display()))?;
    let run = Run::from_checkpoint(&text).with_context(|| {
        format!(
            "--resume: {} has no config.toml, and its checkpoint.json is not a run's",
            out.display()
        )
    })?;
    write_atomic(&config, state_config_toml(run.cfg()).as_bytes())?;
    errln!(
        "note: {} was missing; written again from checkpoint.json's configuration",
        config.display()
    );
    Ok(())
}

fn state_config_toml(cfg: &TrainConfig) -> String {
    format!("{CONFIG_HEADER}\n{}", cfg.to_toml())
}

/// Writes everything an iteration produced; the checkpoint last, so that a kill between
/// files leaves a checkpoint that redoes at most this iteration.
fn save_iteration(
    out: &Path,
    state: &mut Run,
    task: &trifinger::Task,
    m: &IterMetrics,
) -> Result<()> {
    if let Some(params) = state.lcs_params().cloned() {
        params.save(&out.join("models").join(format!("iter_{:03}.json", m.iter)))?;
        params.save(&out.join("model.json"))?;
    }
    if let Some(p) = state.pddm() {
        // PDDM has no LCS: its model is the ensemble.
        p.ensemble
            .save_safetensors(&out.join("ensemble.safetensors"))?;
    }
    // The policy's MPC settings that the model file does not hold: its input bounds and, with
    // `ppo.learn_cost`, the cost weights it plans with (`lcsrl eval` reads both).
    let mut policy = serde_json::to_value(state.bounds(task))?;
    if let Some(w) = state.learned_plan_cost() {
        policy["plan_cost"] = serde_json::to_value(w)?;
    }
    write_atomic(
        &out.join("policy.json"),
        serde_json::to_string_pretty(&policy)?.as_bytes(),
    )?;
    let mut lines = String::new();
    for mm in state.metrics() {
        lines.push_str(&serde_json::to_string(mm)?);
        lines.push('\n');
    }
    write_atomic(&out.join("metrics.jsonl"), lines.as_bytes())?;
    if let Err(e) = draw_curve(out, state) {
        errln!("warning: curve.png not drawn: {e:#}");
    }
    write_atomic(&checkpoint_path(out), state.to_checkpoint().as_bytes())?;
    Ok(())
}

fn draw_curve(out: &Path, state: &Run) -> Result<()> {
    let evald: Vec<&IterMetrics> = state
        .metrics()
        .iter()
        .filter(|m| m.success_rate.is_some())
        .collect();
    let curve = Curve {
        label: format!("{} seed {}", state.cfg().method, state.cfg().seed),
        points: evald
            .iter()
            .map(|m| (m.minutes_of_data, m.success_rate.unwrap()))
            .collect(),
        band: Some(
            evald
                .iter()
                .map(|m| {
                    let [lo, hi] = m.ci95.unwrap_or([f64::NAN; 2]);
                    (m.minutes_of_data, lo, hi)
                })
                .collect(),
        ),
    };
    success_curves(
        &out.join("curve.png"),
        &format!(
            "{} on {}: success on {} goals (Wilson 95%)",
            state.cfg().method,
            state.cfg().task,
            state.cfg().eval.n_goals
        ),
        &[curve],
    )
}

fn print_summary(out: &Path, state: &Run) {
    let evald: Vec<&IterMetrics> = state
        .metrics()
        .iter()
        .filter(|m| m.success_rate.is_some())
        .collect();
    let last = state.metrics().last();
    outln!(
        "== lcsrl train: {} on {} (seed {})",
        state.cfg().method,
        state.cfg().task,
        state.cfg().seed
    );
    outln!("iterations      {}", state.iter());
    if let Some(l) = last {
        outln!(
            "data            {} steps = {:.1} min",
            l.env_steps,
            l.minutes_of_data
        );
        match l.cpu_s {
            Some(c) => outln!(
                "wall, CPU       {:.1} s, {c:.1} s (the process's, every thread)",
                l.wall_s
            ),
            None => outln!("wall            {:.1} s", l.wall_s),
        }
        outln!("train loss      {:.4e}", l.train_loss);
    }
    if let Some(f) = evald.last() {
        let [lo, hi] = f.ci95.unwrap();
        outln!(
            "final success   {:.1}% [{:.1}, {:.1}] on {} goals, pos err {:.4} m, yaw err {:.3} rad",
            100.0 * f.success_rate.unwrap(),
            100.0 * lo,
            100.0 * hi,
            state.cfg().eval.n_goals,
            f.mean_pos_err.unwrap(),
            f.mean_yaw_err.unwrap()
        );
    }
    if let Some(p) = evald
        .iter()
        .max_by(|a, b| a.success_rate.partial_cmp(&b.success_rate).unwrap())
    {
        outln!(
            "peak success    {:.1}% at {:.1} min",
            100.0 * p.success_rate.unwrap(),
            p.minutes_of_data
        );
    }
    let fails: usize = state.metrics().iter().map(|m| m.mpc_failures).sum();
    outln!("MPC failures    {fails}");
    outln!("curve           {}", out.join("curve.png").display());
    let model = if state.pddm().is_some() {
        "ensemble.safetensors"
    } else {
        "model.json"
    };
    outln!("model           {}", out.join(model).display());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_values_are_the_configs_names() {
        for m in MethodArg::value_variants() {
            let name = m.to_possible_value().unwrap().get_name().to_string();
            assert_eq!(Method::from(*m).to_string(), name);
            assert_eq!(name.parse::<Method>().unwrap(), Method::from(*m));
        }
    }

    #[test]
    fn a_task_is_a_name_or_a_file() {
        assert_eq!(load_task("cube").unwrap().name, "cube");
        let e = load_task("pyramid").unwrap_err().to_string();
        assert!(e.contains("unknown task 'pyramid'"), "{e}");
        let e = load_task("no/such/task").unwrap_err().to_string();
        assert!(e.contains("no/such/task"), "{e}");
        assert_eq!(task_label("a/b/cube-heavy.toml"), "cube-heavy");
        assert_eq!(task_label("a/b/cube-heavy"), "cube-heavy");
        assert_eq!(task_label("mug"), "mug");
    }

    #[test]
    fn a_task_label_must_be_a_plain_name_and_not_a_builtins() {
        assert_eq!(check_task_label("mug").unwrap(), "mug");
        assert_eq!(
            check_task_label("x/cube_heavy.v2.toml").unwrap(),
            "cube_heavy.v2"
        );
        for bad in [
            "x/$(touch pwned).toml",
            "x/...toml",
            "x/..",
            "x/-a.toml",
            "x/a b.toml",
            "x/.toml",
        ] {
            let e = check_task_label(bad).unwrap_err().to_string();
            assert!(e.contains("rename the file"), "{bad}: {e}");
        }
        let e = check_task_label("my/cube.toml").unwrap_err().to_string();
        assert!(e.contains("built-in task \"cube\""), "{e}");
        assert_eq!(check_task_label("x/würfel-漢.toml").unwrap(), "würfel-漢");
    }

    proptest::proptest! {
        /// Whatever a task file is called, an accepted name is one ordinary path component
        /// under the experiment's root, not a built-in's, and nothing a shell reads specially.
        #[test]
        fn an_accepted_task_name_is_one_plain_folder_under_the_root(
            name in r#"([a-zA-Z0-9 '"$`;|&()/.é漢_-]{0,12}|cube|mug|\.\.|\.)"#
        ) {
            let file = format!("tasks/{name}.toml");
            if let Ok(label) = check_task_label(&file) {
                let root = Path::new("/grid");
                let dir = root.join(label);
                proptest::prop_assert_eq!(dir.parent(), Some(root));
                let parts: Vec<_> = Path::new(label).components().collect();
                proptest::prop_assert!(matches!(parts[..], [std::path::Component::Normal(_)]));
                proptest::prop_assert!(!trifinger::Task::builtin_names().contains(&label));
                proptest::prop_assert!(label
                    .chars()
                    .all(|c| c.is_alphanumeric() || "-_.".contains(c)));
                proptest::prop_assert!(!label.starts_with('.') && !label.starts_with('-'));
            }
        }
    }
}
