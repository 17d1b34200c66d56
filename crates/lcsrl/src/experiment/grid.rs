//! The grid: which cells (task × method × seed) an experiment holds, where each one's run
//! folder and configuration are, and which cube cell a transfer cell starts from. Saved as
//! DIR/grid.json so that `lcsrl experiment status` and the Slurm jobs (`lcsrl experiment
//! cell`) see the grid the last `experiment paper` made.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use learn::config::Method;

use crate::cmd::train::{check_task_label, task_label};

/// What `lcsrl experiment paper` was asked for.
#[derive(Clone, Debug)]
pub struct GridSpec {
    /// Seeds per cell, in order (each distinct, at least 1).
    pub seeds: Vec<u64>,
    /// The experiment folder.
    pub out: PathBuf,
    /// Tasks: built-in names or task files (None: the cube and the six YCB objects).
    pub tasks: Option<Vec<String>>,
    /// Methods (None: the paper's per task).
    pub methods: Option<Vec<String>>,
    /// Where to look for configurations before the built-in ones.
    pub config_dir: Option<PathBuf>,
    /// Goals of each trained cell's final evaluation (the paper's 1000).
    pub final_goals: usize,
}

/// The values of `--methods`.
pub const GRID_METHODS: [&str; 6] = [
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
const BUILTIN_CONFIGS: [(&str, &str); 5] = [
    ("pddm", include_str!("../../../../configs/pddm-30min.toml")),
    ("vio", include_str!("../../../../configs/paper/vio.toml")),
    (
        "lcs-rl",
        include_str!("../../../../configs/paper/lcs-rl.toml"),
    ),
    ("ppo", include_str!("../../../../configs/paper/ppo.toml")),
    (
        "lcs-rl-from-cube",
        include_str!("../../../../configs/paper/lcs-rl-from-cube.toml"),
    ),
];

/// Built-in configurations of one (method, task), before the method's own: the settings a task
/// needs beyond the method's defaults (docs/results.md says why each one).
const BUILTIN_TASK_CONFIGS: [(&str, &str, &str); 5] = [
    (
        "lcs-rl",
        "sugar-box",
        include_str!("../../../../configs/paper/lcs-rl-sugar-box.toml"),
    ),
    (
        "lcs-rl",
        "fish-can",
        include_str!("../../../../configs/paper/lcs-rl-fish-can.toml"),
    ),
    (
        "lcs-rl",
        "banana",
        include_str!("../../../../configs/paper/lcs-rl-banana.toml"),
    ),
    (
        "lcs-rl",
        "wrench",
        include_str!("../../../../configs/paper/lcs-rl-wrench.toml"),
    ),
    (
        "lcs-rl-from-cube",
        "sugar-box",
        include_str!("../../../../configs/paper/lcs-rl-from-cube-sugar-box.toml"),
    ),
];

pub const TRANSFER_SUFFIX: &str = "-from-cube";

/// A column of the grid: the method trained and whether it starts from the cube's model.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct GridMethod {
    /// The method trained (grid.json: its name, `"lcs-rl"`).
    pub base: Method,
    pub from_cube: bool,
}

/// Cells sort by the method's name, then from scratch before from the cube.
impl Ord for GridMethod {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.base.to_string(), self.from_cube).cmp(&(other.base.to_string(), other.from_cube))
    }
}

impl PartialOrd for GridMethod {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl GridMethod {
    pub fn parse(s: &str) -> Result<Self> {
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
        Ok(Self { base: m, from_cube })
    }

    pub fn label(&self) -> String {
        if self.from_cube {
            format!("{}{TRANSFER_SUFFIX}", self.base)
        } else {
            self.base.to_string()
        }
    }
}

/// One run of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// What `lcsrl train --task` gets: a built-in name or a task file.
    pub task: String,
    pub method: GridMethod,
    pub seed: u64,
    /// The run's configuration file (None: the defaults).
    pub config: Option<PathBuf>,
    /// The cube cell whose final model this one starts from (transfer).
    pub parent: Option<usize>,
    /// Goals of the final model's evaluation once trained ([`super::final_eval`]).
    #[serde(default = "default_final_goals")]
    pub final_goals: usize,
}

fn default_final_goals() -> usize {
    super::final_eval::GOALS
}

impl Cell {
    /// `<task>/<method>/seed<k>`: the run folder under DIR, and the cell's name in logs.
    pub fn name(&self) -> String {
        format!(
            "{}/{}/seed{}",
            task_label(&self.task),
            self.method.label(),
            self.seed
        )
    }
    pub fn dir(&self, root: &Path) -> PathBuf {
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

/// The configuration file of a (method, task): --config-dir's, else the built-in one of the
/// (column, task), the column's, the (method, task)'s, the method's (a transfer column
/// `lcs-rl-from-cube` is the method `lcs-rl` started from the cube's model).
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
    // The built-in ones in the same order: the column's (transfer columns have their own),
    // then the base method's; a task's own before the method's.
    let (label, base) = (m.label(), m.base.to_string());
    let builtin = [label, base].into_iter().find_map(|name| {
        BUILTIN_TASK_CONFIGS
            .iter()
            .find(|(b, t, _)| *b == name && *t == task)
            .map(|(b, t, text)| (format!("{b}-{t}"), *text))
            .or_else(|| {
                BUILTIN_CONFIGS
                    .iter()
                    .find(|(n, _)| *n == name)
                    .map(|(n, text)| (n.to_string(), *text))
            })
    });
    match builtin {
        Some((n, text)) => {
            let p = out.join("configs").join(format!("{n}.toml"));
            std::fs::create_dir_all(out.join("configs"))?;
            if std::fs::read_to_string(&p).ok().as_deref() != Some(text) {
                lcs::io::write_atomic(&p, text.as_bytes())?;
            }
            Ok(Some(p))
        }
        None => Ok(None),
    }
}

/// The grid: cube cells first (transfer cells wait for them), seeds in order.
pub fn build_grid(args: &GridSpec) -> Result<Vec<Cell>> {
    if args.seeds.is_empty() {
        bail!("--seeds: no seed");
    }
    if let Some(d) = &args.config_dir {
        if !d.is_dir() {
            bail!(
                "--config-dir {}: no such folder (without --config-dir the built-in configurations are used)",
                d.display()
            );
        }
    }
    let tasks = grid_tasks(args)?;
    let pairs = grid_pairs(args, &tasks)?;
    grid_cells(args, &pairs)
}

/// The grid's tasks (--tasks, or the cube and the objects of Table I), each with a folder
/// of its own.
fn grid_tasks(args: &GridSpec) -> Result<Vec<String>> {
    let tasks: Vec<String> = match &args.tasks {
        Some(t) => t.clone(),
        None => std::iter::once(CUBE)
            .chain(OBJECTS)
            .map(String::from)
            .collect(),
    };
    for (i, a) in tasks.iter().enumerate() {
        check_task_label(a)?;
        if let Some(b) = tasks[..i].iter().find(|b| task_label(b) == task_label(a)) {
            bail!(
                "tasks {b:?} and {a:?} would share the folder {:?}",
                task_label(a)
            );
        }
    }
    Ok(tasks)
}

/// The (task, method) pairs, with the cube cells the transfer cells need; the cube's first.
fn grid_pairs(args: &GridSpec, tasks: &[String]) -> Result<Vec<(String, GridMethod)>> {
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
    for t in tasks {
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
            base: m.base,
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
    Ok(pairs)
}

/// The cells of the pairs for every seed: the cube's first, then the others, each transfer
/// cell with its cube cell as parent.
fn grid_cells(args: &GridSpec, pairs: &[(String, GridMethod)]) -> Result<Vec<Cell>> {
    let mut cells: Vec<Cell> = Vec::new();
    for &seed in &args.seeds {
        for (t, m) in pairs.iter().filter(|(t, _)| t == CUBE) {
            cells.push(Cell {
                task: t.clone(),
                method: m.clone(),
                seed,
                config: find_config(&args.out, args.config_dir.as_deref(), m, t)?,
                parent: None,
                final_goals: args.final_goals,
            });
        }
    }
    for &seed in &args.seeds {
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
                final_goals: args.final_goals,
            });
        }
    }
    Ok(cells)
}

/// The grid of DIR with `new`'s cells added: the cells of earlier `experiment paper` runs into
/// DIR stay (their Slurm jobs and `experiment status` find them), a cell already there must be
/// the same run (task, method, seed, configuration, final goals), and the parents are those of
/// the merged list. DIR without a grid.json gives `new`.
pub fn merge_grid(root: &Path, new: &[Cell]) -> Result<Vec<Cell>> {
    if !grid_file(root).exists() {
        return Ok(new.to_vec());
    }
    let mut all = load_grid(root)?;
    let names: Vec<String> = new.iter().map(Cell::name).collect();
    for c in new {
        let name = c.name();
        if let Some(old) = all.iter().find(|o| o.name() == name) {
            let same = old.task == c.task
                && old.method == c.method
                && old.seed == c.seed
                && old.config == c.config
                && old.final_goals == c.final_goals;
            if !same {
                bail!(
                    "{}: cell {name} is already in this experiment with {} (final goals {}); \
                     this one has {} (final goals {}): give another --out",
                    root.display(),
                    old.config
                        .as_deref()
                        .map(|p| p.display().to_string())
                        .unwrap_or("the defaults".into()),
                    old.final_goals,
                    c.config
                        .as_deref()
                        .map(|p| p.display().to_string())
                        .unwrap_or("the defaults".into()),
                    c.final_goals
                );
            }
        } else {
            let mut c = c.clone();
            c.parent = None;
            all.push(c);
        }
    }
    // The parents, by name, in the merged list.
    for c in new {
        if let Some(p) = c.parent {
            let parent = names[p].clone();
            let pi = all
                .iter()
                .position(|o| o.name() == parent)
                .expect("added above");
            let ci = all
                .iter()
                .position(|o| o.name() == c.name())
                .expect("added above");
            all[ci].parent = Some(pi);
        }
    }
    Ok(all)
}

/// DIR/grid.json: the cells of every `experiment paper` into DIR.
pub fn grid_file(root: &Path) -> PathBuf {
    root.join("grid.json")
}

/// Writes DIR/grid.json.
pub fn save_grid(root: &Path, cells: &[Cell]) -> Result<()> {
    let text = serde_json::to_string_pretty(cells)?;
    lcs::io::write_atomic(&grid_file(root), text.as_bytes())
        .with_context(|| format!("writing {}", grid_file(root).display()))
}

/// Reads DIR/grid.json.
pub fn load_grid(root: &Path) -> Result<Vec<Cell>> {
    let p = grid_file(root);
    let text = std::fs::read_to_string(&p).with_context(|| {
        format!(
            "reading {} (is {} an experiment folder made by `lcsrl experiment paper`?)",
            p.display(),
            root.display()
        )
    })?;
    let cells: Vec<Cell> =
        serde_json::from_str(&text).with_context(|| format!("{}: not a grid", p.display()))?;
    for (i, c) in cells.iter().enumerate() {
        if c.parent.is_some_and(|p| p >= cells.len() || p == i) {
            bail!("{}: cell {} has no valid parent", p.display(), c.name());
        }
    }
    Ok(cells)
}

/// The index of the cell named `name` (`<task>/<method>/seed<k>`).
pub fn find_cell(cells: &[Cell], name: &str) -> Result<usize> {
    cells
        .iter()
        .position(|c| c.name() == name)
        .with_context(|| {
            let names: Vec<String> = cells.iter().take(6).map(|c| c.name()).collect();
            format!(
                "the grid has no cell {name:?} (its cells: {}{})",
                names.join(", "),
                if cells.len() > 6 { ", ..." } else { "" }
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

    fn args(tasks: &str, methods: Option<&str>, seeds: u64) -> GridSpec {
        GridSpec {
            seeds: (1..=seeds).collect(),
            // Each call its own folder: the tests run in parallel and write configs/.
            out: std::env::temp_dir().join(format!(
                "lcsrl-grid-unit-{}-{}",
                std::process::id(),
                NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
            )),
            tasks: Some(tasks.split(',').map(String::from).collect()),
            methods: methods.map(|m| m.split(',').map(String::from).collect()),
            config_dir: None,
            final_goals: 1000,
        }
    }

    #[test]
    fn cells_run_the_given_seeds_in_order() {
        let mut a = args("mug", Some("lcs-rl"), 1);
        a.seeds = vec![103, 101];
        let names: Vec<String> = build_grid(&a).unwrap().iter().map(|c| c.name()).collect();
        assert_eq!(names, ["mug/lcs-rl/seed103", "mug/lcs-rl/seed101"]);
        a.seeds.clear();
        assert!(build_grid(&a).is_err());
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
            .ends_with("configs/lcs-rl-from-cube.toml"));
        assert!(cells[1]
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
        let clash = build_grid(&args("a/heavy.toml,b/heavy.toml", Some("vio"), 1)).unwrap_err();
        assert!(clash.to_string().contains("share the folder"), "{clash}");
        let clash = build_grid(&args("a/mug.toml,cube", Some("vio"), 1)).unwrap_err();
        assert!(
            clash.to_string().contains("built-in task \"mug\""),
            "{clash}"
        );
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
    fn the_sugar_box_plans_with_its_own_built_in_configuration() {
        let cells = build_grid(&args(
            "sugar-box,mug",
            Some("lcs-rl,lcs-rl-from-cube,vio"),
            1,
        ))
        .unwrap();
        let config = |name: &str| {
            let c = &cells[find_cell(&cells, name).unwrap()];
            let p = c.config.clone().unwrap();
            let text = std::fs::read_to_string(&p).unwrap();
            (p.file_name().unwrap().to_string_lossy().into_owned(), text)
        };
        for (cell, want) in [
            ("sugar-box/lcs-rl/seed1", "lcs-rl-sugar-box.toml"),
            (
                "sugar-box/lcs-rl-from-cube/seed1",
                "lcs-rl-from-cube-sugar-box.toml",
            ),
        ] {
            let (file, text) = config(cell);
            assert_eq!(file, want, "{cell}");
            let cfg = learn::config::TrainConfig::from_toml_str(&text).unwrap();
            assert_eq!(cfg.mpc.horizon, 8, "{cell}");
            assert_eq!(cfg.mpc.plan_cost.obj_yaw, Some(3.0), "{cell}");
            assert_eq!(cfg.mpc.plan_cost.final_obj_yaw, Some(15.0), "{cell}");
            assert!(cfg.ppo.keep_warmup_bounds && cfg.ppo.learn_bounds, "{cell}");
            // The box's transfer keeps its own warm-up (from the cube's LCS; issue 38).
            assert_eq!(cfg.ppo.warmup_minutes, 6.0, "{cell}");
        }
        for cell in ["mug/lcs-rl/seed1", "cube/lcs-rl/seed1"] {
            assert_eq!(config(cell).0, "lcs-rl.toml", "{cell}");
        }
        // The wrench's own, chosen on tuning seeds (issue 38); its transfer is the others'.
        let cells = build_grid(&args("wrench", Some("lcs-rl,lcs-rl-from-cube"), 1)).unwrap();
        let c = &cells[find_cell(&cells, "wrench/lcs-rl/seed1").unwrap()];
        let cfg = learn::config::TrainConfig::from_file(c.config.as_ref().unwrap()).unwrap();
        assert_eq!(cfg.warmup.random_policy, learn::config::RandomPolicy::Push);
        assert_eq!((cfg.ppo.warmup_minutes, cfg.ppo.clip), (3.0, 0.3));
        assert_eq!(cfg.warmup.collect_yaw_scale, 3.0);
        assert_eq!(cfg.warmup.explore_std, 0.002);
        let c = &cells[find_cell(&cells, "wrench/lcs-rl-from-cube/seed1").unwrap()];
        assert!(c
            .config
            .as_ref()
            .unwrap()
            .ends_with("lcs-rl-from-cube.toml"));
        let (file, text) = config("mug/lcs-rl-from-cube/seed1");
        assert_eq!(file, "lcs-rl-from-cube.toml");
        let cfg = learn::config::TrainConfig::from_toml_str(&text).unwrap();
        assert_eq!((cfg.ppo.warmup_minutes, cfg.mpc.horizon), (0.0, 5));
        assert_eq!(config("sugar-box/vio/seed1").0, "vio.toml");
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

    #[test]
    fn the_grid_round_trips_through_grid_json_and_cells_are_found_by_name() {
        let spec = args("mug", Some("vio,lcs-rl-from-cube"), 2);
        let cells = build_grid(&spec).unwrap();
        let root = spec.out.join("roundtrip");
        std::fs::create_dir_all(&root).unwrap();
        save_grid(&root, &cells).unwrap();
        assert_eq!(load_grid(&root).unwrap(), cells);
        let i = find_cell(&cells, "mug/lcs-rl-from-cube/seed2").unwrap();
        assert_eq!(cells[cells[i].parent.unwrap()].name(), "cube/lcs-rl/seed2");
        let e = find_cell(&cells, "mug/ppo/seed1").unwrap_err();
        assert!(format!("{e:#}").contains("mug/ppo/seed1"), "{e:#}");
        let e = load_grid(&spec.out.join("nowhere")).unwrap_err();
        assert!(format!("{e:#}").contains("grid.json"), "{e:#}");
    }
}
