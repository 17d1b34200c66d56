//! Bad numbers are refused before any work (issue 16, item 6), driving the real binary: every
//! configuration key at its boundary (zero, negative, NaN, infinite, huge, out of the integer
//! range) gives an error naming the key, the file and the allowed range; numeric command-line
//! options are refused by the parser naming the option; `lcsrl task check` refuses tasks that
//! make no physical sense or do not simulate.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_lcsrl");

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcsrl-valid-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn lcsrl(args: &[&str]) -> (Output, Duration) {
    let t = Instant::now();
    let o = Command::new(BIN).args(args).output().unwrap();
    (o, t.elapsed())
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn every_bad_configuration_value_is_refused_naming_key_file_and_range() {
    let d = tmpdir("config");
    // (TOML, the key the error must name, a piece of the allowed range it must state).
    let cases: &[(&str, &str, &str)] = &[
        ("seed = -1", "seed", "[0, 2^63 - 1]"),
        ("[eval]\nn_goals = 0", "eval.n_goals", "[1, 1000000]"),
        (
            "[eval]\nn_goals = 1000000000000",
            "eval.n_goals",
            "[1, 1000000]",
        ),
        ("[eval]\nevery = 0", "eval.every", "[1, "),
        ("[mpc]\nhorizon = 0", "mpc.horizon", "[1, 200]"),
        (
            "[mpc]\nhorizon = 99999999999999999999",
            "mpc.horizon",
            "2^63 - 1",
        ),
        ("[mpc]\nhorizon = 2.5", "mpc.horizon", "integer"),
        ("[mpc]\nepsilon = -1e-5", "mpc.epsilon", "(0, 1]"),
        (
            "[mpc.native]\nmu_init_warm = inf",
            "mpc.native.mu_init_warm",
            "(0, 1000]",
        ),
        ("[mpc.native]\ntol = 1e-3", "mpc.native.tol", "1e-6]"),
        ("[lcs]\nn_lambda = 0", "lcs.n_lambda", "[1, 100]"),
        ("[lcs]\nn_lambda = 100000", "lcs.n_lambda", "[1, 100]"),
        ("[lcs]\ns = nan", "lcs.s", "(0, 1000]"),
        ("[lcs]\ninit_scale = 1e300", "lcs.init_scale", "[0, 10]"),
        (
            "[warmup]\nrandom_rollouts = 0",
            "warmup.random_rollouts",
            "[1, 1000000]",
        ),
        (
            "[warmup]\nrollouts_per_iter = 100000000",
            "warmup.rollouts_per_iter",
            "1000000]",
        ),
        (
            "[warmup]\nbuffer_rollouts = 0",
            "warmup.buffer_rollouts",
            "[1, ",
        ),
        (
            "[warmup]\ncollect_yaw_scale = 0",
            "warmup.collect_yaw_scale",
            "(0, 100]",
        ),
        (
            "[warmup]\nexplore_std = -0.1",
            "warmup.explore_std",
            "[0, 1]",
        ),
        (
            "[warmup]\ntrust_growth = inf",
            "warmup.trust_growth",
            "(0, 10]",
        ),
        (
            "[warmup]\ntrust_k_std = 0.0",
            "warmup.trust_k_std",
            "(0, 1000]",
        ),
        ("[vio]\nxi = 0.0", "vio.xi", "(0, 1000000]"),
        ("[vio]\nbatch_size = 0", "vio.batch_size", "[1, "),
        ("[vio]\nbeta1 = 1.0", "vio.beta1", "[0, 1)"),
        ("[ppo]\nlr = inf", "ppo.lr", "(0, 1]"),
        ("[ppo]\ntotal_minutes = 1e12", "ppo.total_minutes", "10000]"),
        (
            "[ppo]\nwarmup_minutes = -1.0",
            "ppo.warmup_minutes",
            "[0, 10000]",
        ),
        ("[ppo]\nsigma0 = nan", "ppo.sigma0", "(0, 1]"),
        ("[ppo]\ngamma = 1.5", "ppo.gamma", "[0, 1]"),
        ("[ppo]\nepochs = 0", "ppo.epochs", "[1, "),
        ("[ppo]\ngroup_size = 0", "ppo.group_size", "[1, 25]"),
        (
            "[pddm]\nsamples = 1000000000",
            "pddm.samples",
            "[1, 1000000]",
        ),
        ("[pddm]\nhidden = [250, 0]", "pddm.hidden[1]", "[1, 10000]"),
        ("[pddm]\nensemble = 0", "pddm.ensemble", "[1, 100]"),
        ("[pddm]\nkappa = -1.0", "pddm.kappa", "[0, 1000000]"),
        ("[pddm]\nbeta = 0.0", "pddm.beta", "(0, 1]"),
        (
            "[warmup]\niterationz = 3",
            "warmup.iterationz",
            "unknown field",
        ),
    ];
    for (i, (text, key, range)) in cases.iter().enumerate() {
        let cfg = d.join(format!("c{i}.toml"));
        std::fs::write(&cfg, format!("{text}\n")).unwrap();
        let out = d.join(format!("run{i}"));
        let (o, took) = lcsrl(&[
            "train",
            "--quiet",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let e = stderr(&o);
        assert!(!o.status.success(), "{text:?} was accepted");
        assert!(
            e.contains(key) && e.contains(range) && e.contains(cfg.to_str().unwrap()),
            "{text:?}: the error must name {key:?}, the file and {range:?}: {e}"
        );
        assert!(!e.contains("panicked"), "{text:?}: {e}");
        assert!(!out.exists(), "{text:?}: the run folder was made");
        assert!(
            took < Duration::from_secs(20),
            "{text:?}: refused only after {took:?}"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn the_shipped_configurations_stay_valid() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut stack = vec![root];
    let mut n = 0;
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "toml") {
                let text = std::fs::read_to_string(&p).unwrap();
                // Task files (a `name = ` and an `[object]`) are checked by `task check`.
                if text.contains("\n[object]") {
                    continue;
                }
                let t = learn::TrainConfig::from_toml_str(&text);
                assert!(t.is_ok(), "{}: {}", p.display(), t.unwrap_err());
                n += 1;
            }
        }
    }
    assert!(n > 5, "only {n} configurations found");
}

#[test]
fn numeric_options_are_refused_by_the_parser_naming_the_option() {
    let d = tmpdir("options");
    let png = d.join("x.png");
    let png = png.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["eval", "--model", "m.json", "--goals", "0"], "--goals"),
        (&["eval", "--model", "m.json", "--goals=-3"], "--goals"),
        (
            &[
                "eval",
                "--model",
                "m.json",
                "--goals",
                "99999999999999999999999",
            ],
            "--goals",
        ),
        (
            &["eval", "--model", "m.json", "--horizon", "0"],
            "--horizon",
        ),
        (&["bench", "env", "--steps", "0"], "--steps"),
        (&["bench", "mpc", "--noise", "nan"], "--noise"),
        (&["bench", "mpc", "--horizon", "100000"], "--horizon"),
        (&["bench", "lcs", "--threads", "0"], "--threads"),
        (&["bench", "pddm", "--minutes", "1,-6"], "--minutes"),
        (&["rollout", "--frame-ms", "0", "--out", png], "--frame-ms"),
    ];
    for (args, opt) in cases {
        let (o, _) = lcsrl(args);
        let e = stderr(&o);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(
            e.contains(opt) && e.contains("invalid value"),
            "{args:?}: {e}"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

/// The built-in `cube` task with `changes` (section, key, TOML value) applied, as a file.
fn task_file(d: &Path, name: &str, changes: &[(&str, &str, &str)]) -> PathBuf {
    let o = Command::new(BIN)
        .args(["task", "show", "cube"])
        .output()
        .unwrap();
    let mut t: toml::Table = toml::from_str(&String::from_utf8(o.stdout).unwrap()).unwrap();
    for (section, key, value) in changes {
        let v: toml::Table = toml::from_str(&format!("v = {value}")).unwrap();
        let table = if section.is_empty() {
            &mut t
        } else {
            t.get_mut(*section).unwrap().as_table_mut().unwrap()
        };
        table.insert(key.to_string(), v["v"].clone());
    }
    let p = d.join(format!("{name}.toml"));
    std::fs::write(&p, toml::to_string(&t).unwrap()).unwrap();
    p
}

#[test]
fn task_check_refuses_tasks_that_make_no_physical_sense() {
    let d = tmpdir("task");
    let ok = task_file(&d, "ok", &[]);
    let (o, _) = lcsrl(&["task", "check", ok.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("checked:") && out.contains("friction"),
        "{out}"
    );
    // (name, changes, what the error must name)
    type Case<'a> = (&'a str, &'a [(&'a str, &'a str, &'a str)], &'a str);
    let cases: &[Case] = &[
        // Accepted by the old check; the controller blows up at step 0.
        (
            "unstable",
            &[
                ("physics", "timestep", "0.05"),
                ("physics", "substeps", "2"),
            ],
            "physics.timestep",
        ),
        ("heavy", &[("object", "mass", "1000.0")], "object.mass"),
        (
            "high-tips",
            &[("osc", "tip_height", "0.5")],
            "osc.tip_height",
        ),
        ("stiff", &[("osc", "kp", "1e6")], "osc.kp"),
        (
            "slippery",
            &[("object", "friction", "50.0")],
            "object.friction",
        ),
        ("far-goals", &[("goal", "pos", "5.0")], "goal.pos"),
        (
            "long-settle",
            &[("reset", "settle_time", "1e9")],
            "reset.settle_time",
        ),
        (
            "long-episode",
            &[("", "episode_len", "1000000000")],
            "episode_len",
        ),
        (
            "huge-object",
            &[(
                "object",
                "shape",
                "{ type = \"box\", half_extents = [2.0, 2.0, 2.0] }",
            )],
            "object",
        ),
        ("big-steps", &[("", "action_bound", "1.5")], "action_bound"),
        // Within every range, but the fingertips start inside a 20 cm box: the simulation
        // check finds them lifted off their height.
        (
            "overlapping",
            &[(
                "object",
                "shape",
                "{ type = \"box\", half_extents = [0.1, 0.1, 0.0325] }",
            )],
            "osc.tip_height",
        ),
    ];
    for (name, changes, key) in cases {
        let f = task_file(&d, name, changes);
        let (o, took) = lcsrl(&["task", "check", f.to_str().unwrap()]);
        let e = stderr(&o);
        assert!(!o.status.success(), "{name}: accepted");
        assert!(
            e.contains(key) && e.contains(f.to_str().unwrap()),
            "{name}: {e}"
        );
        assert!(!e.contains("panicked"), "{name}: {e}");
        assert!(took < Duration::from_secs(60), "{name}: took {took:?}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_closed_stdout_or_stderr_is_no_panic_and_the_work_goes_on() {
    // The reader of each pipe is gone before the command starts, as under `| head` that has
    // exited or a dead `tee`: every write fails with a broken pipe.
    let d = tmpdir("closed-stdout");
    for args in [
        vec!["task", "show", "cube"],
        vec!["task", "list"],
        vec!["eval", "--model", "no/such/model.json"],
    ] {
        let (r1, w1) = std::io::pipe().unwrap();
        let (r2, w2) = std::io::pipe().unwrap();
        drop((r1, r2));
        let st = Command::new(BIN)
            .args(&args)
            .stdout(w1)
            .stderr(w2)
            .status()
            .unwrap();
        let want = args[0] == "task";
        assert_eq!(st.success(), want, "{args:?}: {st:?}");
        assert_ne!(st.code(), Some(101), "{args:?} panicked");
    }
    // A training with both streams closed still writes its run.
    let out = d.join("run");
    let (r1, w1) = std::io::pipe().unwrap();
    let (r2, w2) = std::io::pipe().unwrap();
    drop((r1, r2));
    let cfg = d.join("tiny.toml");
    std::fs::write(
        &cfg,
        "method = \"vio\"\n[warmup]\nrandom_rollouts = 2\nrandom_epochs = 5\nrollouts_per_iter = 1\n\
         epochs_per_iter = 2\niterations = 1\n[eval]\nn_goals = 2\n",
    )
    .unwrap();
    let st = Command::new(BIN)
        .args(["train", "--task", "cube", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .stdout(w1)
        .stderr(w2)
        .status()
        .unwrap();
    assert!(st.success(), "{st:?}");
    assert!(out.join("model.json").is_file());
    let _ = std::fs::remove_dir_all(&d);
}
