//! A long evaluation's progress (`lcsrl eval --json FILE`): the goal set runs in chunks of
//! `--chunk-goals` goals, and each finished chunk's episodes and loop timing are appended to
//! FILE.partial, one JSON line per chunk after a header line naming the evaluation (model
//! digest, task, goal set, planner and its settings, bounds). The same command run again after
//! a kill evaluates only the goals not yet there and writes the same record and episodes: an
//! episode is a function of its spec alone, whatever chunk or thread runs it, and the floats
//! round-trip exactly (serde_json's `float_roundtrip`). The file goes once the record is written.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};

use learn::buffer::Episode;
use learn::collect::{EpisodeSpec, StepCpu};

/// Goals per chunk unless `--chunk-goals` says otherwise.
pub const CHUNK_GOALS: usize = 100;

/// What a planner loop gives for a chunk of goals: its episodes, each step's planning wall
/// time (s) where the planner reports it, and the loop's CPU.
pub type ChunkResult = Result<(Vec<Episode>, Vec<f64>, StepCpu)>;

/// One finished chunk, as a line of the journal.
#[derive(Serialize, Deserialize)]
struct Chunk {
    episodes: Vec<Episode>,
    /// Each step's planning wall time (s), where the planner reports it (MPPI).
    plan_wall_s: Vec<f64>,
    steps: usize,
    plan_s: f64,
    env_s: f64,
}

/// The episodes of the whole goal set, in goal order, with the loop's timing.
#[derive(Default)]
pub struct Evaluated {
    pub episodes: Vec<Episode>,
    pub plan_wall_s: Vec<f64>,
    pub cpu: StepCpu,
    /// Goals read back from an earlier process's journal.
    pub resumed: usize,
}

impl Evaluated {
    fn push(&mut self, c: Chunk) {
        self.episodes.extend(c.episodes);
        self.plan_wall_s.extend(c.plan_wall_s);
        self.cpu.add(&StepCpu {
            steps: c.steps,
            plan_s: c.plan_s,
            env_s: c.env_s,
        });
    }
}

/// The journal of an evaluation whose record goes to `json`: `json` with `.partial` appended.
pub fn path_for(json: &Path) -> PathBuf {
    let mut s = json.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Runs `specs` through `run`, in chunks of
/// `chunk` goals journaled to `journal` when given, after the chunks an earlier process
/// journaled there for the same `key`.
pub fn evaluate_in_chunks(
    journal: Option<&Path>,
    key: &serde_json::Value,
    specs: &[EpisodeSpec],
    chunk: usize,
    mut run: impl FnMut(&[EpisodeSpec]) -> ChunkResult,
) -> Result<Evaluated> {
    let Some(path) = journal else {
        let (episodes, plan_wall_s, cpu) = run(specs)?;
        return Ok(Evaluated {
            episodes,
            plan_wall_s,
            cpu,
            resumed: 0,
        });
    };
    ensure!(chunk >= 1, "--chunk-goals must be at least 1");
    let (mut out, kept) = read(path, key, specs.len());
    // The header and the chunks kept (a line torn by a kill is dropped), then one line per chunk.
    let mut text = serde_json::to_string(key)? + "\n";
    text.push_str(&kept);
    lcs::io::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    while out.episodes.len() < specs.len() {
        let start = out.episodes.len();
        let end = (start + chunk).min(specs.len());
        let (episodes, plan_wall_s, cpu) = run(&specs[start..end])?;
        ensure!(
            episodes.len() == end - start,
            "evaluating goals {start}..{end} gave {} episodes",
            episodes.len()
        );
        let c = Chunk {
            episodes,
            plan_wall_s,
            steps: cpu.steps,
            plan_s: cpu.plan_s,
            env_s: cpu.env_s,
        };
        writeln!(file, "{}", serde_json::to_string(&c)?)
            .and_then(|_| file.flush())
            .with_context(|| format!("appending to {}", path.display()))?;
        out.push(c);
        crate::outln!("progress      {end}/{} goals", specs.len());
    }
    Ok(out)
}

/// The chunks of `path` journaled for `key` (and their lines), while they fit `n` goals: none
/// if the file is missing or of another evaluation; up to the first line that does not parse
/// (a write cut by a kill).
fn read(path: &Path, key: &serde_json::Value, n: usize) -> (Evaluated, String) {
    let mut out = Evaluated::default();
    let mut kept = String::new();
    let Ok(text) = std::fs::read_to_string(path) else {
        return (out, kept);
    };
    let mut lines = text.lines();
    let header: Option<serde_json::Value> = lines.next().and_then(|l| serde_json::from_str(l).ok());
    if header.as_ref() != Some(key) {
        crate::outln!(
            "journal       {} is of another evaluation (model, task, goals or settings): starting afresh",
            path.display()
        );
        return (out, kept);
    }
    for line in lines {
        let Ok(c) = serde_json::from_str::<Chunk>(line) else {
            break;
        };
        if out.episodes.len() + c.episodes.len() > n {
            break;
        }
        out.push(c);
        kept.push_str(line);
        kept.push('\n');
    }
    out.resumed = out.episodes.len();
    if out.resumed > 0 {
        crate::outln!(
            "journal       resuming after {} of {n} goals evaluated earlier ({})",
            out.resumed,
            path.display()
        );
    }
    (out, kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(i: usize) -> Episode {
        Episode {
            goal: [i as f64 * 0.1, 1.0 / 3.0, -0.7],
            states: vec![
                vec![0.1 + i as f64, std::f64::consts::PI],
                vec![1e-300, -2.5],
            ],
            actions: vec![vec![i as f64 / 7.0]],
            rewards: vec![-(i as f64).sqrt()],
            success: i.is_multiple_of(2),
            final_pos_err: 1.0 / (i as f64 + 3.0),
            final_yaw_err: 0.01 * i as f64,
            max_tilt: 0.0,
            mpc_failures: i % 3,
            sampled: None,
            plans: None,
            sim_failed: false,
        }
    }

    fn specs(n: usize) -> Vec<EpisodeSpec> {
        (0..n)
            .map(|i| EpisodeSpec {
                seed: i as u64,
                goal: None,
                noise_seed: None,
            })
            .collect()
    }

    /// A stand-in planner loop: episode i from spec i alone; counts the goals it ran.
    fn runner(ran: &mut Vec<u64>) -> impl FnMut(&[EpisodeSpec]) -> ChunkResult + '_ {
        move |s: &[EpisodeSpec]| {
            ran.extend(s.iter().map(|s| s.seed));
            let eps = s.iter().map(|s| episode(s.seed as usize)).collect();
            let wall = s.iter().map(|s| 0.001 * s.seed as f64).collect();
            let cpu = StepCpu {
                steps: s.len(),
                plan_s: 0.5 * s.len() as f64,
                env_s: 0.25 * s.len() as f64,
            };
            Ok((eps, wall, cpu))
        }
    }

    #[test]
    fn a_journaled_evaluation_resumes_where_it_stopped_and_gives_the_same_episodes() {
        let d = std::env::temp_dir().join(format!("lcsrl-journal-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let path = d.join("e.json.partial");
        let key = serde_json::json!({"model_digest": "ab", "n_goals": 7});
        let all = specs(7);
        let mut ran = Vec::new();
        let whole = evaluate_in_chunks(None, &key, &all, 3, runner(&mut ran)).unwrap();
        assert_eq!(ran, (0..7).collect::<Vec<_>>());

        // A process killed after two chunks of three, its third line torn by the kill.
        let mut ran = Vec::new();
        evaluate_in_chunks(Some(&path), &key, &all[..6], 3, runner(&mut ran)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 3, "a header and two chunks");
        std::fs::write(&path, format!("{text}{{\"episodes\": [")).unwrap();

        let mut ran = Vec::new();
        let resumed = evaluate_in_chunks(Some(&path), &key, &all, 3, runner(&mut ran)).unwrap();
        assert_eq!(ran, vec![6], "only the goal not journaled");
        assert_eq!(resumed.resumed, 6);
        assert_eq!(resumed.episodes, whole.episodes);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&resumed.plan_wall_s), bits(&whole.plan_wall_s));
        assert_eq!(resumed.cpu.steps, whole.cpu.steps);
        assert_eq!(resumed.cpu.plan_s, whole.cpu.plan_s);

        // Another evaluation's journal is not read.
        let other = serde_json::json!({"model_digest": "cd", "n_goals": 7});
        let mut ran = Vec::new();
        let fresh = evaluate_in_chunks(Some(&path), &other, &all, 4, runner(&mut ran)).unwrap();
        assert_eq!(ran.len(), 7);
        assert_eq!(fresh.resumed, 0);
        assert_eq!(fresh.episodes, whole.episodes);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
