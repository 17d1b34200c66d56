//! The files a command writes: run folders (what may be written into, one writer at a time)
//! and output files (checked writable before the long work starts).
//!
//! Folder rules of `lcsrl train --out DIR`:
//!
//! - DIR may be missing, empty (apart from [`INCIDENTAL`] files), or hold a run of ours: a
//!   `config.toml` whose first line is [`CONFIG_HEADER`] (every run folder has had it). Anything
//!   else is refused, naming what is there.
//! - The process that writes DIR holds an advisory lock (`flock`) on `DIR/train.lock`, where it
//!   records its pid, host, start time and command line; a second writer is refused with that
//!   record. The kernel drops the lock when the process ends, also when it is killed; the
//!   file stays (it is only ever read while locked, to name the holder).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

/// The lock file of a run folder.
pub const LOCK_FILE: &str = "train.lock";

/// The lock file of an experiment folder.
pub const EXPERIMENT_LOCK: &str = "experiment.lock";

/// The first line of every `config.toml` that `lcsrl train` writes: what marks a run folder.
pub const CONFIG_HEADER: &str = "# lcsrl train: the fully resolved configuration of this run.";

/// Files that do not make a folder non-empty: the lock, and what `lcsrl experiment` puts
/// into a cell's folder before its `lcsrl train` starts (`train.log`, `running.pid`).
pub const INCIDENTAL: [&str; 3] = [LOCK_FILE, "train.log", "running.pid"];

/// What `--out DIR` holds.
#[derive(Debug, PartialEq)]
pub enum Folder {
    Missing,
    /// No entries, or only [`INCIDENTAL`] ones.
    Empty,
    /// A run folder of ours, with or without a checkpoint.
    Run {
        checkpoint: bool,
    },
    /// Something else: its entries (sorted; folders with a trailing `/`).
    Foreign(Vec<String>),
}

/// What `dir` holds, for `lcsrl train --out dir`; a file (not a folder) is an error.
pub fn inspect_run_folder(dir: &Path) -> Result<Folder> {
    let meta = match std::fs::metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Folder::Missing),
        Err(e) => bail!("--out {}: {e}", dir.display()),
        Ok(m) => m,
    };
    if !meta.is_dir() {
        bail!("--out {}: is a file, not a folder", dir.display());
    }
    let mut names = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("--out {}", dir.display()))? {
        let e = e.with_context(|| format!("--out {}", dir.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if INCIDENTAL.contains(&name.as_str()) {
            continue;
        }
        let is_dir = e.file_type().map(|t| t.is_dir()).unwrap_or(false);
        names.push(if is_dir { format!("{name}/") } else { name });
    }
    names.sort();
    if names.is_empty() {
        return Ok(Folder::Empty);
    }
    if is_our_config(&dir.join("config.toml")) {
        return Ok(Folder::Run {
            checkpoint: dir.join("checkpoint.json").is_file(),
        });
    }
    Ok(Folder::Foreign(names))
}

/// Whether `p` is a `config.toml` written by `lcsrl train` (its first line is the header).
fn is_our_config(p: &Path) -> bool {
    std::fs::read_to_string(p)
        .map(|t| t.lines().next() == Some(CONFIG_HEADER))
        .unwrap_or(false)
}

/// The refusal of a foreign folder, naming (up to eight of) its entries.
pub fn foreign_folder_error(dir: &Path, found: &[String]) -> anyhow::Error {
    let shown: Vec<&str> = found.iter().take(8).map(String::as_str).collect();
    let more = match found.len().saturating_sub(shown.len()) {
        0 => String::new(),
        n => format!(" and {n} more"),
    };
    let config = if found.iter().any(|n| n == "config.toml") {
        " (its config.toml was not written by lcsrl train)"
    } else {
        ""
    };
    anyhow::anyhow!(
        "--out {} holds files that are not an lcsrl run{config}: {}{more}; \
         train writes only into a new or empty folder or into a run folder of its own; \
         choose another --out",
        dir.display(),
        shown.join(", ")
    )
}

/// Who holds a run folder's lock (recorded in the lock file).
#[derive(Debug, Serialize, Deserialize)]
pub struct Holder {
    pub pid: u32,
    pub host: String,
    /// UTC, `YYYY-MM-DD hh:mm:ssZ`.
    pub started: String,
    pub command: String,
}

impl Holder {
    fn this_process() -> Self {
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .or_else(|_| std::fs::read_to_string("/etc/hostname"))
            .map(|h| h.trim().to_string())
            .ok()
            .filter(|h| !h.is_empty())
            .or_else(|| std::env::var("HOSTNAME").ok())
            .unwrap_or_else(|| "?".into());
        Self {
            pid: std::process::id(),
            host,
            started: utc_now(),
            command: std::env::args().collect::<Vec<_>>().join(" "),
        }
    }
}

/// The exclusive lock on a run folder, held until this value is dropped or the process ends.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

impl RunLock {
    /// The run folder's lock (`lcsrl train --out DIR`).
    pub fn acquire(dir: &Path) -> Result<RunLock> {
        Self::acquire_file(
            dir,
            LOCK_FILE,
            "--out",
            "lcsrl train",
            "a second writer would mix two runs in one folder: wait for it to end, or end it and then --resume",
        )
    }

    /// An experiment folder's lock (`lcsrl experiment paper --out DIR`), held while its cells
    /// run here or are submitted: two experiments on one folder would run the same cells twice.
    pub fn acquire_experiment(dir: &Path) -> Result<RunLock> {
        Self::acquire_file(
            dir,
            EXPERIMENT_LOCK,
            "--out",
            "lcsrl experiment",
            "a second experiment into the same folder would run the same cells twice: wait for it to \
             end (`lcsrl experiment status DIR`), or give another --out",
        )
    }

    fn acquire_file(
        dir: &Path,
        name: &str,
        option: &str,
        holder: &str,
        advice: &str,
    ) -> Result<RunLock> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{option} {}: cannot create the folder", dir.display()))?;
        let path = dir.join(name);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| {
                format!(
                    "{option} {}: cannot write {}",
                    dir.display(),
                    path.display()
                )
            })?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let text = std::fs::read_to_string(&path).unwrap_or_default();
                let who = match serde_json::from_str::<Holder>(&text) {
                    Ok(h) => format!(
                        "{holder} (pid {} on {}, since {}: {})",
                        h.pid, h.host, h.started, h.command
                    ),
                    Err(_) => "another process (it recorded no details)".to_string(),
                };
                bail!(
                    "{option} {} is in use: {who} holds its lock {}; {advice}",
                    dir.display(),
                    path.display()
                );
            }
            Err(std::fs::TryLockError::Error(e)) => {
                bail!(
                    "{option} {}: cannot lock {}: {e}",
                    dir.display(),
                    path.display()
                )
            }
        }
        let record = serde_json::to_string(&Holder::this_process())? + "\n";
        file.set_len(0)
            .and_then(|_| file.write_all(record.as_bytes()))
            .and_then(|_| file.flush())
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(RunLock { _file: file })
    }
}

/// Checks, before the long work, that the command will be able to write `path` at its end:
/// not a folder, its folder exists or can be made, a file can be created there (the writes
/// are atomic: a temporary file beside it, then a rename), and an existing `path` is
/// writable. `option` names the option in the message (e.g. `--json`).
pub fn check_writable_file(path: &Path, option: &str) -> Result<()> {
    let shown = path.display();
    if path.as_os_str().is_empty() {
        bail!("{option}: an empty path");
    }
    if path.is_dir() {
        bail!("{option} {shown}: is a folder; give a file name");
    }
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| {
        format!(
            "{option} {shown}: cannot create its folder {}",
            dir.display()
        )
    })?;
    probe(dir).with_context(|| format!("{option} {shown}: cannot write in {}", dir.display()))?;
    if path.exists() {
        OpenOptions::new()
            .append(true)
            .open(path)
            .with_context(|| format!("{option} {shown}: exists and cannot be written"))?;
    }
    Ok(())
}

/// The files `lcsrl train` keeps in a run folder: a command's output may not land on one.
pub const RUN_FILES: [&str; 8] = [
    "checkpoint.json",
    "config.toml",
    "model.json",
    "metrics.jsonl",
    "policy.json",
    "task.toml",
    LOCK_FILE,
    "train.log",
];

/// Refuses, before the work, outputs that would overwrite one of the command's inputs, another
/// of its outputs, or a run's own files (those of [`RUN_FILES`] in a run folder, anything in
/// its `models/`). Each is `(option, path)`; paths are compared as the files they name
/// (`a/../b.json` is `b.json`, a link is its target).
pub fn check_outputs(outputs: &[(&str, &Path)], inputs: &[(&str, &Path)]) -> Result<()> {
    let id = |p: &Path| -> std::path::PathBuf {
        if let Ok(c) = p.canonicalize() {
            return c;
        }
        let parent = p.parent().filter(|q| !q.as_os_str().is_empty());
        let dir = parent.unwrap_or(Path::new("."));
        match (dir.canonicalize(), p.file_name()) {
            (Ok(d), Some(f)) => d.join(f),
            _ => std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf()),
        }
    };
    for (i, (o, op)) in outputs.iter().enumerate() {
        let oid = id(op);
        for (inp, ip) in inputs {
            if id(ip) == oid {
                bail!(
                    "{o} {}: is the {inp} file this command reads; write to another file",
                    op.display()
                );
            }
        }
        for (o2, p2) in &outputs[..i] {
            if id(p2) == oid {
                bail!(
                    "{o} {} and {o2} {}: the same file; give each its own",
                    op.display(),
                    p2.display()
                );
            }
        }
        let dir = oid.parent().unwrap_or(Path::new("/"));
        let name = oid.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let in_models = dir.file_name().is_some_and(|n| n == "models")
            && dir
                .parent()
                .is_some_and(|r| is_our_config(&r.join("config.toml")));
        if in_models || (RUN_FILES.contains(&name) && is_our_config(&dir.join("config.toml"))) {
            bail!(
                "{o} {}: is a file of the run in {}, which this would overwrite; write to another file",
                op.display(),
                if in_models { dir.parent().unwrap_or(dir) } else { dir }.display()
            );
        }
    }
    Ok(())
}

/// Checks that files can be written into folder `dir` (created if missing).
pub fn check_writable_dir(dir: &Path, option: &str) -> Result<()> {
    let shown = dir.display();
    if dir.exists() && !dir.is_dir() {
        bail!("{option} {shown}: is a file, not a folder");
    }
    std::fs::create_dir_all(dir).with_context(|| format!("{option} {shown}: cannot create it"))?;
    probe(dir).with_context(|| format!("{option} {shown}: cannot write in it"))
}

/// Creates and removes a file in `dir`.
fn probe(dir: &Path) -> std::io::Result<()> {
    let p = dir.join(format!(".lcsrl-probe-{}", std::process::id()));
    OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(&p)?;
    std::fs::remove_file(&p)
}

/// The time as `YYYY-MM-DD hh:mm:ssZ` (UTC).
pub fn utc_now() -> String {
    let f = time::macros::format_description!("[year]-[month]-[day] [hour]:[minute]:[second]Z");
    time::OffsetDateTime::now_utc()
        .format(&f)
        .unwrap_or_else(|_| "????-??-?? ??:??:??Z".into())
}

/// The holder of `dir`'s run lock when a live process holds it (None: free, or no lock file).
pub fn lock_holder(dir: &Path) -> Option<Holder> {
    let path = dir.join(LOCK_FILE);
    let file = OpenOptions::new().read(true).write(true).open(&path).ok()?;
    match file.try_lock() {
        Ok(()) => None, // free (released when `file` drops)
        Err(_) => {
            let text = std::fs::read_to_string(&path).unwrap_or_default();
            Some(serde_json::from_str(&text).unwrap_or(Holder {
                pid: 0,
                host: "?".into(),
                started: "?".into(),
                command: "?".into(),
            }))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("lcsrl-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn utc_time_is_formatted() {
        let t = utc_now();
        assert_eq!(t.len(), 20, "{t}");
        assert!(t.starts_with("20") && t.ends_with('Z'), "{t}");
    }

    #[test]
    fn folders_are_told_apart() {
        let d = tmp("inspect");
        assert_eq!(inspect_run_folder(&d).unwrap(), Folder::Missing);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("train.log"), "").unwrap();
        assert_eq!(inspect_run_folder(&d).unwrap(), Folder::Empty);
        std::fs::write(d.join("config.toml"), "task = \"cube\"\n").unwrap();
        std::fs::create_dir_all(d.join("models")).unwrap();
        assert_eq!(
            inspect_run_folder(&d).unwrap(),
            Folder::Foreign(vec!["config.toml".into(), "models/".into()])
        );
        std::fs::write(
            d.join("config.toml"),
            format!("{CONFIG_HEADER}\ntask = 1\n"),
        )
        .unwrap();
        assert_eq!(
            inspect_run_folder(&d).unwrap(),
            Folder::Run { checkpoint: false }
        );
        std::fs::write(d.join("checkpoint.json"), "{}").unwrap();
        assert_eq!(
            inspect_run_folder(&d).unwrap(),
            Folder::Run { checkpoint: true }
        );
        assert!(inspect_run_folder(&d.join("config.toml")).is_err());
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_second_lock_is_refused_until_the_first_is_dropped() {
        let d = tmp("lock");
        let a = RunLock::acquire(&d).unwrap();
        let e = format!("{:#}", RunLock::acquire(&d).unwrap_err());
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        drop(a);
        // A child that another test of this process forks holds the lock's descriptor until
        // its exec closes it (close-on-exec): the lock is free again within moments.
        let mut again = RunLock::acquire(&d);
        for _ in 0..100 {
            if again.is_ok() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
            again = RunLock::acquire(&d);
        }
        again.unwrap();
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn unwritable_outputs_are_named() {
        let d = tmp("writable");
        std::fs::create_dir_all(&d).unwrap();
        check_writable_file(&d.join("sub/x.json"), "--json").unwrap();
        assert!(!d.join("sub/x.json").exists());
        let e = check_writable_file(&d, "--json").unwrap_err().to_string();
        assert!(e.contains("--json") && e.contains("is a folder"), "{e}");
        std::fs::write(d.join("f"), "").unwrap();
        let e = format!(
            "{:#}",
            check_writable_file(&d.join("f/x.json"), "--out").unwrap_err()
        );
        assert!(
            e.contains("--out") && e.contains("cannot create its folder"),
            "{e}"
        );
        assert!(check_writable_dir(&d.join("f"), "--out").is_err());
        check_writable_dir(&d.join("new"), "--out").unwrap();
        std::fs::remove_dir_all(&d).ok();
    }
}
