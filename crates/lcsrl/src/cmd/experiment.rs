//! `lcsrl experiment`: the grid of methods × tasks × seeds behind the paper's Fig. 3 (the
//! cube: vio, lcs-rl, ppo, pddm), Table I (each YCB object: vio, lcs-rl) and Fig. 4 (each
//! object's lcs-rl started from the cube's learned LCS of the same seed), run in parallel,
//! resumable, then a report.
//!
//! Every cell is a normal `lcsrl train` run folder, made by this binary as a child process
//! (`lcsrl train ... --quiet`, output in the folder's `train.log`), so a crash of one cell
//! stops nothing else and a killed cell resumes through `train --resume`. Layout of DIR:
//!
//! ```text
//! DIR/<task>/<method>/seed<k>/   a run folder (config.toml, metrics.jsonl, model.json, ...,
//!                                checkpoint.json) and train.log; <method> is vio, lcs-rl,
//!                                ppo, pddm, or lcs-rl-from-cube / vio-from-cube (transfer)
//! DIR/configs/<method>.toml      the built-in configurations (when --config-dir has none)
//! DIR/experiment.log             one line per cell event: start, resume, skip, done, FAILED
//! DIR/curves-<task>.png          success against minutes of data per method (mean, 95% band)
//! DIR/transfer-<task>.png        from scratch against from the cube's model (Fig. 4)
//! DIR/table1.md                  Table I, the cube's numbers (Fig. 3) and Fig. 4's, beside
//!                                the paper's
//! DIR/summary.json               the same numbers as JSON
//! ```

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use learn::config::{Method, TrainConfig};
use learn::rl::Run;

use crate::cmd::compare::{mean_ci, read_points};
use crate::cmd::train::task_label;
use crate::files::utc_now;
use crate::plot::{success_curves, Curve};

#[derive(Subcommand, Debug)]
pub enum ExperimentCmd {
    /// Run the paper's grid (resumable: finished cells are skipped), then write the report.
    Paper(PaperArgs),
    /// Regenerate only the report of DIR (curves, table1.md) from its finished cells.
    Report {
        /// The experiment folder.
        dir: PathBuf,
    },
}

#[derive(Args, Debug)]
pub struct PaperArgs {
    /// Seeds per cell: seed 1..=N.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub seeds: u64,
    /// The experiment folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Tasks (comma-separated): built-in names or task files, a file running in DIR/<its stem>/
    /// [default: cube and the six YCB objects].
    #[arg(long, value_delimiter = ',', value_name = "NAME|FILE,...")]
    pub tasks: Option<Vec<String>>,
    /// Methods (comma-separated) [default: the paper's: cube: vio, lcs-rl, ppo, pddm;
    /// objects: vio, lcs-rl, lcs-rl-from-cube]. Given explicitly, every method runs on every
    /// task (transfer not on the cube); a transfer cell (…-from-cube) starts from the cube
    /// cell's model.json of its seed and brings that cell in.
    #[arg(
        long,
        value_delimiter = ',',
        value_parser = clap::builder::PossibleValuesParser::new(GRID_METHODS)
    )]
    pub methods: Option<Vec<String>>,
    /// Cells run at once [default: the number of cores]; each gets cores/jobs rayon threads.
    #[arg(long, value_name = "N", value_parser = crate::opts::count(1, 1024))]
    pub jobs: Option<usize>,
    /// Configurations per method: the first of <method>-<task>.toml, <method>.toml,
    /// <base>-<task>.toml, <base>.toml found here (e.g. configs/ holds lcs-rl-cube.toml);
    /// otherwise the built-in one (configs/paper/<base>.toml, configs/pddm-30min.toml; written
    /// to DIR/configs/<base>.toml).
    #[arg(long, value_name = "DIR")]
    pub config_dir: Option<PathBuf>,
}

/// The values of `--methods`.
const GRID_METHODS: [&str; 6] = [
    "vio",
    "lcs-rl",
    "ppo",
    "pddm",
    "lcs-rl-from-cube",
    "vio-from-cube",
];

/// The paper's cube and objects (docs/reference.md §6–7).
pub const CUBE: &str = "cube";
pub const OBJECTS: [&str; 6] = ["sugar-box", "fish-can", "mug", "wrench", "clamp", "banana"];

/// The built-in configurations (the paper's schedules: 30 minutes of data).
const BUILTIN_CONFIGS: [(&str, &str); 4] = [
    ("pddm", include_str!("../../../../configs/pddm-30min.toml")),
    ("vio", include_str!("../../../../configs/paper/vio.toml")),
    (
        "lcs-rl",
        include_str!("../../../../configs/paper/lcs-rl.toml"),
    ),
    ("ppo", include_str!("../../../../configs/paper/ppo.toml")),
];

const TRANSFER_SUFFIX: &str = "-from-cube";

/// A column of the grid: the method trained and whether it starts from the cube's model.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct GridMethod {
    base: String,
    from_cube: bool,
}

impl GridMethod {
    fn parse(s: &str) -> Result<Self> {
        let (base, from_cube) = match s.strip_suffix(TRANSFER_SUFFIX) {
            Some(b) => (b, true),
            None => (s, false),
        };
        let m: Method = base
            .parse()
            .with_context(|| format!("--methods: unknown method {s:?}"))?;
        if from_cube && !matches!(m, Method::Vio | Method::LcsRl) {
            bail!("--methods: {s:?}: only vio and lcs-rl start from the cube's learned LCS");
        }
        Ok(Self {
            base: base.to_string(),
            from_cube,
        })
    }

    fn label(&self) -> String {
        if self.from_cube {
            format!("{}{TRANSFER_SUFFIX}", self.base)
        } else {
            self.base.clone()
        }
    }
}

/// One run of the grid.
#[derive(Clone, Debug)]
struct Cell {
    task: String,
    method: GridMethod,
    seed: u64,
    /// The run's configuration file (None: the defaults).
    config: Option<PathBuf>,
    /// The cube cell whose final model this one starts from (transfer).
    parent: Option<usize>,
}

impl Cell {
    fn name(&self) -> String {
        format!(
            "{}/{}/seed{}",
            task_label(&self.task),
            self.method.label(),
            self.seed
        )
    }
    fn dir(&self, root: &Path) -> PathBuf {
        root.join(task_label(&self.task))
            .join(self.method.label())
            .join(format!("seed{}", self.seed))
    }
}

/// The paper's methods for a task.
fn default_methods(task: &str) -> Vec<GridMethod> {
    let names: Vec<&str> = if task == CUBE {
        let mut v = vec!["vio", "lcs-rl", "ppo"];
        if "pddm".parse::<Method>().is_ok() {
            v.push("pddm");
        }
        v
    } else {
        vec!["vio", "lcs-rl", "lcs-rl-from-cube"]
    };
    names
        .iter()
        .map(|n| GridMethod::parse(n).expect("built-in method names parse"))
        .collect()
}

/// The configuration file of a (method, task): --config-dir's, else the built-in one.
fn find_config(
    out: &Path,
    config_dir: Option<&Path>,
    m: &GridMethod,
    task: &str,
) -> Result<Option<PathBuf>> {
    if let Some(d) = config_dir {
        let (label, base) = (m.label(), &m.base);
        for name in [
            format!("{label}-{task}.toml"),
            format!("{label}.toml"),
            format!("{base}-{task}.toml"),
            format!("{base}.toml"),
        ] {
            let p = d.join(name);
            if p.is_file() {
                return Ok(Some(p));
            }
        }
    }
    match BUILTIN_CONFIGS.iter().find(|(n, _)| *n == m.base) {
        Some((n, text)) => {
            let p = out.join("configs").join(format!("{n}.toml"));
            std::fs::create_dir_all(out.join("configs"))?;
            if std::fs::read_to_string(&p).ok().as_deref() != Some(*text) {
                lcs::io::write_atomic(&p, text.as_bytes())?;
            }
            Ok(Some(p))
        }
        None => Ok(None),
    }
}

/// The grid: cube cells first (transfer cells wait for them), seeds in order.
fn build_grid(args: &PaperArgs) -> Result<Vec<Cell>> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let tasks: Vec<String> = match &args.tasks {
        Some(t) => t.clone(),
        None => std::iter::once(CUBE)
            .chain(OBJECTS)
            .map(String::from)
            .collect(),
    };
    for (i, a) in tasks.iter().enumerate() {
        if let Some(b) = tasks[..i].iter().find(|b| task_label(b) == task_label(a)) {
            bail!(
                "tasks {b:?} and {a:?} would share the folder {:?}",
                task_label(a)
            );
        }
    }
    let explicit: Option<Vec<GridMethod>> = match &args.methods {
        Some(ms) => Some(
            ms.iter()
                .map(|m| GridMethod::parse(m))
                .collect::<Result<_>>()?,
        ),
        None => None,
    };
    // (task, method) pairs, then the cube cells the transfer cells need.
    let mut pairs: Vec<(String, GridMethod)> = Vec::new();
    for t in &tasks {
        let ms = explicit.clone().unwrap_or_else(|| default_methods(t));
        for m in ms {
            if m.from_cube && t == CUBE {
                continue;
            }
            if !pairs.contains(&(t.clone(), m.clone())) {
                pairs.push((t.clone(), m));
            }
        }
    }
    let needed: Vec<GridMethod> = pairs
        .iter()
        .filter(|(_, m)| m.from_cube)
        .map(|(_, m)| GridMethod {
            base: m.base.clone(),
            from_cube: false,
        })
        .collect();
    for m in needed {
        if !pairs.contains(&(CUBE.to_string(), m.clone())) {
            pairs.push((CUBE.to_string(), m));
        }
    }
    if pairs.is_empty() {
        bail!("the grid is empty (transfer methods do not run on the cube itself)");
    }
    pairs.sort_by_key(|(t, _)| t != CUBE); // stable: cube first, otherwise as given
    let mut cells: Vec<Cell> = Vec::new();
    for seed in 1..=args.seeds {
        for (t, m) in pairs.iter().filter(|(t, _)| t == CUBE) {
            cells.push(Cell {
                task: t.clone(),
                method: m.clone(),
                seed,
                config: find_config(&args.out, args.config_dir.as_deref(), m, t)?,
                parent: None,
            });
        }
    }
    for seed in 1..=args.seeds {
        for (t, m) in pairs.iter().filter(|(t, _)| t != CUBE) {
            let parent = if m.from_cube {
                let i = cells
                    .iter()
                    .position(|c| {
                        c.task == CUBE
                            && c.seed == seed
                            && !c.method.from_cube
                            && c.method.base == m.base
                    })
                    .expect("the cube cells of transfer cells were added");
                Some(i)
            } else {
                None
            };
            cells.push(Cell {
                task: t.clone(),
                method: m.clone(),
                seed,
                config: find_config(&args.out, args.config_dir.as_deref(), m, task_label(t))?,
                parent,
            });
        }
    }
    Ok(cells)
}

/// Where a run folder stands.
#[derive(Debug, PartialEq)]
enum CellState {
    Fresh,
    Partial { iter: usize, total: usize },
    Finished,
}

/// The configuration `lcsrl train` resolves for a cell (its file, then --task/--method/--seed).
fn expected_config(cell: &Cell) -> Result<TrainConfig> {
    let mut cfg = match &cell.config {
        Some(p) => TrainConfig::from_file(p)?,
        None => TrainConfig::default(),
    };
    cfg.task = cell.task.clone();
    cfg.method = cell.method.base.parse()?;
    cfg.seed = cell.seed;
    cfg.validate()?;
    Ok(cfg)
}

/// A run folder's state; with `expected`, a run made with another configuration is an error
/// (a finished one would otherwise be kept silently).
fn cell_state(dir: &Path, expected: Option<&TrainConfig>) -> Result<CellState> {
    let ckpt = dir.join("checkpoint.json");
    if !ckpt.is_file() {
        return Ok(CellState::Fresh);
    }
    let text =
        std::fs::read_to_string(&ckpt).with_context(|| format!("reading {}", ckpt.display()))?;
    let run = Run::from_checkpoint(&text).with_context(|| format!("{}", ckpt.display()))?;
    if expected.is_some_and(|e| e != run.cfg()) {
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
enum Status {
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
struct Log {
    file: Mutex<std::fs::File>,
    bar: ProgressBar,
}

impl Log {
    fn event(&self, msg: &str) {
        if let Ok(mut f) = self.file.lock() {
            let _ = writeln!(f, "{} {msg}", utc_now());
        }
        self.bar.suspend(|| println!("{msg}"));
    }
}

/// The pid of a live process still training in `dir` (a child of an earlier, killed
/// experiment), from the folder's `running.pid`.
fn live_trainer(dir: &Path) -> Option<u32> {
    let pid: u32 = std::fs::read_to_string(dir.join("running.pid"))
        .ok()?
        .trim()
        .parse()
        .ok()?;
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let cmdline = String::from_utf8_lossy(&cmdline);
    (cmdline.contains("train") && cmdline.contains(&*dir.to_string_lossy())).then_some(pid)
}

/// Trains one cell to the end (fresh start, resume or skip); the child's output goes to
/// the folder's train.log.
fn run_cell(root: &Path, cells: &[Cell], i: usize, threads: usize, log: &Log) -> Status {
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
        log.event(&format!("skip {name} (finished)"));
        return Status::Done {
            ran: false,
            secs: 0.0,
        };
    }
    if let Some(pid) = live_trainer(&dir) {
        return fail(format!(
            "process {pid} (an earlier experiment's) is still training it; wait for it or end it"
        ));
    }
    let exe = match std::env::current_exe() {
        Ok(e) => e,
        Err(e) => return fail(format!("own executable: {e}")),
    };
    let mut cmd = Command::new(exe);
    cmd.arg("train")
        .args(["--task", &cell.task, "--method", &cell.method.base])
        .args(["--seed", &cell.seed.to_string(), "--quiet", "--out"])
        .arg(&dir);
    if let Some(c) = &cell.config {
        cmd.arg("--config").arg(c);
    }
    match &state {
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
    if let Err(e) = std::fs::create_dir_all(&dir) {
        return fail(format!("creating {}: {e}", dir.display()));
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
        (Err(e), _) | (_, Err(e)) => return fail(format!("{}: {e}", train_log.display())),
    };
    let start = Instant::now();
    let mut child = match cmd
        .env("RAYON_NUM_THREADS", threads.to_string())
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
    {
        Ok(c) => c,
        Err(e) => return fail(format!("starting lcsrl train: {e}")),
    };
    let pid_file = dir.join("running.pid");
    let _ = std::fs::write(&pid_file, child.id().to_string());
    let status = child.wait();
    let _ = std::fs::remove_file(&pid_file);
    let secs = start.elapsed().as_secs_f64();
    match status {
        Ok(s) if s.success() => match cell_state(&dir, Some(&expected)) {
            Ok(CellState::Finished) => {
                log.event(&format!("done {name} in {secs:.0} s"));
                Status::Done { ran: true, secs }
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

/// The last non-empty line of a log (the child's error message).
fn last_line(p: &Path) -> String {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_string()
}

/// Completed iterations of a running cell (lines of its metrics.jsonl).
fn iterations_done(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

/// Runs every cell on `jobs` threads, a cell only once its parent (the cube cell it starts
/// from) is done, in index order otherwise; a cell whose parent failed is not run but
/// given `parent_failed(cell, parent)`.
fn schedule(
    parents: &[Option<usize>],
    jobs: usize,
    run: impl Fn(usize) -> Status + Sync,
    parent_failed: impl Fn(usize, usize) -> Status + Sync,
) -> Vec<Status> {
    let status = Mutex::new(vec![Status::Pending; parents.len()]);
    let changed = Condvar::new();
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| loop {
                let next = {
                    let mut st = status.lock().unwrap();
                    loop {
                        for (i, p) in parents.iter().enumerate() {
                            if let (Status::Pending, Some(p)) = (&st[i], *p) {
                                if let Status::Failed(_) = st[p] {
                                    st[i] = parent_failed(i, p);
                                }
                            }
                        }
                        let ready = (0..parents.len()).find(|&i| {
                            matches!(st[i], Status::Pending)
                                && parents[i].is_none_or(|p| matches!(st[p], Status::Done { .. }))
                        });
                        if let Some(i) = ready {
                            st[i] = Status::Running;
                            break Some(i);
                        }
                        if !st.iter().any(|x| matches!(x, Status::Pending)) {
                            break None;
                        }
                        st = changed.wait(st).unwrap();
                    }
                };
                let Some(i) = next else {
                    changed.notify_all();
                    break;
                };
                let r = run(i);
                status.lock().unwrap()[i] = r;
                changed.notify_all();
            });
        }
    });
    status.into_inner().unwrap()
}

pub fn run(c: ExperimentCmd) -> Result<()> {
    match c {
        ExperimentCmd::Paper(a) => paper(a),
        ExperimentCmd::Report { dir } => {
            let r = report(&dir)?;
            print!("{}", r.markdown);
            Ok(())
        }
    }
}

fn paper(args: PaperArgs) -> Result<()> {
    let wall = Instant::now();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let cells = build_grid(&args)?;
    // Each task loads once here, before any child starts (an unknown name fails now, and an
    // object's meshes are prepared once rather than by several cells at the same time).
    let mut tasks: Vec<&str> = Vec::new();
    for c in &cells {
        if !tasks.contains(&c.task.as_str()) {
            tasks.push(&c.task);
        }
    }
    for t in &tasks {
        crate::cmd::train::load_task(t).with_context(|| format!("task {t:?}"))?;
    }
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let jobs = args.jobs.unwrap_or(cores).max(1).min(cells.len());
    let threads = (cores / jobs).max(1);

    let bar = ProgressBar::new(cells.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "experiment [{bar:30}] {pos}/{len} cells  {elapsed_precise}  {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let log = Log {
        file: Mutex::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(args.out.join("experiment.log"))
                .context("opening experiment.log")?,
        ),
        bar: bar.clone(),
    };
    log.event(&format!(
        "experiment: {} cells ({} seeds; tasks {}), {jobs} at once, {threads} rayon thread(s) each, in {}",
        cells.len(),
        args.seeds,
        tasks.join(", "),
        args.out.display()
    ));

    let running: Mutex<Vec<usize>> = Mutex::new(Vec::new());
    let finished = AtomicBool::new(false);
    let parents: Vec<Option<usize>> = cells.iter().map(|c| c.parent).collect();
    let st = std::thread::scope(|s| {
        // The running cells and their iterations, twice a second.
        s.spawn(|| {
            while !finished.load(Ordering::Relaxed) {
                let msg: Vec<String> = running
                    .lock()
                    .unwrap()
                    .iter()
                    .map(|&i| {
                        let c = &cells[i];
                        format!("{} it {}", c.name(), iterations_done(&c.dir(&args.out)))
                    })
                    .collect();
                bar.set_message(msg.join(", "));
                std::thread::sleep(Duration::from_millis(500));
            }
        });
        let st = schedule(
            &parents,
            jobs,
            |i| {
                running.lock().unwrap().push(i);
                let r = run_cell(&args.out, &cells, i, threads, &log);
                running.lock().unwrap().retain(|&j| j != i);
                bar.inc(1);
                r
            },
            |i, p| {
                let why = format!("its cube cell {} failed", cells[p].name());
                log.event(&format!("FAILED {}: {why}", cells[i].name()));
                bar.inc(1);
                Status::Failed(why)
            },
        );
        finished.store(true, Ordering::Relaxed);
        st
    });
    bar.finish_and_clear();

    let ran = st
        .iter()
        .filter(|x| matches!(x, Status::Done { ran: true, .. }))
        .count();
    let skipped = st
        .iter()
        .filter(|x| matches!(x, Status::Done { ran: false, .. }))
        .count();
    let cell_secs: f64 = st
        .iter()
        .map(|x| match x {
            Status::Done { secs, .. } => *secs,
            _ => 0.0,
        })
        .sum();
    let failed: Vec<(String, String)> = st
        .iter()
        .enumerate()
        .filter_map(|(i, x)| match x {
            Status::Failed(w) => Some((cells[i].name(), w.clone())),
            _ => None,
        })
        .collect();
    let rep = report(&args.out);
    println!("== lcsrl experiment paper: {}", args.out.display());
    println!(
        "cells           {} total: {ran} trained now, {skipped} already finished, {} failed",
        cells.len(),
        failed.len()
    );
    println!(
        "wall            {:.1} min ({jobs} at once, {threads} thread(s) each; {:.1} cell-min trained now)",
        wall.elapsed().as_secs_f64() / 60.0,
        cell_secs / 60.0
    );
    for (n, w) in &failed {
        println!("FAILED          {n}: {w}");
    }
    match rep {
        Ok(r) => {
            println!(
                "report          {} and {} picture(s)",
                args.out.join("table1.md").display(),
                r.pictures.len()
            );
            println!();
            print!("{}", r.tables);
        }
        Err(e) => println!("report          not written: {e:#}"),
    }
    if !failed.is_empty() {
        bail!(
            "{} of {} cells failed (rerun the same command to retry them)",
            failed.len(),
            cells.len()
        );
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// The report

/// One finished run's evaluations: (minutes of data, success rate).
struct CellCurve {
    task: String,
    label: String,
    points: Vec<(f64, f64)>,
}

/// Per (task, method): the curve over seeds and peak/final statistics (fractions).
#[derive(serde::Serialize)]
struct Group {
    task: String,
    method: String,
    seeds: usize,
    peak_mean: f64,
    peak_ci95: f64,
    final_mean: f64,
    final_ci95: f64,
    final_minutes: f64,
    /// Success averaged over the curve's evaluations (data efficiency, for transfer).
    curve_mean: f64,
    curve_mean_ci95: f64,
    #[serde(skip)]
    curve: Vec<(f64, f64, f64, f64)>,
}

fn sorted_subdirs(d: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(d)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    v
}

/// Finished cells of `DIR/<task>/<method>/seed<k>/` (and how many unfinished were left out).
fn scan(dir: &Path) -> Result<(Vec<CellCurve>, Vec<String>)> {
    let mut cells = Vec::new();
    let mut unfinished = Vec::new();
    for t in sorted_subdirs(dir) {
        for m in sorted_subdirs(&t) {
            for s in sorted_subdirs(&m) {
                let is_seed = s
                    .file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("seed"));
                if !is_seed || !s.join("config.toml").is_file() {
                    continue;
                }
                let rel = s.strip_prefix(dir).unwrap_or(&s).display().to_string();
                if !matches!(cell_state(&s, None), Ok(CellState::Finished)) {
                    unfinished.push(rel);
                    continue;
                }
                let points = read_points(&s)?;
                if points.is_empty() {
                    unfinished.push(rel);
                    continue;
                }
                let name = |p: &Path| p.file_name().unwrap().to_string_lossy().to_string();
                cells.push(CellCurve {
                    task: name(&t),
                    label: name(&m),
                    points,
                });
            }
        }
    }
    Ok((cells, unfinished))
}

/// Mean and 95% t-interval over seeds, the curve aligned by evaluation index.
fn aggregate(task: &str, method: &str, runs: &[&CellCurve]) -> Group {
    let n_pts = runs.iter().map(|r| r.points.len()).min().unwrap_or(0);
    let curve: Vec<(f64, f64, f64, f64)> = (0..n_pts)
        .map(|k| {
            let xs: Vec<f64> = runs.iter().map(|r| r.points[k].1).collect();
            let minutes = runs.iter().map(|r| r.points[k].0).sum::<f64>() / runs.len() as f64;
            let (m, h) = mean_ci(&xs);
            (minutes, m, (m - h).max(0.0), (m + h).min(1.0))
        })
        .collect();
    // Peak: each seed's best evaluation; final: each seed's last.
    let peaks: Vec<f64> = runs
        .iter()
        .map(|r| r.points.iter().map(|p| p.1).fold(0.0, f64::max))
        .collect();
    let finals: Vec<f64> = runs.iter().map(|r| r.points.last().unwrap().1).collect();
    let means: Vec<f64> = runs
        .iter()
        .map(|r| r.points.iter().map(|p| p.1).sum::<f64>() / r.points.len() as f64)
        .collect();
    let (pm, ph) = mean_ci(&peaks);
    let (fm, fh) = mean_ci(&finals);
    let (cm, ch) = mean_ci(&means);
    Group {
        task: task.to_string(),
        method: method.to_string(),
        seeds: runs.len(),
        peak_mean: pm,
        peak_ci95: ph,
        final_mean: fm,
        final_ci95: fh,
        final_minutes: curve.last().map(|c| c.0).unwrap_or(f64::NAN),
        curve_mean: cm,
        curve_mean_ci95: ch,
        curve,
    }
}

/// The paper's order: the cube, then the objects of Table I, then other tasks by name.
fn task_rank(t: &str) -> (usize, String) {
    let r = if t == CUBE {
        0
    } else {
        OBJECTS.iter().position(|o| *o == t).map_or(99, |i| i + 1)
    };
    (r, t.to_string())
}

/// vio, lcs-rl, ppo, pddm, others; each base before its transfer.
fn method_rank(m: &str) -> (usize, String, bool) {
    let (base, from) = match m.strip_suffix(TRANSFER_SUFFIX) {
        Some(b) => (b, true),
        None => (m, false),
    };
    let r = ["vio", "lcs-rl", "ppo", "pddm"]
        .iter()
        .position(|x| *x == base)
        .unwrap_or(99);
    (r, base.to_string(), from)
}

fn to_curve(g: &Group) -> Curve {
    Curve {
        label: format!("{} ({} seeds)", g.method, g.seeds),
        points: g.curve.iter().map(|c| (c.0, c.1)).collect(),
        band: Some(g.curve.iter().map(|c| (c.0, c.2, c.3)).collect()),
    }
}

/// Table I of the paper (docs/reference.md §7): peak vio, peak LCS-RL, final vio, final LCS-RL (mean ±
/// 95%, percent, 10 seeds, 1000 goals).
const PAPER_TABLE1: [(&str, [(f64, f64); 4]); 6] = [
    (
        "sugar-box",
        [(87.5, 9.2), (95.9, 2.4), (44.3, 26.2), (95.9, 2.4)],
    ),
    (
        "fish-can",
        [(59.1, 7.3), (69.9, 8.1), (38.8, 13.1), (69.9, 8.1)],
    ),
    ("mug", [(32.5, 8.4), (44.6, 3.9), (10.0, 6.3), (44.6, 3.9)]),
    (
        "wrench",
        [(45.5, 8.7), (60.0, 6.5), (11.5, 8.6), (59.5, 6.6)],
    ),
    (
        "clamp",
        [(24.7, 5.3), (39.3, 9.7), (6.1, 5.6), (38.7, 10.2)],
    ),
    (
        "banana",
        [(28.4, 5.8), (35.5, 5.3), (7.5, 6.6), (35.5, 5.3)],
    ),
];

/// The paper's cube (Fig. 3, docs/reference.md §7), as text.
const PAPER_CUBE: [(&str, &str); 4] = [
    ("vio", "peak 55 after 7 min, final ≈ 30"),
    ("lcs-rl", "65 at 25 min, final 71.4"),
    ("ppo", "final ≈ 10"),
    ("pddm", "final ≈ 20"),
];

fn method_name(m: &str) -> String {
    let (base, from) = match m.strip_suffix(TRANSFER_SUFFIX) {
        Some(b) => (b, " from the cube"),
        None => (m, ""),
    };
    let b = match base {
        "vio" => "L_vio only",
        "lcs-rl" => "LCS-RL",
        "ppo" => "PPO only",
        "pddm" => "PDDM",
        other => other,
    };
    format!("{b}{from}")
}

/// "mean ± half-width (seeds)" in percent; a single seed has no interval.
fn pct(m: f64, h: f64, seeds: usize) -> String {
    if seeds < 2 {
        format!("{:.1} (1)", 100.0 * m)
    } else {
        format!("{:.1} ± {:.1} ({seeds})", 100.0 * m, 100.0 * h)
    }
}

struct Report {
    /// Table I, the cube, transfer (what table1.md holds, without the pictures).
    tables: String,
    markdown: String,
    pictures: Vec<PathBuf>,
}

/// Curves, table1.md and summary.json of DIR from its finished cells.
fn report(dir: &Path) -> Result<Report> {
    let (cells, unfinished) = scan(dir)?;
    if cells.is_empty() {
        bail!("{}: no finished cells to report on", dir.display());
    }
    let mut by: BTreeMap<(String, String), Vec<&CellCurve>> = BTreeMap::new();
    for c in &cells {
        by.entry((c.task.clone(), c.label.clone()))
            .or_default()
            .push(c);
    }
    let mut groups: Vec<Group> = by
        .iter()
        .map(|((t, m), runs)| aggregate(t, m, runs))
        .collect();
    groups.sort_by_key(|g| (task_rank(&g.task), method_rank(&g.method)));
    let get = |t: &str, m: &str| groups.iter().find(|g| g.task == t && g.method == m);
    let mut tasks: Vec<String> = Vec::new();
    for g in &groups {
        if !tasks.contains(&g.task) {
            tasks.push(g.task.clone());
        }
    }

    // Pictures: per task the from-scratch methods; per transferred method scratch vs cube.
    let mut pictures = Vec::new();
    for t in &tasks {
        let scratch: Vec<Curve> = groups
            .iter()
            .filter(|g| &g.task == t && !g.method.ends_with(TRANSFER_SUFFIX))
            .map(to_curve)
            .collect();
        if !scratch.is_empty() {
            let p = dir.join(format!("curves-{t}.png"));
            success_curves(
                &p,
                &format!("{t}: success, mean and 95% t-interval over seeds"),
                &scratch,
            )?;
            pictures.push(p);
        }
        let mut transfer = Vec::new();
        for g in groups.iter().filter(|g| &g.task == t) {
            if let Some(base) = g.method.strip_suffix(TRANSFER_SUFFIX) {
                if let Some(s) = get(t, base) {
                    transfer.push(to_curve(s));
                }
                transfer.push(to_curve(g));
            }
        }
        if !transfer.is_empty() {
            let p = dir.join(format!("transfer-{t}.png"));
            success_curves(
                &p,
                &format!("{t}: from scratch and from the cube's LCS (95% t-interval)"),
                &transfer,
            )?;
            pictures.push(p);
        }
    }

    let ours = |g: Option<&Group>, peak: bool| match g {
        Some(g) if peak => pct(g.peak_mean, g.peak_ci95, g.seeds),
        Some(g) => pct(g.final_mean, g.final_ci95, g.seeds),
        None => "–".into(),
    };
    let mut md = String::new();
    let goals = eval_goals(dir);
    md.push_str(&format!(
        "Success rate (%): mean ± half-width of the 95% t-interval over seeds (number of seeds in brackets), \
         each model evaluated on {goals} fixed goals during training; peak = each seed's best evaluation, \
         final = its last. The paper: 10 seeds, 1000 goals.\n\n"
    ));
    // Table I.
    let objects: Vec<&String> = tasks.iter().filter(|t| *t != CUBE).collect();
    if !objects.is_empty() {
        md.push_str("## Table I: the objects, violation loss only against LCS-RL\n\n");
        md.push_str(
            "| object | | peak, L_vio only | peak, LCS-RL | final, L_vio only | final, LCS-RL |\n",
        );
        md.push_str("|---|---|---|---|---|---|\n");
        for t in &objects {
            let paper = PAPER_TABLE1.iter().find(|(n, _)| n == t).map(|(_, v)| v);
            let p = |k: usize| {
                paper
                    .map(|v| format!("{:.1} ± {:.1}", v[k].0, v[k].1))
                    .unwrap_or("–".into())
            };
            md.push_str(&format!(
                "| {} | paper | {} | {} | {} | {} |\n",
                t.replace('-', " "),
                p(0),
                p(1),
                p(2),
                p(3)
            ));
            let (v, l) = (get(t, "vio"), get(t, "lcs-rl"));
            md.push_str(&format!(
                "| | ours | {} | {} | {} | {} |\n",
                ours(v, true),
                ours(l, true),
                ours(v, false),
                ours(l, false)
            ));
        }
        md.push('\n');
    }
    // Fig. 3: the cube.
    if tasks.iter().any(|t| t == CUBE) {
        md.push_str("## Fig. 3: the cube\n\n");
        md.push_str("| method | paper | ours: peak | ours: final | minutes of data |\n|---|---|---|---|---|\n");
        for g in groups.iter().filter(|g| g.task == CUBE) {
            let paper = PAPER_CUBE
                .iter()
                .find(|(n, _)| *n == g.method)
                .map(|(_, s)| *s)
                .unwrap_or("–");
            md.push_str(&format!(
                "| {} | {paper} | {} | {} | {:.1} |\n",
                method_name(&g.method),
                ours(Some(g), true),
                ours(Some(g), false),
                g.final_minutes
            ));
        }
        md.push('\n');
    }
    // Fig. 4: transfer.
    let transfers: Vec<&Group> = groups
        .iter()
        .filter(|g| g.method.ends_with(TRANSFER_SUFFIX))
        .collect();
    if !transfers.is_empty() {
        md.push_str("## Fig. 4: transfer from the cube's learned LCS (same seed)\n\n");
        md.push_str("The paper: starting from the cube's model speeds up every object and ends higher on all but the sugar box. \
                     \"Mean over the run\" averages each seed's evaluations (higher = learns faster).\n\n");
        md.push_str("| object | method | peak: scratch | peak: from cube | final: scratch | final: from cube | mean over the run: scratch | from cube |\n");
        md.push_str("|---|---|---|---|---|---|---|---|\n");
        for g in transfers {
            let base = g.method.trim_end_matches(TRANSFER_SUFFIX);
            let s = get(&g.task, base);
            let mean = |g: Option<&Group>| {
                g.map(|g| pct(g.curve_mean, g.curve_mean_ci95, g.seeds))
                    .unwrap_or("–".into())
            };
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
                g.task.replace('-', " "),
                method_name(base),
                ours(s, true),
                ours(Some(g), true),
                ours(s, false),
                ours(Some(g), false),
                mean(s),
                mean(Some(g))
            ));
        }
        md.push('\n');
    }
    if !unfinished.is_empty() {
        md.push_str(&format!(
            "Not included (unfinished): {}\n\n",
            unfinished.join(", ")
        ));
    }
    let tables = md.clone();
    let mut full = String::from("# The paper's experiments: our numbers beside the paper's\n\n");
    full.push_str(&md);
    full.push_str("## Curves\n\n");
    for p in &pictures {
        let f = p.file_name().unwrap().to_string_lossy();
        full.push_str(&format!("![{f}]({f})\n\n"));
    }
    lcs::io::write_atomic(&dir.join("table1.md"), full.as_bytes())?;
    let json = &groups;
    lcs::io::write_atomic(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    Ok(Report {
        tables,
        markdown: full,
        pictures,
    })
}

/// The evaluation's goal count of the cells (from their config.toml), e.g. "100" or "6–100".
fn eval_goals(dir: &Path) -> String {
    let mut ns: Vec<i64> = Vec::new();
    for t in sorted_subdirs(dir) {
        for m in sorted_subdirs(&t) {
            for s in sorted_subdirs(&m) {
                let n = std::fs::read_to_string(s.join("config.toml"))
                    .ok()
                    .and_then(|x| x.parse::<toml::Table>().ok())
                    .and_then(|v| v.get("eval")?.get("n_goals")?.as_integer());
                if let Some(n) = n {
                    ns.push(n);
                }
            }
        }
    }
    ns.sort();
    ns.dedup();
    match (ns.first(), ns.last()) {
        (Some(a), Some(b)) if a == b => a.to_string(),
        (Some(a), Some(b)) => format!("{a}–{b}"),
        _ => "?".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(tasks: &str, methods: Option<&str>, seeds: u64) -> PaperArgs {
        PaperArgs {
            seeds,
            out: std::env::temp_dir().join(format!("lcsrl-grid-unit-{}", std::process::id())),
            tasks: Some(tasks.split(',').map(String::from).collect()),
            methods: methods.map(|m| m.split(',').map(String::from).collect()),
            jobs: None,
            config_dir: None,
        }
    }

    #[test]
    fn transfer_cells_depend_on_the_cube_cell_of_their_seed() {
        let cells = build_grid(&args("mug", Some("lcs-rl-from-cube"), 2)).unwrap();
        let names: Vec<String> = cells.iter().map(|c| c.name()).collect();
        assert_eq!(
            names,
            [
                "cube/lcs-rl/seed1",
                "cube/lcs-rl/seed2",
                "mug/lcs-rl-from-cube/seed1",
                "mug/lcs-rl-from-cube/seed2"
            ]
        );
        assert_eq!(cells[2].parent, Some(0));
        assert_eq!(cells[3].parent, Some(1));
        assert!(cells[3]
            .config
            .as_ref()
            .unwrap()
            .ends_with("configs/lcs-rl.toml"));
    }

    #[test]
    fn a_task_file_runs_in_a_folder_named_by_its_stem() {
        let cells = build_grid(&args("configs/cube-real-kp3000.toml,mug", Some("vio"), 1)).unwrap();
        let names: Vec<String> = cells.iter().map(|c| c.name()).collect();
        assert_eq!(names, ["cube-real-kp3000/vio/seed1", "mug/vio/seed1"]);
        assert_eq!(cells[0].task, "configs/cube-real-kp3000.toml"); // what lcsrl train gets
        assert!(cells[0]
            .dir(Path::new("/g"))
            .ends_with("cube-real-kp3000/vio/seed1"));
        let clash = build_grid(&args("a/mug.toml,mug", Some("vio"), 1)).unwrap_err();
        assert!(clash.to_string().contains("share the folder"), "{clash}");
    }

    #[test]
    fn the_default_grid_is_the_papers() {
        let cells = build_grid(&args("cube,banana", None, 1)).unwrap();
        let names: Vec<String> = cells.iter().map(|c| c.name()).collect();
        let mut want = vec!["cube/vio/seed1", "cube/lcs-rl/seed1", "cube/ppo/seed1"];
        if "pddm".parse::<Method>().is_ok() {
            want.push("cube/pddm/seed1");
        }
        want.extend([
            "banana/vio/seed1",
            "banana/lcs-rl/seed1",
            "banana/lcs-rl-from-cube/seed1",
        ]);
        assert_eq!(names, want);
        assert_eq!(cells.last().unwrap().parent, Some(1));
    }

    #[test]
    fn a_cell_waits_for_its_parent_and_fails_with_it() {
        // Cells 2 and 3 start from 0 and 1; 0 fails.
        let parents = [None, None, Some(0), Some(1)];
        let order = Mutex::new(Vec::new());
        let st = schedule(
            &parents,
            2,
            |i| {
                order.lock().unwrap().push(("start", i));
                std::thread::sleep(Duration::from_millis(20 * (2 - i.min(2)) as u64));
                order.lock().unwrap().push(("end", i));
                if i == 0 {
                    Status::Failed("boom".into())
                } else {
                    Status::Done {
                        ran: true,
                        secs: 0.0,
                    }
                }
            },
            |i, p| Status::Failed(format!("{i} after {p}")),
        );
        assert!(matches!(&st[0], Status::Failed(w) if w == "boom"));
        assert!(matches!(st[1], Status::Done { .. }));
        assert!(matches!(&st[2], Status::Failed(w) if w == "2 after 0"));
        assert!(matches!(st[3], Status::Done { .. }));
        let order = order.into_inner().unwrap();
        assert!(!order.contains(&("start", 2)), "{order:?}");
        let at = |e| order.iter().position(|x| *x == e).unwrap();
        assert!(at(("end", 1)) < at(("start", 3)), "{order:?}");
        // Both roots ran at once (2 jobs).
        assert!(at(("start", 1)) < at(("end", 0)), "{order:?}");
    }

    #[test]
    fn utc_time_is_formatted() {
        let t = utc_now();
        assert_eq!(t.len(), 20, "{t}");
        assert!(t.starts_with("20") && t.ends_with('Z'), "{t}");
    }

    #[test]
    fn every_grid_method_parses() {
        for m in GRID_METHODS {
            assert_eq!(GridMethod::parse(m).unwrap().label(), m);
        }
    }

    #[test]
    fn bad_methods_are_named() {
        let e = build_grid(&args("cube", Some("vio,sac"), 1)).unwrap_err();
        assert!(format!("{e:#}").contains("sac"), "{e:#}");
        let e = build_grid(&args("cube", Some("ppo-from-cube"), 1)).unwrap_err();
        assert!(format!("{e:#}").contains("ppo-from-cube"), "{e:#}");
        assert!(build_grid(&args("cube", Some("vio"), 0)).is_err());
    }
}
