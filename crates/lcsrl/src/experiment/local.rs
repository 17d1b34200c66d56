//! The local executor: the grid's cells as child processes on this machine, `jobs` at once,
//! a transfer cell only after its cube cell, with a progress bar of the running cells.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

use super::cell::{iterations_done, run_cell, Log, Status};
use super::grid::Cell;

/// Runs every cell of the grid (finished ones are skipped, partial ones resumed), `jobs` at
/// once with `threads` rayon threads each, `exe` being the `lcsrl` binary; one status per cell.
pub fn run_local(
    root: &Path,
    cells: &[Cell],
    jobs: usize,
    threads: usize,
    exe: &Path,
    log: &Log,
    bar: &ProgressBar,
) -> Vec<Status> {
    let running: Mutex<Vec<usize>> = Mutex::new(Vec::new());
    let finished = AtomicBool::new(false);
    let parents: Vec<Option<usize>> = cells.iter().map(|c| c.parent).collect();
    std::thread::scope(|s| {
        // The running cells and their iterations, twice a second.
        s.spawn(|| {
            while !finished.load(Ordering::Relaxed) {
                let msg: Vec<String> = running
                    .lock()
                    .unwrap()
                    .iter()
                    .map(|&i| {
                        let c = &cells[i];
                        format!("{} it {}", c.name(), iterations_done(&c.dir(root)))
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
                let r = run_cell(root, cells, i, threads, exe, log);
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
    })
}

/// The progress bar of an experiment of `n` cells.
pub fn progress_bar(n: usize) -> ProgressBar {
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "experiment [{bar:30}] {pos}/{len} cells  {elapsed_precise}  {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

/// Runs every cell on `jobs` threads, a cell only once its parent (the cube cell it starts
/// from) is done, in index order otherwise; a cell whose parent failed is not run but
/// given `parent_failed(cell, parent)`.
pub fn schedule(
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
