//! The experiment engine behind `lcsrl experiment`: the grid of methods × tasks × seeds of the
//! paper's Fig. 3 (the cube: vio, lcs-rl, ppo, pddm), Table I (each YCB object: vio, lcs-rl)
//! and Fig. 4 (each object's lcs-rl started from the cube's learned LCS of the same seed);
//! its execution, resumable, on this machine or as Slurm jobs; each cell's standing; and the
//! report. The parts are separate, so that other front ends drive the same grid:
//!
//! - [`grid`]: the cell list, their folders, configurations and dependencies (DIR/grid.json);
//! - [`cell`]: one cell's state and its training to the end (the one code path every
//!   executor runs);
//! - [`final_eval`]: the paper's evaluation of a trained cell (1000 goals, final_eval.json);
//! - [`local`]: the local executor (child processes, `jobs` at once);
//! - [`slurm`]: the Slurm executor (array jobs, dependencies, resubmission);
//! - [`status`]: where every cell stands;
//! - [`report`]: curves, Table I and the transfer table from the finished cells.
//!
//! Every cell is a normal `lcsrl train` run folder, so a crash of one cell stops nothing else
//! and a killed cell resumes through `train --resume`. Layout of DIR:
//!
//! ```text
//! DIR/<task>/<method>/seed<k>/   a run folder (config.toml, metrics.jsonl, model.json, ...,
//!                                checkpoint.json), train.log, and final_eval.json with
//!                                eval.log (the final model on 1000 goals); <method> is vio, lcs-rl,
//!                                ppo, pddm, or lcs-rl-from-cube / vio-from-cube (transfer)
//! DIR/grid.json                  the cells of every `experiment paper` into DIR (each adds its own)
//! DIR/experiment.lock            held by the `experiment paper` running or submitting (one at a time)
//! DIR/configs/<method>.toml      the built-in configurations (when --config-dir has none)
//! DIR/experiment.log             one line per cell event: start, resume, skip, done, FAILED,
//!                                submitted
//! DIR/slurm/                     job scripts, job outputs and job ids (--executor slurm)
//! DIR/curves-<task>.png          success against minutes of data per method (mean, 95% band)
//! DIR/transfer-<task>.png        from scratch against from the cube's model (Fig. 4)
//! DIR/table1.md                  Table I, the cube's numbers (Fig. 3) and Fig. 4's, beside
//!                                the paper's
//! DIR/summary.json               the same numbers as JSON
//! ```

pub mod cell;

/// A child process (a cell's `lcsrl train`, its final `lcsrl eval`) that dies with this one:
/// the kernel sends it SIGKILL when the thread that started it ends (`PR_SET_PDEATHSIG`), so
/// an experiment killed with -9 leaves no trainer behind to hold its cells' locks, and the
/// same command resumes every cell.
pub fn dies_with_parent(cmd: &mut std::process::Command) -> &mut std::process::Command {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id();
    // SAFETY: between fork and exec only async-signal-safe calls (prctl, getppid).
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent died before prctl took effect: do not start orphaned.
            if libc::getppid() as u32 != parent {
                return Err(std::io::Error::other(
                    "the experiment ended while starting a cell",
                ));
            }
            Ok(())
        })
    }
}
pub mod final_eval;
pub mod grid;
pub mod local;
pub mod report;
pub mod slurm;
pub mod status;
