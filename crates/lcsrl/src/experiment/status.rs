//! Where each cell of an experiment stands, from its run folder, a live local trainer, the
//! experiment log and (for cells submitted to Slurm) the scheduler.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;

use super::cell::{cell_state, live_trainer, CellState};
use super::grid::{load_grid, Cell};
use super::slurm::{is_active, load_jobs, queue};

/// A cell's standing.
#[derive(Clone, Debug, PartialEq)]
pub enum Standing {
    Done,
    /// Trained, its final model not (or no longer) evaluated on the grid's goals
    /// (`CELL/final_eval.json`; `lcsrl experiment report DIR` evaluates it).
    Trained,
    /// Training now: where (`Slurm job 12_3`, `process 4242`) and its progress.
    Running(String),
    /// Waiting in the scheduler's queue: the job and its state.
    Pending(String),
    /// Not finished and nothing is running it: why (the job's end state, the log's FAILED).
    Failed(String),
    NotStarted,
}

impl Standing {
    pub fn word(&self) -> &'static str {
        match self {
            Standing::Done => "done",
            Standing::Trained => "trained",
            Standing::Running(_) => "running",
            Standing::Pending(_) => "pending",
            Standing::Failed(_) => "failed",
            Standing::NotStarted => "not started",
        }
    }
}

/// Every cell of DIR's grid with its standing, and a note when the scheduler could not be
/// asked.
pub struct ExperimentStatus {
    pub cells: Vec<Cell>,
    pub standing: Vec<Standing>,
    pub note: Option<String>,
}

/// The last FAILED line of experiment.log for each cell name.
fn failures(root: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let text = std::fs::read_to_string(root.join("experiment.log")).unwrap_or_default();
    for line in text.lines() {
        // "<time> <event> <name>...": the cell's latest event decides.
        let mut w = line.splitn(4, ' ');
        let (_, _, ev, rest) = (w.next(), w.next(), w.next(), w.next().unwrap_or(""));
        let name = rest
            .split([' ', ':'])
            .next()
            .unwrap_or("")
            .trim_end_matches(':');
        match ev {
            Some("FAILED") => {
                let why = rest.split_once(": ").map(|x| x.1).unwrap_or("").to_string();
                out.insert(name.to_string(), why);
            }
            Some("start" | "resume" | "done" | "skip") => {
                out.remove(name);
            }
            _ => {}
        }
    }
    out
}

/// The standing of every cell of DIR's grid (DIR/grid.json).
pub fn status(root: &Path) -> Result<ExperimentStatus> {
    let cells = load_grid(root)?;
    let jobs = load_jobs(root)?;
    let (q, note) = if jobs.is_empty() {
        (BTreeMap::new(), None)
    } else {
        match queue() {
            Ok(q) => (q, None),
            Err(e) => (
                BTreeMap::new(),
                Some(format!(
                    "the Slurm queue could not be read ({e:#}); jobs judged by their folders only"
                )),
            ),
        }
    };
    let failed = failures(root);
    let mut standing = Vec::with_capacity(cells.len());
    for c in &cells {
        let dir = c.dir(root);
        let state = match cell_state(&dir, None) {
            Ok(s) => s,
            Err(e) => {
                standing.push(Standing::Failed(format!("{e:#}")));
                continue;
            }
        };
        let progress = match &state {
            CellState::Partial { iter, total } => format!(", iteration {iter}/{total}"),
            _ => String::new(),
        };
        let job = jobs.get(&c.name());
        let job_state = job.and_then(|j| q.get(j));
        let s = if state == CellState::Finished {
            if super::final_eval::cached(&dir, Some(c.final_goals)).is_some() {
                Standing::Done
            } else {
                Standing::Trained
            }
        } else if let (Some(j), Some(js)) = (job, job_state.filter(|s| is_active(s))) {
            match js.as_str() {
                "RUNNING" | "COMPLETING" | "CONFIGURING" | "STAGE_OUT" | "SIGNALING" => {
                    Standing::Running(format!("Slurm job {j}{progress}"))
                }
                s => Standing::Pending(format!("Slurm job {j} {s}")),
            }
        } else if let Some(who) = live_trainer(&dir) {
            Standing::Running(format!("{who}{progress}"))
        } else if let (Some(j), Some(js)) = (job, job_state) {
            Standing::Failed(format!("Slurm job {j} ended {js}{progress}"))
        } else if let Some(j) = job.filter(|_| note.is_none()) {
            Standing::Failed(format!("Slurm job {j} left the queue unfinished{progress}"))
        } else if let Some(why) = failed.get(&c.name()) {
            Standing::Failed(format!("{why}{progress}"))
        } else if let CellState::Partial { iter, total } = state {
            Standing::Failed(format!("stopped at iteration {iter}/{total}"))
        } else {
            Standing::NotStarted
        };
        standing.push(s);
    }
    Ok(ExperimentStatus {
        cells,
        standing,
        note,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::cell::Log;

    #[test]
    fn the_logs_latest_event_per_cell_decides_a_failure() {
        let d = std::env::temp_dir().join(format!("lcsrl-status-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let _ = std::fs::remove_file(d.join("experiment.log"));
        // Written as the executors write it.
        let log = Log::open(&d, indicatif::ProgressBar::hidden()).unwrap();
        log.event("start cube/vio/seed1");
        log.event("FAILED cube/vio/seed1: lcsrl train exited with 9: x");
        log.event("FAILED mug/vio/seed2: its cube cell cube/vio/seed2 failed");
        log.event("resume mug/vio/seed2 at iteration 3/9");
        let f = failures(&d);
        assert_eq!(
            f.get("cube/vio/seed1").map(String::as_str),
            Some("lcsrl train exited with 9: x")
        );
        assert!(!f.contains_key("mug/vio/seed2"), "{f:?}");
    }
}
