//! The paper's evaluation of a cell (Table I): its final model on 1000 goals of one goal set,
//! with the run's own task, MPC settings and bounds (`lcsrl eval --model RUN/model.json
//! --goals 1000 --seed 100`), written beside the cell as DIR/<cell>/final_eval.json. It is run
//! by the cell itself once trained (so it is parallel and resumable like the cells, under
//! either executor), and by `lcsrl experiment report` for finished cells that lack it. The
//! file is a cache: it names the digest of the model it evaluated, and a model that changed
//! is evaluated again.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{bail, Context, Result};

/// Goals of the final evaluation (the paper's Table I: 1000; `experiment paper --final-goals`).
pub const GOALS: usize = 1000;
/// The final evaluation's goal set (not the training's fixed goals, `eval.seed`).
pub const GOALS_SEED: u64 = 100;
/// The evaluation's file in the cell's folder.
pub const FILE: &str = "final_eval.json";

/// The final model of a run folder: model.json (an LCS) or ensemble.safetensors (PDDM).
pub fn final_model(dir: &Path) -> Option<PathBuf> {
    ["model.json", "ensemble.safetensors"]
        .iter()
        .map(|f| dir.join(f))
        .find(|p| p.is_file())
}

/// FNV-1a (64 bit) of a file's bytes, as 16 hex digits: which model an evaluation is of.
pub fn digest(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    Ok(format!("{h:016x}"))
}

/// DIR's final evaluation, if DIR/final_eval.json evaluates DIR's current final model on the
/// final goal set (on `goals` goals, or any number for `None`).
pub fn cached(dir: &Path, goals: Option<usize>) -> Option<Cached> {
    let model = final_model(dir)?;
    let text = std::fs::read_to_string(dir.join(FILE)).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let n = v["n_goals"].as_u64()? as usize;
    let same = goals.is_none_or(|g| g == n)
        && v["goals_seed"].as_u64() == Some(GOALS_SEED)
        && v["model_digest"].as_str() == digest(&model).ok().as_deref();
    Some(Cached {
        success: v["success_rate"].as_f64().filter(|s| s.is_finite())?,
        goals: n,
    })
    .filter(|_| same)
}

/// A final evaluation found beside its cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cached {
    /// Success rate, a fraction.
    pub success: f64,
    pub goals: usize,
}

/// Evaluates DIR's final model on `goals` goals unless [`cached`]: `exe eval` as a child with
/// `threads` rayon threads, its output appended to DIR/eval.log. Returns the success rate.
pub fn evaluate(dir: &Path, goals: usize, threads: usize, exe: &Path) -> Result<f64> {
    if let Some(c) = cached(dir, Some(goals)) {
        return Ok(c.success);
    }
    let Some(model) = final_model(dir) else {
        bail!("{} holds no final model", dir.display());
    };
    let log_path = dir.join("eval.log");
    let open = || {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .with_context(|| format!("opening {}", log_path.display()))
    };
    let mut cmd = Command::new(exe);
    let status = super::dies_with_parent(&mut cmd)
        .arg("eval")
        .arg("--model")
        .arg(&model)
        .args([
            "--goals",
            &goals.to_string(),
            "--seed",
            &GOALS_SEED.to_string(),
        ])
        .arg("--json")
        .arg(dir.join(FILE))
        .env("RAYON_NUM_THREADS", threads.to_string())
        .stdin(Stdio::null())
        .stdout(open()?)
        .stderr(open()?)
        .status()
        .context("starting lcsrl eval")?;
    if !status.success() {
        bail!(
            "lcsrl eval exited with {status}: {} (see {})",
            super::cell::last_line(&log_path),
            log_path.display()
        );
    }
    cached(dir, Some(goals))
        .map(|c| c.success)
        .with_context(|| {
            format!(
                "lcsrl eval wrote no evaluation of {} to {}",
                model.display(),
                dir.join(FILE).display()
            )
        })
}

/// Evaluates every folder of `dirs` that lacks its final evaluation on `goals` goals, `jobs`
/// at once with `threads` rayon threads each; `done(dir, result)` after each one.
pub fn evaluate_all(
    dirs: &[PathBuf],
    goals: usize,
    jobs: usize,
    threads: usize,
    exe: &Path,
    done: impl Fn(&Path, &Result<f64>) + Sync,
) {
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(dirs.len()) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(d) = dirs.get(i) else { break };
                let r = evaluate(d, goals, threads, exe);
                done(d, &r);
            });
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_digest_names_the_bytes() {
        let d = std::env::temp_dir().join(format!("lcsrl-digest-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let (a, b) = (d.join("a"), d.join("b"));
        std::fs::write(&a, b"").unwrap();
        // FNV-1a's offset basis for no bytes; one byte changes it.
        assert_eq!(digest(&a).unwrap(), "cbf29ce484222325");
        std::fs::write(&b, b"a").unwrap();
        assert_eq!(digest(&b).unwrap(), "af63dc4c8601ec8c");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
