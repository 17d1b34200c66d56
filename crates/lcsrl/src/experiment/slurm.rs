//! The Slurm executor: the grid's cells as Slurm array jobs, one array per (task, method) over
//! its seeds (the array index is the seed), each element running `lcsrl experiment cell DIR
//! <task>/<method>/seed<k>`, which trains the cell exactly as the local executor does (fresh,
//! resumed from its checkpoint, or skipped when finished). A transfer cell waits for the cube
//! cell of its seed: `aftercorr` on the cube array submitted with it, `afterok` on an element
//! queued by an earlier submission. Submitting returns at once; DIR/slurm/jobs.json records
//! each cell's job (`<array>_<seed>`), so that a second submission skips what is done or
//! queued and resubmits the rest (a cancelled or failed cell resumes from its checkpoint), and
//! `lcsrl experiment status DIR` asks the scheduler about them.
//!
//! ```text
//! DIR/slurm/<task>-<method>.sh                 the job script of the cells of (task, method)
//! DIR/slurm/logs/<task>-<method>-seed<k>.out   a cell's job output (the cell's train.log
//!                                              holds the training's own)
//! DIR/slurm/jobs.json                          cell name → Slurm job id
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use super::cell::{cell_state, expected_config, live_trainer, CellState, Log};
use super::grid::Cell;
use crate::cmd::train::task_label;

/// How cells are submitted.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// The `lcsrl` binary the jobs run (absolute; on a cluster, on the shared file system).
    pub exe: PathBuf,
    /// CPUs per cell (`--cpus-per-task`; the cell's rayon threads).
    pub cpus_per_cell: usize,
    /// The user's sbatch options (partition, account, time limit, ...), after ours, so that
    /// they win where both set one.
    pub sbatch_args: Vec<String>,
}

/// Reads sbatch options from a file: one or more per line, `#` starts a comment; a line
/// `#SBATCH --opt` (as in a job script) counts as `--opt`.
pub fn read_sbatch_file(p: &Path) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        let line = line.strip_prefix("#SBATCH").unwrap_or(line);
        let line = line.split('#').next().unwrap_or("").trim();
        for w in line.split_whitespace() {
            if !w.starts_with('-') && out.is_empty() {
                bail!(
                    "{}:{}: {w:?} is not an sbatch option (options start with -, e.g. --partition=cpu)",
                    p.display(),
                    k + 1
                );
            }
            out.push(w.to_string());
        }
    }
    Ok(out)
}

/// Checks the user's sbatch options before anything is submitted: they must be options, and
/// must not take over what the executor sets per cell.
pub fn check_sbatch_args(args: &[String]) -> Result<()> {
    const OURS: [&str; 6] = [
        "--array",
        "--dependency",
        "--output",
        "--parsable",
        "--wrap",
        "--chdir",
    ];
    for a in args {
        if let Some(o) = OURS
            .iter()
            .find(|o| a == *o || a.starts_with(&format!("{o}=")))
        {
            bail!("sbatch option {a:?}: {o} is set by the executor for each cell");
        }
        if ["-a", "-d", "-o", "-D"].contains(&a.as_str()) {
            bail!("sbatch option {a:?}: it is set by the executor for each cell");
        }
    }
    if let Some(a) = args.first() {
        if !a.starts_with('-') {
            bail!("sbatch option {a:?}: options start with - (e.g. --partition=cpu)");
        }
    }
    Ok(())
}

fn jobs_file(root: &Path) -> PathBuf {
    root.join("slurm").join("jobs.json")
}

/// DIR/slurm/jobs.json: cell name → job id (empty when nothing was submitted).
pub fn load_jobs(root: &Path) -> Result<BTreeMap<String, String>> {
    let p = jobs_file(root);
    match std::fs::read_to_string(&p) {
        Ok(t) => {
            serde_json::from_str(&t).with_context(|| format!("{}: not a job list", p.display()))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(BTreeMap::new()),
        Err(e) => Err(e).with_context(|| format!("reading {}", p.display())),
    }
}

fn save_jobs(root: &Path, jobs: &BTreeMap<String, String>) -> Result<()> {
    lcs::io::write_atomic(
        &jobs_file(root),
        serde_json::to_string_pretty(jobs)?.as_bytes(),
    )
    .with_context(|| format!("writing {}", jobs_file(root).display()))
}

/// The scheduler's view of this user's jobs: job id (`<array>_<index>` for array elements)
/// → state (PENDING, RUNNING, COMPLETED, FAILED, CANCELLED, TIMEOUT, ...), finished jobs for
/// as long as the cluster keeps them (MinJobAge).
pub fn queue() -> Result<BTreeMap<String, String>> {
    let o = Command::new("squeue")
        .args(["--me", "-h", "-r", "-t", "all", "-o", "%i|%T"])
        .output()
        .context(
            "running squeue (is Slurm installed and SLURM_CONF set? scripts/slurm.sh start)",
        )?;
    if !o.status.success() {
        bail!(
            "squeue failed: {} (is the cluster up? scripts/slurm.sh status)",
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    Ok(String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| {
            let (id, st) = l.trim().split_once('|')?;
            Some((id.to_string(), st.to_string()))
        })
        .collect())
}

/// A job state in which the job will still run or is running.
pub fn is_active(state: &str) -> bool {
    matches!(
        state,
        "PENDING"
            | "RUNNING"
            | "CONFIGURING"
            | "COMPLETING"
            | "REQUEUED"
            | "REQUEUE_FED"
            | "REQUEUE_HOLD"
            | "RESIZING"
            | "SUSPENDED"
            | "STAGE_OUT"
            | "SIGNALING"
    )
}

/// One sbatch call.
#[derive(Clone, Debug)]
pub struct Submitted {
    /// The array's job id.
    pub job: String,
    /// The cells (indices into the grid), in seed order.
    pub cells: Vec<usize>,
    pub dependency: Option<String>,
}

/// What a submission did.
#[derive(Debug, Default)]
pub struct Submission {
    pub submitted: Vec<Submitted>,
    /// Cells found finished.
    pub done: Vec<usize>,
    /// Cells already queued by an earlier submission, with their job ids.
    pub queued: Vec<(usize, String)>,
}

/// How a cell to submit waits for its parent.
#[derive(Clone, Debug, PartialEq)]
enum Wait {
    Nothing,
    /// The parent is in this submission's array of that (task, method) group.
    Array(usize),
    /// The parent is queued as this job (an earlier submission).
    Job(String),
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Submits every cell that is neither finished nor queued. Fails before submitting anything
/// when a cell's folder holds another configuration's run or a live local trainer.
pub fn submit(root: &Path, cells: &[Cell], opts: &SlurmOptions, log: &Log) -> Result<Submission> {
    check_sbatch_args(&opts.sbatch_args)?;
    let root = std::path::absolute(root).context("the experiment folder's absolute path")?;
    let cwd = std::env::current_dir().context("the current folder")?;
    let mut jobs = load_jobs(&root)?;
    let st = standings(&root, cells, &jobs)?;

    let mut out = Submission::default();
    for (i, s) in st.iter().enumerate() {
        match s {
            St::Done => out.done.push(i),
            St::Queued(j) => out.queued.push((i, j.clone())),
            St::Submit => {}
        }
    }
    // Groups of (task, method), in the grid's order (cube cells first).
    let mut groups: Vec<(String, String)> = Vec::new();
    for c in cells {
        let g = (task_label(&c.task).to_string(), c.method.label());
        if !groups.contains(&g) {
            groups.push(g);
        }
    }
    std::fs::create_dir_all(root.join("slurm").join("logs"))
        .with_context(|| format!("creating {}", root.join("slurm/logs").display()))?;
    // The array each cell was submitted in now, by cell index.
    let mut array_of: BTreeMap<usize, usize> = BTreeMap::new();
    for (task, method) in &groups {
        let members: Vec<usize> = (0..cells.len())
            .filter(|&i| {
                st[i] == St::Submit
                    && task_label(&cells[i].task) == task
                    && &cells[i].method.label() == method
            })
            .collect();
        if members.is_empty() {
            continue;
        }
        // Batches by what they wait for.
        let mut batches: Vec<(Wait, Vec<usize>)> = Vec::new();
        for &i in &members {
            let w = match cells[i].parent {
                None => Wait::Nothing,
                Some(p) => match &st[p] {
                    St::Done => Wait::Nothing,
                    St::Queued(j) => Wait::Job(j.clone()),
                    St::Submit => Wait::Array(array_of[&p]),
                },
            };
            match batches.iter_mut().find(|(bw, _)| *bw == w) {
                Some((_, v)) => v.push(i),
                None => batches.push((w, vec![i])),
            }
        }
        let script = job_script(&root, task, method, opts)?;
        for (w, batch) in batches {
            let seeds: Vec<String> = batch.iter().map(|&i| cells[i].seed.to_string()).collect();
            let dependency = match &w {
                Wait::Nothing => None,
                Wait::Array(k) => Some(format!("aftercorr:{}", out.submitted[*k].job)),
                Wait::Job(j) => Some(format!("afterok:{j}")),
            };
            let array = Array {
                task,
                method,
                seeds: &seeds,
                dependency: dependency.as_deref(),
                script: &script,
            };
            let job = sbatch(&root, &cwd, opts, &array)?;
            for &i in &batch {
                jobs.insert(cells[i].name(), format!("{job}_{}", cells[i].seed));
                array_of.insert(i, out.submitted.len());
            }
            save_jobs(&root, &jobs)?;
            log.event(&format!(
                "submitted {task}/{method}/seed{{{}}} as Slurm job {job}{}",
                seeds.join(","),
                dependency
                    .as_ref()
                    .map(|d| format!(" ({d})"))
                    .unwrap_or_default()
            ));
            out.submitted.push(Submitted {
                job,
                cells: batch,
                dependency,
            });
        }
    }
    Ok(out)
}

/// A cell's standing before a submission.
#[derive(Clone, PartialEq)]
enum St {
    Done,
    Queued(String),
    Submit,
}

/// Each cell: done, queued (its job still active in the queue), or to submit; a cell that a
/// process outside this grid's jobs is training is an error.
fn standings(root: &Path, cells: &[Cell], jobs: &BTreeMap<String, String>) -> Result<Vec<St>> {
    let q = queue()?;
    let mut st = Vec::with_capacity(cells.len());
    for c in cells {
        let dir = c.dir(root);
        let expected = expected_config(c).with_context(|| c.name())?;
        if cell_state(&dir, Some(&expected))? == CellState::Finished {
            st.push(St::Done);
            continue;
        }
        match jobs.get(&c.name()) {
            Some(j) if q.get(j).is_some_and(|s| is_active(s)) => st.push(St::Queued(j.clone())),
            _ => {
                if let Some(who) = live_trainer(&dir) {
                    bail!(
                        "{}: {who} is training it outside this grid's jobs; wait for it or end it",
                        c.name()
                    );
                }
                st.push(St::Submit)
            }
        }
    }
    Ok(st)
}

/// DIR/slurm/TASK-METHOD.sh: one array element trains cell TASK/METHOD/seed<index>.
fn job_script(root: &Path, task: &str, method: &str, opts: &SlurmOptions) -> Result<PathBuf> {
    let script = root.join("slurm").join(format!("{task}-{method}.sh"));
    let text = format!(
        "#!/bin/sh\n\
         # Written by `lcsrl experiment paper --executor slurm`: the cells {task}/{method}/seed<k>\n\
         # of this experiment, k = the array index; each trains as a local cell does.\n\
         export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\n\
         exec {} experiment cell {} {}\"${{SLURM_ARRAY_TASK_ID}}\"\n",
        shell_quote(&opts.exe.to_string_lossy()),
        shell_quote(&root.to_string_lossy()),
        shell_quote(&format!("{task}/{method}/seed")),
    );
    lcs::io::write_atomic(&script, text.as_bytes())?;
    Ok(script)
}

/// One array job to submit: the seeds of (task, method), what it waits for, its script.
struct Array<'a> {
    task: &'a str,
    method: &'a str,
    seeds: &'a [String],
    dependency: Option<&'a str>,
    script: &'a Path,
}

/// Submits one array job; returns its id.
fn sbatch(root: &Path, cwd: &Path, opts: &SlurmOptions, a: &Array<'_>) -> Result<String> {
    let (task, method, seeds) = (a.task, a.method, a.seeds);
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable")
        .arg(format!("--job-name=lcsrl/{task}/{method}"))
        .arg(format!("--array={}", seeds.join(",")))
        .arg(format!("--cpus-per-task={}", opts.cpus_per_cell))
        .arg(format!("--chdir={}", cwd.display()))
        .arg(format!(
            "--output={}",
            root.join("slurm")
                .join("logs")
                .join(format!("{task}-{method}-seed%a.out"))
                .display()
        ))
        .arg("--kill-on-invalid-dep=yes");
    if let Some(d) = a.dependency {
        cmd.arg(format!("--dependency={d}"));
    }
    cmd.args(&opts.sbatch_args).arg(a.script);
    let o = cmd
        .output()
        .context("running sbatch (is Slurm installed and SLURM_CONF set?)")?;
    if !o.status.success() {
        bail!(
            "sbatch failed for {task}/{method} seeds {}: {}",
            seeds.join(","),
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    let job = String::from_utf8_lossy(&o.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .to_string();
    if job.is_empty() || !job.chars().all(|c| c.is_ascii_digit()) {
        bail!(
            "sbatch printed no job id: {:?}",
            String::from_utf8_lossy(&o.stdout)
        );
    }
    Ok(job)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sbatch_options_come_from_a_file_and_ours_are_refused() {
        let d = std::env::temp_dir().join(format!("lcsrl-sbatch-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let f = d.join("opts");
        std::fs::write(
            &f,
            "# the lab's defaults\n#SBATCH --partition=cpu\n--time=02:00:00 --account=lab # comment\n\n",
        )
        .unwrap();
        let a = read_sbatch_file(&f).unwrap();
        assert_eq!(a, ["--partition=cpu", "--time=02:00:00", "--account=lab"]);
        check_sbatch_args(&a).unwrap();
        for bad in ["--array=1-3", "--dependency=afterok:1", "-o", "--output=x"] {
            let e = check_sbatch_args(&[bad.to_string()]).unwrap_err();
            assert!(e.to_string().contains(bad), "{e}");
        }
        let e = check_sbatch_args(&["partition=cpu".into()]).unwrap_err();
        assert!(e.to_string().contains("start with -"), "{e}");
        std::fs::write(&f, "partition=cpu\n").unwrap();
        let e = read_sbatch_file(&f).unwrap_err();
        assert!(e.to_string().contains(":1:"), "{e}");
    }

    #[test]
    fn paths_are_quoted_for_the_job_script() {
        assert_eq!(shell_quote("/a b/it's"), r"'/a b/it'\''s'");
    }

    /// The job script run by a real `sh` with a printer for lcsrl: it prints the root and the cell
    /// name exactly, whatever they hold (defence in depth: the grid refuses such labels).
    fn script_says(root: &Path, task: &str) -> String {
        // What the job execs for lcsrl: prints its arguments, one a line, unaltered.
        let say = std::env::temp_dir().join(format!("lcsrl-say-{}.sh", std::process::id()));
        std::fs::write(&say, "#!/bin/sh\nprintf '%s\\n' \"$@\"\n").unwrap();
        std::process::Command::new("chmod")
            .arg("+x")
            .arg(&say)
            .status()
            .unwrap();
        let opts = SlurmOptions {
            exe: say,
            cpus_per_cell: 1,
            sbatch_args: vec![],
        };
        std::fs::create_dir_all(root.join("slurm")).unwrap();
        let script = job_script(root, task, "vio", &opts).unwrap();
        let o = std::process::Command::new("sh")
            .arg(&script)
            .env("SLURM_ARRAY_TASK_ID", "7")
            .current_dir(root)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        #[test]
        fn a_job_script_runs_nothing_its_names_spell(
            name in r#"[a-zA-Z0-9 '"$`;|&()<>*?~!#{}\\\[\]=.é漢-]{1,24}"#
        ) {
            let root = std::env::temp_dir()
                .join(format!("lcsrl-script-{}", std::process::id()))
                .join(format!("a b$(x)'{}", name.len()));
            let said = script_says(&root, &name);
            let want = format!("experiment\ncell\n{}\n{name}/vio/seed7\n", root.display());
            proptest::prop_assert_eq!(said, want);
            // Nothing the name spells ran: the only file the script's folder holds is itself.
            let files: Vec<_> = std::fs::read_dir(&root).unwrap().map(|e| e.unwrap().file_name()).collect();
            proptest::prop_assert_eq!(files, vec![std::ffi::OsString::from("slurm")]);
            let _ = std::fs::remove_dir_all(&root);
        }
    }
}
