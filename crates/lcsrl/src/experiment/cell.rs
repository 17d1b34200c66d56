//! One cell: where its run folder stands, and training it to the end as a child process
//! (`lcsrl train ... --quiet`, output in the folder's train.log): fresh, resumed from its
//! checkpoint, or skipped when finished; then its final model evaluated on 1000 goals
//! ([`super::final_eval`]) unless that is done. The local executor and the Slurm jobs (`lcsrl
//! experiment cell`) both run a cell through [`run_cell`], so a cell is the same whichever
//! executor runs it.

use crate::outln;
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::ProgressBar;

use learn::config::TrainConfig;
use learn::run::Run;

use super::grid::Cell;
use crate::files::utc_now;

/// Where a run folder stands.
#[derive(Clone, Debug, PartialEq)]
pub enum CellState {
    Fresh,
    Partial { iter: usize, total: usize },
    Finished,
}

/// The configuration `lcsrl train` resolves for a cell (its file, then --task/--method/--seed).
pub fn expected_config(cell: &Cell) -> Result<TrainConfig> {
    let mut cfg = match &cell.config {
        Some(p) => TrainConfig::from_file(p)?,
        None => TrainConfig::default(),
    };
    cfg.task = cell.task.clone();
    cfg.method = cell.method.base;
    cfg.seed = cell.seed;
    cfg.validate()?;
    // As the run resolved it when it was made.
    cfg.resolve_for(&crate::cmd::train::load_task(&cell.task)?);
    Ok(cfg)
}

/// A run folder's state; with `expected`, a run made with another configuration is an error
/// (a finished one would otherwise be kept silently).
pub fn cell_state(dir: &Path, expected: Option<&TrainConfig>) -> Result<CellState> {
    let ckpt = dir.join("checkpoint.json");
    if !ckpt.is_file() {
        return Ok(CellState::Fresh);
    }
    let text =
        std::fs::read_to_string(&ckpt).with_context(|| format!("reading {}", ckpt.display()))?;
    let run = Run::from_checkpoint(&text).with_context(|| format!("{}", ckpt.display()))?;
    if expected.is_some_and(|e| !e.same_run(run.cfg())) {
        bail!(
            "the run in {} was made with another configuration than this grid's (see its config.toml); \
             use another --out or delete the cell",
            dir.display()
        );
    }
    Ok(if run.is_done() {
        CellState::Finished
    } else {
        CellState::Partial {
            iter: run.iter(),
            total: run.total_iterations(),
        }
    })
}

/// Status of a cell in this invocation.
#[derive(Clone, Debug)]
pub enum Status {
    Pending,
    Running,
    /// Trained now (`ran`) or found finished; seconds spent now.
    Done {
        ran: bool,
        secs: f64,
    },
    Failed(String),
}

/// Experiment log: DIR/experiment.log and the terminal (above the progress bar).
pub struct Log {
    file: Mutex<std::fs::File>,
    bar: ProgressBar,
}

impl Log {
    /// Appends to DIR/experiment.log; `bar` prints the events above itself (a hidden bar:
    /// plain lines on stdout).
    pub fn open(root: &Path, bar: ProgressBar) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(root.join("experiment.log"))
            .with_context(|| format!("opening {}", root.join("experiment.log").display()))?;
        Ok(Self {
            file: Mutex::new(file),
            bar,
        })
    }

    /// One event: a line of experiment.log (with the UTC time) and of the terminal.
    pub fn event(&self, msg: &str) {
        if let Ok(mut f) = self.file.lock() {
            let _ = writeln!(f, "{} {msg}", utc_now());
        }
        self.bar.suspend(|| outln!("{msg}"));
    }
}

/// The process training in `dir` now, if any: the holder of the run folder's lock (`lcsrl
/// train` holds it while it runs; a crash or kill releases it), as "process PID on HOST".
pub fn live_trainer(dir: &Path) -> Option<String> {
    let h = crate::files::lock_holder(dir)?;
    Some(format!("process {} on {}", h.pid, h.host))
}

/// Trains one cell to the end (fresh start, resume or skip); the child's output goes to
/// the folder's train.log.
pub fn run_cell(
    root: &Path,
    cells: &[Cell],
    i: usize,
    threads: usize,
    exe: &Path,
    log: &Log,
) -> Status {
    let cell = &cells[i];
    let dir = cell.dir(root);
    let name = cell.name();
    let fail = |why: String| {
        log.event(&format!("FAILED {name}: {why}"));
        Status::Failed(why)
    };
    let expected = match expected_config(cell) {
        Ok(c) => c,
        Err(e) => return fail(format!("{e:#}")),
    };
    let state = match cell_state(&dir, Some(&expected)) {
        Ok(s) => s,
        Err(e) => return fail(format!("{e:#}")),
    };
    if state == CellState::Finished {
        if super::final_eval::cached(&dir, Some(cell.final_goals)).is_some() {
            log.event(&format!("skip {name} (finished)"));
            return Status::Done {
                ran: false,
                secs: 0.0,
            };
        }
        let start = Instant::now();
        return match final_evaluation(&dir, cell, threads, exe, log) {
            Ok(()) => Status::Done {
                ran: true,
                secs: start.elapsed().as_secs_f64(),
            },
            Err(e) => fail(format!("{e:#}")),
        };
    }
    if let Some(who) = live_trainer(&dir) {
        return fail(format!(
            "{who} (an earlier experiment's) is still training it; wait for it or end it"
        ));
    }
    let mut cmd = train_command(root, cells, cell, &dir, &state, exe, log);
    let (status, start) = match train_child(&mut cmd, &dir, threads) {
        Ok(r) => r,
        Err(why) => return fail(why),
    };
    let train_log = dir.join("train.log");
    let secs = start.elapsed().as_secs_f64();
    match status {
        Ok(s) if s.success() => match cell_state(&dir, Some(&expected)) {
            Ok(CellState::Finished) => {
                log.event(&format!("done {name} in {secs:.0} s"));
                match final_evaluation(&dir, cell, threads, exe, log) {
                    Ok(()) => Status::Done {
                        ran: true,
                        secs: start.elapsed().as_secs_f64(),
                    },
                    Err(e) => fail(format!("{e:#}")),
                }
            }
            Ok(s) => fail(format!("train exited but the run is not finished ({s:?})")),
            Err(e) => fail(format!("{e:#}")),
        },
        Ok(s) => fail(format!(
            "lcsrl train exited with {s}: {} (see {})",
            last_line(&train_log),
            train_log.display()
        )),
        Err(e) => fail(format!("waiting for lcsrl train: {e}")),
    }
}

/// The `lcsrl train` command of a cell: fresh (from its parent's model for a transfer) or
/// resumed; the start or resumption logged.
fn train_command(
    root: &Path,
    cells: &[Cell],
    cell: &Cell,
    dir: &Path,
    state: &CellState,
    exe: &Path,
    log: &Log,
) -> Command {
    let name = cell.name();
    let mut cmd = Command::new(exe);
    cmd.arg("train")
        .args([
            "--task",
            &cell.task,
            "--method",
            &cell.method.base.to_string(),
        ])
        .args(["--seed", &cell.seed.to_string(), "--quiet", "--out"])
        .arg(dir);
    if let Some(c) = &cell.config {
        cmd.arg("--config").arg(c);
    }
    match state {
        CellState::Partial { iter, total } => {
            cmd.arg("--resume");
            log.event(&format!("resume {name} at iteration {iter}/{total}"));
        }
        _ => match cell.parent {
            Some(p) => {
                let m = cells[p].dir(root).join("model.json");
                log.event(&format!("start {name} from {}", m.display()));
                cmd.arg("--init-model").arg(m);
            }
            None => log.event(&format!("start {name}")),
        },
    }
    cmd
}

/// Runs the cell's training child (output appended to the folder's train.log) until it
/// exits: its exit and when it started; the error is the cell's failure.
fn train_child(
    cmd: &mut Command,
    dir: &Path,
    threads: usize,
) -> std::result::Result<(std::io::Result<std::process::ExitStatus>, Instant), String> {
    if let Err(e) = std::fs::create_dir_all(dir) {
        return Err(format!("creating {}: {e}", dir.display()));
    }
    let train_log = dir.join("train.log");
    let open = || {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&train_log)
    };
    let (out, err) = match (open(), open()) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => return Err(format!("{}: {e}", train_log.display())),
    };
    let start = Instant::now();
    let mut child = match super::dies_with_parent(cmd)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
    {
        Ok(c) => c,
        Err(e) => return Err(format!("starting lcsrl train: {e}")),
    };
    let pid_file = dir.join("running.pid");
    let _ = std::fs::write(&pid_file, child.id().to_string());
    let status = child.wait();
    let _ = std::fs::remove_file(&pid_file);
    Ok((status, start))
}

/// The paper's evaluation of a trained cell ([`super::final_eval`]), logged.
fn final_evaluation(dir: &Path, cell: &Cell, threads: usize, exe: &Path, log: &Log) -> Result<()> {
    let start = Instant::now();
    let s = super::final_eval::evaluate(dir, cell.final_goals, threads, exe)?;
    log.event(&format!(
        "evaluated {}: {:.1}% of {} goals in {:.0} s",
        cell.name(),
        100.0 * s,
        cell.final_goals,
        start.elapsed().as_secs_f64()
    ));
    Ok(())
}

/// The last non-empty line of a log (the child's error message).
pub fn last_line(p: &Path) -> String {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_string()
}

/// Completed iterations of a running cell (lines of its metrics.jsonl).
pub fn iterations_done(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
}
