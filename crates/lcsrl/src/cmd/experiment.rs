//! `lcsrl experiment`: the command line of the experiment engine ([`crate::experiment`]):
//! `paper` runs the grid (locally, or submits it to Slurm), `status` tells where each cell
//! stands, `report` writes the report, `cell` trains one cell (what a Slurm job runs).

use crate::{out, outln};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::ProgressBar;

use crate::experiment::cell::{run_cell, Log, Status};
use crate::experiment::grid::{
    build_grid, find_cell, load_grid, merge_grid, save_grid, Cell, GridSpec, GRID_METHODS,
};
use crate::experiment::local::{progress_bar, run_local};
use crate::experiment::report::report;
use crate::experiment::slurm::{check_sbatch_args, read_sbatch_file, submit, SlurmOptions};
use crate::experiment::status::{status, Standing};

#[derive(Subcommand, Debug)]
pub enum ExperimentCmd {
    /// Run the paper's grid (resumable: finished cells are skipped), then write the report;
    /// with --executor slurm, submit its cells as Slurm jobs and return.
    Paper(PaperArgs),
    /// Where each cell of DIR stands: done, running, pending, failed, not started (from the
    /// run folders, the experiment log and the Slurm queue).
    Status {
        /// The experiment folder.
        dir: PathBuf,
    },
    /// Regenerate only the report of DIR (curves, table1.md) from its finished cells.
    Report {
        /// The experiment folder.
        dir: PathBuf,
    },
    /// Train one cell of DIR's grid as the local executor does (what a Slurm job runs).
    Cell {
        /// The experiment folder.
        dir: PathBuf,
        /// The cell: <task>/<method>/seed<k>.
        name: String,
    },
}

/// Where the grid's cells run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Executor {
    /// Child processes on this machine, --jobs at once; returns when all are done.
    Local,
    /// Slurm jobs (sbatch; array jobs per task and method); returns after submitting.
    Slurm,
}

#[derive(Args, Debug)]
pub struct PaperArgs {
    /// Seeds per cell: N (seeds 1..=N), A-B, or a list of either (1-5,8). The seed protocol
    /// (docs/seeds.md): choose settings on tuning seeds (101 and up), report seeds 1-10.
    #[arg(long, value_name = "N|A-B,...", value_parser = crate::opts::seed_set)]
    pub seeds: crate::opts::Seeds,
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
    /// Configurations per method: the first of <method>-<task>.toml, <method>.toml,
    /// <base>-<task>.toml, <base>.toml found here (e.g. experiments/untouched-seeds/push holds lcs-rl.toml);
    /// otherwise the built-in one (configs/paper/<base>.toml, configs/pddm-30min.toml; written
    /// to DIR/configs/<base>.toml).
    #[arg(long, value_name = "DIR")]
    pub config_dir: Option<PathBuf>,
    /// Goals of each trained cell's final evaluation (its final model with the run's task, MPC
    /// settings and bounds on goal set 100, cached as CELL/final_eval.json; Table I of the
    /// report). The paper's: 1000.
    #[arg(long, value_name = "N", default_value_t = crate::experiment::final_eval::GOALS, value_parser = crate::opts::count(1, 100_000))]
    pub final_goals: usize,
    /// Where the cells run.
    #[arg(long, value_enum, default_value = "local")]
    pub executor: Executor,
    /// Local executor: cells run at once [default: the number of cores]; each gets
    /// cores/jobs rayon threads.
    #[arg(long, value_name = "N", value_parser = crate::opts::count(1, 1024))]
    pub jobs: Option<usize>,
    /// Slurm executor: CPUs per cell (sbatch --cpus-per-task; the cell's rayon threads).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = crate::opts::count(1, 1024))]
    pub cpus_per_cell: usize,
    /// Slurm executor: an sbatch option passed through to every job (repeatable), e.g.
    /// --sbatch=--partition=cpu --sbatch=--time=01:00:00.
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// Slurm executor: a file of sbatch options (one or more per line, # comments, #SBATCH
    /// lines as in a job script), before the --sbatch ones.
    #[arg(long, value_name = "FILE")]
    pub sbatch_file: Option<PathBuf>,
}

pub fn run(c: ExperimentCmd) -> Result<()> {
    match c {
        ExperimentCmd::Paper(a) => paper(a),
        ExperimentCmd::Status { dir } => print_status(&dir),
        ExperimentCmd::Report { dir } => {
            let r = report(&dir)?;
            out!("{}", r.markdown);
            Ok(())
        }
        ExperimentCmd::Cell { dir, name } => cell(&dir, &name),
    }
}

fn paper(args: PaperArgs) -> Result<()> {
    let wall = Instant::now();
    let slurm = executor_options(&args)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let spec = GridSpec {
        seeds: args.seeds.0.clone(),
        out: args.out.clone(),
        tasks: args.tasks.clone(),
        methods: args.methods.clone(),
        config_dir: args.config_dir.clone(),
        final_goals: args.final_goals,
    };
    let cells = build_grid(&spec)?;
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
    // One experiment at a time into a folder (while it runs here or submits); the grid.json
    // of earlier ones is extended, not replaced.
    let _lock = crate::files::RunLock::acquire_experiment(&args.out)?;
    save_grid(&args.out, &merge_grid(&args.out, &cells)?)?;

    if let Some(opts) = slurm {
        return paper_on_slurm(&args, &cells, &opts);
    }

    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let jobs = args.jobs.unwrap_or(cores).max(1).min(cells.len());
    let threads = (cores / jobs).max(1);
    let exe = std::env::current_exe().context("the lcsrl binary's own path")?;
    let bar = progress_bar(cells.len());
    let log = Log::open(&args.out, bar.clone())?;
    log.event(&format!(
        "experiment: {} cells (seeds {}; tasks {}), {jobs} at once, {threads} rayon thread(s) each, in {}",
        cells.len(),
        seed_list(&args.seeds.0),
        tasks.join(", "),
        args.out.display()
    ));
    let st = run_local(&args.out, &cells, jobs, threads, &exe, &log, &bar);
    bar.finish_and_clear();

    print_local_summary(&args, &cells, &st, jobs, threads, wall)
}

/// The Slurm executor's options, checked (`None` for the local executor, whose own options
/// are checked too): everything the chosen executor reads, before any cell starts.
fn executor_options(args: &PaperArgs) -> Result<Option<SlurmOptions>> {
    Ok(match args.executor {
        Executor::Local => {
            if !args.sbatch.is_empty() || args.sbatch_file.is_some() {
                bail!("--sbatch and --sbatch-file are options of --executor slurm");
            }
            None
        }
        Executor::Slurm => {
            if args.jobs.is_some() {
                bail!("--jobs is an option of the local executor (Slurm runs what its cluster has room for; --cpus-per-cell sets each cell's CPUs)");
            }
            let mut sbatch_args = match &args.sbatch_file {
                Some(f) => read_sbatch_file(f).context("--sbatch-file")?,
                None => Vec::new(),
            };
            sbatch_args.extend(args.sbatch.iter().cloned());
            check_sbatch_args(&sbatch_args)?;
            let exe = std::env::current_exe().context("the lcsrl binary's own path")?;
            Some(SlurmOptions {
                exe,
                cpus_per_cell: args.cpus_per_cell,
                sbatch_args,
            })
        }
    })
}

/// Submits the grid's cells to Slurm and prints what was submitted.
fn paper_on_slurm(args: &PaperArgs, cells: &[Cell], opts: &SlurmOptions) -> Result<()> {
    let log = Log::open(&args.out, ProgressBar::hidden())?;
    let s = submit(&args.out, cells, opts, &log)?;
    let n_sub: usize = s.submitted.iter().map(|b| b.cells.len()).sum();
    outln!(
        "== lcsrl experiment paper --executor slurm: {}",
        args.out.display()
    );
    outln!(
        "cells           {} total: {} done, {} already queued, {n_sub} submitted now",
        cells.len(),
        s.done.len(),
        s.queued.len()
    );
    for b in &s.submitted {
        let c = &cells[b.cells[0]];
        let seeds: Vec<String> = b.cells.iter().map(|&i| cells[i].seed.to_string()).collect();
        outln!(
            "job {:<11} {}/{} seeds {}{}",
            b.job,
            crate::cmd::train::task_label(&c.task),
            c.method.label(),
            seeds.join(","),
            b.dependency
                .as_ref()
                .map(|d| format!("  after {d}"))
                .unwrap_or_default()
        );
    }
    for (i, j) in &s.queued {
        outln!("queued          {} (job {j})", cells[*i].name());
    }
    outln!(
        "next            lcsrl experiment status {0}; once all are done: lcsrl experiment report {0}",
        args.out.display()
    );
    Ok(())
}

/// The local executor's one-screen summary: cells trained, skipped and failed, wall time,
/// the report's tables.
fn print_local_summary(
    args: &PaperArgs,
    cells: &[Cell],
    st: &[Status],
    jobs: usize,
    threads: usize,
    wall: Instant,
) -> Result<()> {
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
    outln!("== lcsrl experiment paper: {}", args.out.display());
    outln!(
        "cells           {} total: {ran} trained now, {skipped} already finished, {} failed",
        cells.len(),
        failed.len()
    );
    outln!(
        "wall            {:.1} min ({jobs} at once, {threads} thread(s) each; {:.1} cell-min trained now)",
        wall.elapsed().as_secs_f64() / 60.0,
        cell_secs / 60.0
    );
    for (n, w) in &failed {
        outln!("FAILED          {n}: {w}");
    }
    match rep {
        Ok(r) => {
            outln!(
                "report          {} and {} picture(s)",
                args.out.join("table1.md").display(),
                r.pictures.len()
            );
            outln!();
            out!("{}", r.tables);
        }
        Err(e) => outln!("report          not written: {e:#}"),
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

/// `lcsrl experiment status DIR`: counts, then every cell that is not done.
fn print_status(dir: &std::path::Path) -> Result<()> {
    let s = status(dir)?;
    let count = |w: &str| s.standing.iter().filter(|x| x.word() == w).count();
    outln!("== lcsrl experiment status: {}", dir.display());
    outln!(
        "cells           {} total: {} done, {} trained (not yet evaluated on the final goals), {} running, {} pending, {} failed, {} not started",
        s.cells.len(),
        count("done"),
        count("trained"),
        count("running"),
        count("pending"),
        count("failed"),
        count("not started")
    );
    if let Some(n) = &s.note {
        outln!("note            {n}");
    }
    for (c, st) in s.cells.iter().zip(&s.standing) {
        let detail = match st {
            Standing::Done => continue,
            Standing::Running(d) | Standing::Pending(d) | Standing::Failed(d) => d.as_str(),
            Standing::Trained => "lcsrl experiment report evaluates it",
            Standing::NotStarted => "",
        };
        outln!("{:<12}    {}  {detail}", st.word(), c.name());
    }
    Ok(())
}

/// `lcsrl experiment cell DIR NAME`: one cell, as the local executor trains it.
fn cell(dir: &std::path::Path, name: &str) -> Result<()> {
    let cells = load_grid(dir)?;
    let i = find_cell(&cells, name)?;
    if let Some(p) = cells[i].parent {
        let pc = &cells[p];
        if !pc.dir(dir).join("model.json").is_file() {
            bail!(
                "{name} starts from {}'s model.json, which is not there yet (its cube cell is not finished)",
                pc.name()
            );
        }
    }
    let threads: usize = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|t| t.parse().ok())
        .filter(|&t| t >= 1)
        .unwrap_or(1);
    let exe = std::env::current_exe().context("the lcsrl binary's own path")?;
    let log = Log::open(dir, ProgressBar::hidden())?;
    match run_cell(dir, &cells, i, threads, &exe, &log) {
        Status::Done { .. } => Ok(()),
        Status::Failed(why) => bail!("{name}: {why}"),
        s => bail!("{name}: ended {s:?}"),
    }
}

/// Seeds as the user writes them: runs of consecutive seeds as A-B.
pub fn seed_list(seeds: &[u64]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < seeds.len() {
        let mut j = i;
        while j + 1 < seeds.len() && seeds[j + 1] == seeds[j] + 1 {
            j += 1;
        }
        out.push(if j > i {
            format!("{}-{}", seeds[i], seeds[j])
        } else {
            seeds[i].to_string()
        });
        i = j + 1;
    }
    out.join(",")
}
