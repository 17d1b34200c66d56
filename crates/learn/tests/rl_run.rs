//! Algorithm 2 as a run: LCS-RL's warm-up hands over to the main phase at the configured
//! amount of data, PPO-only starts in the main phase, the same seed gives the same numbers,
//! and a run resumed from a checkpoint after every iteration matches an uninterrupted one.

use learn::config::{Method, TrainConfig};
use learn::cost::Weight;
use learn::rl::RlRun;
use learn::run::Checkpoint;
use learn::run::IterMetrics;

/// A tiny LCS-RL run on the real task: 80 warm-up steps (2 random rollouts, then one
/// iteration of 2 MPC rollouts), then 2 main-phase iterations of 2 rollouts each.
fn tiny(method: Method) -> TrainConfig {
    let mut c = TrainConfig {
        task: "cube".into(),
        method,
        seed: 3,
        ..Default::default()
    };
    c.warmup.random_rollouts = 2;
    c.warmup.random_epochs = 20;
    c.warmup.iterations = 1;
    c.warmup.rollouts_per_iter = 2;
    c.warmup.epochs_per_iter = 5;
    c.ppo.rollouts_per_iter = 2;
    c.ppo.epochs = 2;
    c.ppo.minibatch = 20;
    c.ppo.value_epochs = 3;
    c.ppo.warmup_minutes = 80.0 / 600.0;
    c.ppo.total_minutes = 160.0 / 600.0;
    c.eval.n_goals = 2;
    c
}

fn strip_wall(ms: &[IterMetrics]) -> Vec<IterMetrics> {
    ms.iter()
        .map(|m| IterMetrics {
            wall_s: 0.0,
            iter_wall_s: 0.0,
            cpu_s: None,
            plan_cpu_ms: None,
            env_cpu_ms: None,
            ..m.clone()
        })
        .collect()
}

#[test]
fn lcs_rl_warms_up_then_runs_ppo_deterministically_and_resumes() {
    let task = trifinger::Task::builtin("cube").unwrap();
    let mut a = RlRun::new(tiny(Method::LcsRl), &cube()).unwrap();
    assert_eq!(a.total_iterations(), 4);
    while !a.is_done() {
        a.step(&task).unwrap();
    }
    assert_eq!(a.iter, 4);
    assert_eq!(a.env_steps, 160);
    // Warm-up iterations carry no PPO figures, main-phase ones do.
    assert!(a.metrics[..2].iter().all(|m| m.clip_fraction.is_none()));
    for m in &a.metrics[2..] {
        assert!(m.approx_kl.unwrap().is_finite() && m.value_loss.unwrap().is_finite());
        assert!((m.sigma.unwrap() - 0.006 * 0.99f64.powi((m.iter - 2) as i32)).abs() < 1e-12);
        // The diagnostics of every main-phase iteration (π_old is the rollout's μ: no gap).
        for k in learn::rl::DIAGNOSTICS {
            if k == "grad_norm_c" {
                continue; // c is not part of Θ by default (lcs.learn_c)
            }
            assert!(
                m.diagnostics.contains_key(k),
                "iteration {}: no {k}",
                m.iter
            );
        }
        assert!(m.diagnostics["mu_gap_before"] < 1e-4 && m.diagnostics["kl_before"] < 1e-6);
        assert!(m.iter_wall_s > 0.0);
        assert!(m.success_rate.is_some());
    }
    // The warm-up's Θ was changed by PPO.
    assert_eq!(a.main_iter, 2);

    // Same seed: the same numbers; resumed from a checkpoint after every iteration.
    let mut b = RlRun::new(tiny(Method::LcsRl), &cube()).unwrap();
    while !b.is_done() {
        b.step(&task).unwrap();
        b = RlRun::from_checkpoint(&b.to_checkpoint()).unwrap();
    }
    assert_eq!(strip_wall(&a.metrics), strip_wall(&b.metrics));
    assert_eq!(a.theta, b.theta);
    assert_eq!(a.value, b.value);
}

#[test]
fn ppo_only_starts_in_the_main_phase() {
    let task = trifinger::Task::builtin("cube").unwrap();
    let mut cfg = tiny(Method::Ppo);
    cfg.ppo.warmup_minutes = 0.0;
    cfg.ppo.total_minutes = 40.0 / 600.0;
    let mut r = RlRun::new(cfg, &cube()).unwrap();
    let theta0 = r.theta.clone();
    assert_eq!(r.total_iterations(), 1);
    let m = r.step(&task).unwrap();
    assert!(r.is_done());
    assert!(m.clip_fraction.is_some());
    assert_eq!(m.env_steps, 40);
    assert_ne!(r.theta, theta0, "PPO moved Θ");
    // The robot's bounds (no warm-up trust region).
    assert_eq!(
        r.bounds(&task),
        learn::policy::Bounds::symmetric(6, task.action_bound)
    );
}

#[test]
fn bad_checkpoints_are_named() {
    let e = RlRun::from_checkpoint("{not json").unwrap_err().to_string();
    assert!(e.contains("malformed checkpoint"), "{e}");
    let r = RlRun::new(tiny(Method::Ppo), &cube()).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&r.to_checkpoint()).unwrap();
    v["log_std"] = serde_json::json!([0.0]);
    let e = RlRun::from_checkpoint(&v.to_string())
        .unwrap_err()
        .to_string();
    assert!(e.contains("log σ"), "{e}");
    let e = RlRun::new(tiny(Method::Vio), &cube())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not an RL method"), "{e}");
}

/// Sample reuse (`ppo.reuse_iters`, GePPO): from the second main-phase iteration on, the
/// previous iteration's samples join the update; the kept samples (their warm starts
/// included) are part of the checkpoint, so a resumed run still matches an uninterrupted one.
#[test]
fn reused_samples_join_the_update_and_survive_a_resume() {
    let task = trifinger::Task::builtin("cube").unwrap();
    let mut cfg = tiny(Method::Ppo);
    cfg.ppo.warmup_minutes = 0.0;
    cfg.ppo.total_minutes = 120.0 / 600.0;
    cfg.ppo.reuse_iters = 1;
    let mut a = RlRun::new(cfg.clone(), &cube()).unwrap();
    while !a.is_done() {
        a.step(&task).unwrap();
    }
    let d: Vec<_> = a.metrics.iter().map(|m| &m.diagnostics).collect();
    assert_eq!(d.len(), 3);
    assert_eq!(d[0]["reused_samples"], 0.0);
    for m in &d[1..] {
        // The previous iteration's 40 samples (less any whose re-solve failed).
        assert!(m["reused_samples"] > 30.0, "{m:?}");
        assert_eq!(m["ppo_samples"], 40.0 + m["reused_samples"]);
        assert!(
            m["kl_before"] < 1e-6,
            "the new samples' π_old is still the rollout's"
        );
    }
    assert_eq!(a.replay.len(), 1);

    let mut b = RlRun::new(cfg.clone(), &cube()).unwrap();
    while !b.is_done() {
        b.step(&task).unwrap();
        b = RlRun::from_checkpoint(&b.to_checkpoint()).unwrap();
    }
    assert_eq!(strip_wall(&a.metrics), strip_wall(&b.metrics));
    assert_eq!(a.theta, b.theta);

    // Without reuse the updates differ.
    cfg.ppo.reuse_iters = 0;
    let mut c = RlRun::new(cfg, &cube()).unwrap();
    while !c.is_done() {
        c.step(&task).unwrap();
    }
    assert_eq!(a.metrics[0].env_steps, c.metrics[0].env_steps);
    assert_ne!(a.theta, c.theta);
}

/// Learned bounds (`ppo.learn_bounds`): the main phase starts from the warm-up's trust region
/// (`keep_warmup_bounds`), PPO moves it, the bounds stay within the robot's and are part of
/// the checkpoint (Adam's state too), so a resumed run still matches an uninterrupted one.
#[test]
fn learned_bounds_move_stay_admissible_and_survive_a_resume() {
    let task = trifinger::Task::builtin("cube").unwrap();
    let mut cfg = tiny(Method::LcsRl);
    cfg.ppo.keep_warmup_bounds = true;
    cfg.ppo.learn_bounds = true;
    cfg.ppo.bounds_lr = 1e-4;
    let mut a = RlRun::new(cfg.clone(), &cube()).unwrap();
    let mut start = None;
    while !a.is_done() {
        if a.main_iter == 0 && a.iter == 2 {
            start = Some(a.bounds(&task)); // the warm-up's last trust region
        }
        a.step(&task).unwrap();
    }
    let (start, end) = (start.unwrap(), a.bounds(&task));
    assert_ne!(start, end, "PPO moved the bounds");
    for i in 0..6 {
        assert!(end.lo[i] >= -task.action_bound && end.hi[i] <= task.action_bound);
        assert!(end.hi[i] - end.lo[i] >= 1e-3 - 1e-15);
    }
    for m in &a.metrics[2..] {
        assert!(m.diagnostics["bounds_width"] > 0.0);
    }
    let mut b = RlRun::new(cfg.clone(), &cube()).unwrap();
    while !b.is_done() {
        b.step(&task).unwrap();
        b = RlRun::from_checkpoint(&b.to_checkpoint()).unwrap();
    }
    assert_eq!(strip_wall(&a.metrics), strip_wall(&b.metrics));
    assert_eq!(a.bounds(&task), b.bounds(&task));
    assert_eq!(a.theta, b.theta);
    // Off: the bounds stay the trust region, and Θ's update is not the same.
    cfg.ppo.learn_bounds = false;
    let mut c = RlRun::new(cfg, &cube()).unwrap();
    while !c.is_done() {
        c.step(&task).unwrap();
    }
    assert_eq!(c.bounds(&task), start);
    assert!(!c.metrics[2].diagnostics.contains_key("bounds_width"));
    assert_ne!(a.theta, c.theta);
}

/// Learned cost weights (`ppo.learn_cost`): PPO moves the named weights of the MPC's cost from
/// the planner's (here `[mpc.plan_cost]`'s yaw), leaves the others, plans its next rollouts and
/// its re-solves with them (the re-solved μ reproduces the rollout's), reports them, and keeps
/// them and Adam's state in the checkpoint, so a resumed run matches an uninterrupted one. A
/// weight of 0 or an unknown key is refused, naming it.
#[test]
fn learned_cost_weights_move_and_survive_a_resume() {
    let task = cube();
    let mut cfg = tiny(Method::LcsRl);
    cfg.mpc.plan_cost.obj_yaw = Some(0.6);
    cfg.ppo.learn_cost = vec![Weight::ObjYaw, Weight::FinalObjYaw];
    cfg.ppo.cost_lr = 0.1;
    let mut a = RlRun::new(cfg.clone(), &task).unwrap();
    let start = a.planner_weights(&task);
    assert_eq!(
        (start.obj_yaw, start.final_obj_yaw),
        (0.6, task.cost.final_obj_yaw)
    );
    while !a.is_done() {
        a.step(&task).unwrap();
    }
    let end = a.planner_weights(&task);
    assert!(end.obj_yaw != 0.6 && end.final_obj_yaw != task.cost.final_obj_yaw);
    assert_eq!(
        (end.u, end.obj_pos, end.tip_obj),
        (task.cost.u, task.cost.obj_pos, task.cost.tip_obj)
    );
    assert_eq!(a.mpc_settings().plan_cost.apply(&task.cost), end);
    for m in &a.metrics[2..] {
        assert!(m.diagnostics["mu_gap_before"] < 1e-4 && m.diagnostics["kl_before"] < 1e-6);
        assert!(m.diagnostics["plan_cost_obj_yaw"] > 0.0);
    }
    assert_eq!(
        a.metrics.last().unwrap().diagnostics["plan_cost_obj_yaw"],
        end.obj_yaw
    );
    let mut b = RlRun::new(cfg.clone(), &task).unwrap();
    while !b.is_done() {
        b.step(&task).unwrap();
        b = RlRun::from_checkpoint(&b.to_checkpoint()).unwrap();
    }
    assert_eq!(strip_wall(&a.metrics), strip_wall(&b.metrics));
    assert_eq!(a.plan_cost, b.plan_cost);
    assert_eq!(a.theta, b.theta);

    let mut bad = cfg.clone();
    bad.mpc.plan_cost.obj_yaw = Some(0.0);
    let e = RlRun::new(bad, &task).err().unwrap().to_string();
    assert!(e.contains("ppo.learn_cost") && e.contains("obj_yaw"), "{e}");
    // An unknown weight is refused when the configuration is read, naming the key.
    let e = TrainConfig::from_toml_str("[ppo]\nlearn_cost = [\"yaw\"]\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("ppo.learn_cost") && e.contains("yaw"), "{e}");
    drop(cfg);
}

/// A horizon that shrinks towards the episode's end (`mpc.shrink_horizon`): step t of a
/// rollout plans min(H, T − t) steps ahead, the run trains (each PPO sample re-solved with its
/// own horizon reproduces the rollout's μ), a resumed run matches an uninterrupted one, and
/// the updates differ from those of the fixed horizon. Cold re-solves are refused, naming the key.
#[test]
fn a_shrinking_horizon_plans_to_the_episodes_end_and_trains() {
    use learn::collect::{collect, Behaviour, EpisodeSpec};
    let task = cube();
    let mut cfg = tiny(Method::LcsRl);
    cfg.mpc.shrink_horizon = true;
    let mut a = RlRun::new(cfg.clone(), &task).unwrap();
    while !a.is_done() {
        a.step(&task).unwrap();
    }
    for m in &a.metrics[2..] {
        assert!(m.diagnostics["mu_gap_before"] < 1e-4 && m.diagnostics["kl_before"] < 1e-6);
        assert_eq!(m.diagnostics["ppo_solve_failures"], 0.0);
    }
    let lcs = a.params().to_lcs();
    let bounds = a.bounds(&task);
    let log_std = vec![0.004f64.ln(); 6];
    let spec = EpisodeSpec {
        seed: 7,
        goal: None,
        noise_seed: None,
    };
    let behaviour = Behaviour::Gaussian {
        lcs: &lcs,
        settings: &cfg.mpc,
        bounds: &bounds,
        log_std: &log_std,
    };
    let ep = collect(&task, behaviour, &[spec]).unwrap().remove(0);
    let horizons: Vec<usize> = ep
        .plans
        .unwrap()
        .iter()
        .map(|p| p.as_ref().unwrap().u.len())
        .collect();
    let t_end = task.episode_len;
    let expected: Vec<usize> = (0..t_end).map(|t| 5.min(t_end - t)).collect();
    assert_eq!(horizons, expected);

    let mut b = RlRun::new(cfg.clone(), &task).unwrap();
    while !b.is_done() {
        b.step(&task).unwrap();
        b = RlRun::from_checkpoint(&b.to_checkpoint()).unwrap();
    }
    assert_eq!(strip_wall(&a.metrics), strip_wall(&b.metrics));
    assert_eq!(a.theta, b.theta);

    cfg.mpc.shrink_horizon = false;
    let mut c = RlRun::new(cfg.clone(), &task).unwrap();
    while !c.is_done() {
        c.step(&task).unwrap();
    }
    assert_ne!(a.theta, c.theta);

    cfg.mpc.shrink_horizon = true;
    cfg.ppo.resolve = learn::ppo::Resolve::Cold;
    let Err(e) = RlRun::new(cfg, &task) else {
        panic!("shrink_horizon with cold re-solves was accepted")
    };
    let e = e.to_string();
    assert!(e.contains("mpc.shrink_horizon"), "{e}");
}

/// The planner's own cost (`[mpc.plan_cost]`): the MPC plans with the weights given there and
/// the task's for the rest; the reward keeps the task's. PPO's re-solves plan with the same
/// weights as the rollouts (the re-solved μ reproduces the rollout's), the updates differ from
/// those of the task's cost, and a bad weight or key is refused, naming it.
#[test]
fn the_planners_own_cost_replaces_the_tasks_in_the_mpc_only() {
    use learn::collect::{collect, Behaviour, EpisodeSpec};
    let task = cube();
    let mut cfg = tiny(Method::LcsRl);
    cfg.mpc.plan_cost.obj_yaw = Some(3.0);
    cfg.mpc.plan_cost.final_obj_yaw = Some(15.0);
    let text = cfg.to_toml();
    assert!(text.contains("[mpc.plan_cost]"), "{text}");
    assert_eq!(TrainConfig::from_toml_str(&text).unwrap(), cfg);
    assert!(!tiny(Method::LcsRl).to_toml().contains("plan_cost"));

    let mut a = RlRun::new(cfg.clone(), &task).unwrap();
    while !a.is_done() {
        a.step(&task).unwrap();
    }
    for m in &a.metrics[2..] {
        assert!(m.diagnostics["mu_gap_before"] < 1e-4 && m.diagnostics["kl_before"] < 1e-6);
    }
    let lcs = a.params().to_lcs();
    let bounds = a.bounds(&task);
    let pol = learn::policy::MpcPolicy::new(lcs.clone(), &task.cost, &cfg.mpc, &bounds).unwrap();
    let c = &pol.problem().cost;
    assert_eq!((c.q[(2, 2)], c.q_f[(2, 2)]), (3.0, 15.0));
    assert_eq!(c.r[(0, 0)], task.cost.u);
    assert_eq!(c.q[(0, 0)], task.cost.obj_pos + 3.0 * task.cost.tip_obj);

    // The same model, episode and noise: other actions, and rewards of the task's cost.
    let spec = EpisodeSpec {
        seed: 7,
        goal: None,
        noise_seed: None,
    };
    let episode = |settings: &learn::config::MpcSettings| {
        let behaviour = Behaviour::Mpc {
            lcs: &lcs,
            settings,
            bounds: &bounds,
            explore_std: 0.0,
        };
        collect(&task, behaviour, &[spec]).unwrap().remove(0)
    };
    let (planned, plain) = (episode(&cfg.mpc), episode(&tiny(Method::LcsRl).mpc));
    assert_ne!(planned.actions, plain.actions);
    let goal = trifinger::Goal {
        pos: [planned.goal[0], planned.goal[1]],
        yaw: planned.goal[2],
    };
    let (x0, u0) = (&planned.states[0], &planned.actions[0]);
    let r0 = -trifinger::stage_cost(
        &task.cost,
        x0.as_slice().try_into().unwrap(),
        u0.as_slice().try_into().unwrap(),
        &goal,
    );
    assert!(
        (planned.rewards[0] - r0).abs() < 1e-12,
        "{} vs {r0}",
        planned.rewards[0]
    );

    let mut b = RlRun::new(tiny(Method::LcsRl), &task).unwrap();
    while !b.is_done() {
        b.step(&task).unwrap();
    }
    assert_ne!(a.theta, b.theta);

    cfg.mpc.plan_cost.obj_yaw = Some(-1.0);
    let e = RlRun::new(cfg.clone(), &task).err().unwrap().to_string();
    assert!(e.contains("mpc.plan_cost.obj_yaw"), "{e}");
    let e = TrainConfig::from_toml_str("[mpc.plan_cost]\nyaw = 3.0\n")
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("yaw"), "{e}");
}

/// Rollout groups (`ppo.group_size`): the members of a group start alike with the same goal
/// and act with their own noise; the leave-one-out advantage (`ppo.advantage = "rloo"`) gives
/// another update than GAE; a bad combination is refused, naming the key.
#[test]
fn rollout_groups_share_start_and_goal_and_change_the_update() {
    let task = trifinger::Task::builtin("cube").unwrap();
    let mut cfg = tiny(Method::Ppo);
    cfg.ppo.warmup_minutes = 0.0;
    cfg.ppo.total_minutes = 40.0 / 600.0;
    cfg.ppo.group_size = 2;
    cfg.ppo.reuse_iters = 1; // keeps the episodes to look at
    cfg.ppo.advantage = learn::ppo::Advantage::Rloo;
    let mut a = RlRun::new(cfg.clone(), &cube()).unwrap();
    a.step(&task).unwrap();
    let eps = &a.replay[0];
    assert_eq!(eps.len(), 2);
    assert_eq!((eps[0].group, eps[1].group), (0, 0));
    assert_eq!(eps[0].goal, eps[1].goal);
    assert_eq!(eps[0].feats[0], eps[1].feats[0], "the same start");
    let u = |j: usize| eps[j].steps[0].as_ref().unwrap().u.clone();
    assert_ne!(u(0), u(1), "their own noise");

    cfg.ppo.advantage = learn::ppo::Advantage::Gae;
    let mut b = RlRun::new(cfg.clone(), &cube()).unwrap();
    b.step(&task).unwrap();
    assert_eq!(b.replay[0][0].rewards, eps[0].rewards, "the same rollouts");
    assert_ne!(a.theta, b.theta, "another update");

    cfg.ppo.group_size = 3;
    let e = RlRun::new(cfg.clone(), &cube()).unwrap_err().to_string();
    assert!(e.contains("ppo.group_size"), "{e}");
    cfg.ppo.group_size = 1;
    cfg.ppo.advantage = learn::ppo::Advantage::Rloo;
    let e = RlRun::new(cfg, &cube()).unwrap_err().to_string();
    assert!(e.contains("ppo.advantage"), "{e}");
}

/// The task's mirror symmetry in training: `warmup.mirror_data` fits the violation loss to
/// twice the transitions and centres the trust region on the mirrored actions too;
/// `ppo.mirror_samples` doubles PPO's samples, each reflection starting at ratio 1 (its
/// π_old solved at Θ_k); both change the run, and both are refused on an asymmetric object
/// before any work.
#[test]
fn mirrored_data_and_samples_join_training_and_need_a_symmetric_object() {
    let task = cube();
    let mut cfg = tiny(Method::LcsRl);
    cfg.warmup.mirror_data = Some(false);
    let mut plain = RlRun::new(cfg.clone(), &task).unwrap();
    cfg.warmup.mirror_data = Some(true);
    cfg.ppo.mirror_samples = true;
    let mut mirrored = RlRun::new(cfg.clone(), &task).unwrap();
    plain.step(&task).unwrap();
    mirrored.step(&task).unwrap();
    // After the random phase, the warm-up's trust region: around the actions and their
    // reflections it is symmetric (fingertip 0's y centred on 0, fingertips 1 and 2 mirror
    // images), around the actions alone it is not.
    let b = mirrored.bounds(&task);
    let symmetric = |b: &learn::policy::Bounds| {
        (b.lo[1] + b.hi[1]).abs() < 1e-12
            && (b.lo[2] - b.lo[4]).abs() < 1e-12
            && (b.hi[3] + b.lo[5]).abs() < 1e-12
    };
    assert!(symmetric(&b), "{b:?}");
    let bp = plain.bounds(&task);
    assert!(!symmetric(&bp), "{bp:?}");
    assert!(
        b.hi[0] < task.action_bound,
        "a trust region, not the robot's bounds: {b:?}"
    );
    plain.step(&task).unwrap();
    mirrored.step(&task).unwrap();
    assert_ne!(plain.theta, mirrored.theta, "the warm-up fits other data");
    let m = mirrored.step(&task).unwrap();
    let d = &m.diagnostics;
    assert!(d["mirrored_samples"] > 0.0, "{d:?}");
    let fresh = d["ppo_samples"] - d["mirrored_samples"];
    assert!(d["mirrored_samples"] <= fresh, "{d:?}");
    assert!(d["kl_before"] < 1e-6 && d["mu_gap_before"] < 1e-4, "{d:?}");
    assert!(d["mirror_gap"].is_finite(), "{d:?}");
    let p = plain.step(&task).unwrap();
    assert!(!p.diagnostics.contains_key("mirrored_samples"));

    let banana = trifinger::Task::builtin("banana").unwrap();
    let mut fish_can = trifinger::Task::builtin("fish-can").unwrap();
    fish_can.object.mirror_symmetric = Some(true);
    // Absent, `warmup.mirror_data` and `lcs.mirror_tied` are resolved when the run is made: on for LCS-RL on a
    // mirror-symmetric task (also a scan declared so), off for the violation-loss baseline and
    // on an asymmetric object.
    for (method, t, want) in [
        (
            Method::LcsRl,
            &fish_can,
            learn::config::MIRROR_BY_DEFAULT.contains(&Method::LcsRl),
        ),
        (
            Method::LcsRl,
            &task,
            learn::config::MIRROR_BY_DEFAULT.contains(&Method::LcsRl),
        ),
        (Method::LcsRl, &banana, false),
        (Method::Vio, &task, false),
    ] {
        let mut c = tiny(method);
        c.warmup.mirror_data = None;
        c.lcs.mirror_tied = None;
        let run = learn::run::Run::new(c, t).unwrap();
        assert_eq!(
            run.cfg().warmup.mirror_data,
            Some(want),
            "{method} on {}",
            t.name
        );
        assert_eq!(
            run.cfg().lcs.mirror_tied,
            Some(want),
            "{method} on {}",
            t.name
        );
    }
    for key in ["warmup.mirror_data", "ppo.mirror_samples"] {
        let mut c = tiny(Method::LcsRl);
        c.warmup.mirror_data = Some(key == "warmup.mirror_data");
        c.ppo.mirror_samples = key == "ppo.mirror_samples";
        let e = RlRun::new(c, &banana).unwrap_err().to_string();
        assert!(e.contains(key) && e.contains("not mirror-symmetric"), "{e}");
    }
}

/// `lcs.mirror_tied`: Θ starts, stays through the warm-up's violation-loss fits and PPO's
/// steps, and ends exactly mirror-symmetric (and an untied run does not), so the MPC plans
/// the reflection of every plan for the reflected state; refused on an asymmetric object.
#[test]
fn a_tied_model_stays_mirror_symmetric_through_warm_up_and_ppo() {
    let task = cube();
    let mut cfg = tiny(Method::LcsRl);
    cfg.warmup.mirror_data = Some(true);
    cfg.lcs.mirror_tied = Some(true);
    let tie = learn::config::trifinger_mirror(cfg.lcs.n_lambda);
    let mut tied = RlRun::new(cfg.clone(), &task).unwrap();
    let mut free = RlRun::new(
        TrainConfig {
            lcs: learn::config::LcsInit {
                mirror_tied: Some(false),
                ..cfg.lcs.clone()
            },
            ..cfg.clone()
        },
        &task,
    )
    .unwrap();
    assert!(tie.asymmetry(tied.params()).unwrap() < 1e-15);
    let mut main_steps = 0;
    while !tied.is_done() {
        let m = tied.step(&task).unwrap();
        free.step(&task).unwrap();
        assert!(
            tie.asymmetry(tied.params()).unwrap() < 1e-12,
            "iteration {}",
            m.iter
        );
        main_steps += usize::from(m.diagnostics.contains_key("kl_before"));
    }
    assert!(main_steps > 0, "PPO stepped");
    assert!(tie.asymmetry(free.params()).unwrap() > 1e-4);

    let mut c = tiny(Method::LcsRl);
    c.warmup.mirror_data = Some(false);
    c.lcs.mirror_tied = Some(true);
    let banana = trifinger::Task::builtin("banana").unwrap();
    let e = RlRun::new(c, &banana).unwrap_err().to_string();
    assert!(
        e.contains("lcs.mirror_tied") && e.contains("not mirror-symmetric"),
        "{e}"
    );
}

fn cube() -> trifinger::Task {
    trifinger::Task::builtin("cube").unwrap()
}

/// `ppo.resolve_tol`: with the plans converged only to 1e-6 (`mpc.native.tol`), PPO's
/// re-solves still converge to 1e-9 by default: the rollouts (and the warm-up) are those of
/// the same plans either way, the re-solved μ_Θ that PPO differentiates are not.
#[test]
fn ppo_re_solves_converge_to_their_own_tolerance() {
    let task = trifinger::Task::builtin("cube").unwrap();
    let run = |resolve_tol: f64| {
        let mut c = tiny(Method::LcsRl);
        c.mpc.native.tol = 1e-6;
        c.ppo.resolve_tol = resolve_tol;
        let mut r = RlRun::new(c, &cube()).unwrap();
        while !r.is_done() {
            r.step(&task).unwrap();
        }
        r
    };
    let (tight, loose) = (run(1e-9), run(1e-6));
    // The warm-up plans with mpc.native.tol alone: the same numbers.
    assert_eq!(
        strip_wall(&tight.metrics[..2]),
        strip_wall(&loose.metrics[..2])
    );
    // The first main-phase iteration acts with the same plans, and re-solves them to 1e-9 or
    // stops at 1e-6: its PPO figures differ.
    let (a, b) = (&tight.metrics[2], &loose.metrics[2]);
    assert_eq!(a.rollout_success, b.rollout_success);
    assert_eq!(
        a.diagnostics["episode_return"],
        b.diagnostics["episode_return"]
    );
    assert_ne!(
        a.diagnostics["mu_gap_before"],
        b.diagnostics["mu_gap_before"]
    );
    assert_ne!(a.ppo_loss, b.ppo_loss);
    // A re-solve tolerance above 1e-6 is refused.
    let mut c = tiny(Method::LcsRl);
    c.ppo.resolve_tol = 1e-5;
    let err = RlRun::new(c, &cube()).unwrap_err().to_string();
    assert!(err.contains("ppo.resolve_tol"), "{err}");
}

/// A tiny LCS-RL run from a learned cube model (so that the hand-over's candidates differ
/// on the fixed goals: the warm-up's model, fine-tuned from it, against refits of 80 steps
/// of data from random Θ).
fn from_learned(cfg: TrainConfig, task: &trifinger::Task) -> RlRun {
    let m = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../lcsrl/fixtures/bench/cube-lcsrl-seed1.model.json"
    );
    let params = lcs::LcsParams::load(std::path::Path::new(m)).unwrap();
    RlRun::new(cfg, task)
        .unwrap()
        .with_initial_model(params)
        .unwrap()
}

#[test]
fn the_handover_starts_the_main_phase_from_the_best_fit_on_the_fixed_goals() {
    let task = cube();
    let mut cfg = tiny(Method::LcsRl);
    cfg.eval.n_goals = 6;
    let mut plain = from_learned(cfg.clone(), &task);
    cfg.ppo.handover_fits = 2;
    let mut a = from_learned(cfg.clone(), &task);
    for r in [&mut a, &mut plain] {
        while !r.is_done() {
            r.step(&task).unwrap();
        }
    }
    let m = &a.metrics[2];
    assert_eq!(m.iter, 2, "the first main-phase iteration");
    let succ: Vec<f64> = (0..3)
        .map(|k| m.diagnostics[&format!("handover_success_{k}")])
        .collect();
    let chosen = m.diagnostics["handover_chosen"] as usize;
    // The chosen one succeeds most often, the earliest of the best on a tie.
    let best = succ.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(succ[chosen], best, "{succ:?}");
    assert!(succ[..chosen].iter().all(|&s| s < best), "{succ:?}");
    // The candidates are different models: not all equally good.
    assert!(succ.iter().any(|&s| s < best), "{succ:?}");
    // Only the first main-phase iteration carries them, and the warm-up is the same.
    assert!(a.metrics[3]
        .diagnostics
        .keys()
        .all(|k| !k.starts_with("handover")));
    assert_eq!(strip_wall(&plain.metrics[..2]), strip_wall(&a.metrics[..2]));
    // The warm-up's model chosen: the main phase as without the option.
    if chosen == 0 {
        assert_eq!(plain.theta, a.theta);
    } else {
        assert_ne!(plain.theta, a.theta);
    }
    // Deterministic, and a resume just before the hand-over redoes the same choice.
    resumed_before_the_handover_ends_as(cfg, &task, &a);
}

/// A run of `cfg` checkpointed after its two warm-up iterations and resumed ends as `a` did:
/// the same hand-over, the same metrics and Θ.
fn resumed_before_the_handover_ends_as(cfg: TrainConfig, task: &trifinger::Task, a: &RlRun) {
    let mut b = from_learned(cfg, task);
    b.step(task).unwrap();
    b.step(task).unwrap();
    let mut b = RlRun::from_checkpoint(&b.to_checkpoint()).unwrap();
    while !b.is_done() {
        b.step(task).unwrap();
    }
    assert_eq!(strip_wall(&b.metrics), strip_wall(&a.metrics));
    assert_eq!(b.theta, a.theta);
}

/// `ppo.handover_best`: the warm-up's models at its evaluations join the hand-over's
/// candidates (the last warm-up model's copy skipped), the best on the fixed goals within the
/// main phase's bounds is chosen (the last on a tie), and a resume keeps the candidates.
#[test]
fn the_handover_can_start_from_the_warm_ups_best_evaluated_model() {
    let task = cube();
    let mut cfg = tiny(Method::LcsRl);
    cfg.eval.n_goals = 6;
    cfg.eval.every = 1;
    let mut plain = from_learned(cfg.clone(), &task);
    cfg.ppo.handover_best = true;
    let mut a = from_learned(cfg.clone(), &task);
    for r in [&mut a, &mut plain] {
        while !r.is_done() {
            r.step(&task).unwrap();
        }
    }
    // Both warm-up iterations were evaluated: two snapshots, the second the last model.
    assert_eq!(a.warmup_snapshots.len(), 2);
    assert!(plain.warmup_snapshots.is_empty());
    let m = &a.metrics[2];
    let succ: Vec<f64> = (0..2)
        .map(|k| m.diagnostics[&format!("handover_success_{k}")])
        .collect();
    assert!(
        !m.diagnostics.contains_key("handover_success_2"),
        "the last model once"
    );
    let chosen = m.diagnostics["handover_chosen"] as usize;
    let best = succ.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(succ[chosen], best, "{succ:?}");
    assert!(succ[..chosen].iter().all(|&s| s < best), "{succ:?}");
    assert_eq!(
        m.diagnostics.get("handover_iter").copied(),
        (chosen == 1).then_some(0.0)
    );
    // The warm-up is the same run; the main phase as without the option iff the last
    // model was chosen.
    assert_eq!(strip_wall(&plain.metrics[..2]), strip_wall(&a.metrics[..2]));
    assert_eq!(chosen == 0, plain.theta == a.theta);
    // A resume just before the hand-over has the snapshots and makes the same choice.
    resumed_before_the_handover_ends_as(cfg, &task, &a);
}

#[test]
fn an_initial_model_of_another_s_or_learn_c_is_refused_naming_the_setting() {
    // A run rebuilds its model from Θ with the configuration's s and learn_c; a model that
    // differs in either would change at the first resume.
    let m = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../lcsrl/fixtures/bench/cube-lcsrl-seed1.model.json"
    );
    let params = lcs::LcsParams::load(std::path::Path::new(m)).unwrap();
    let cfg = tiny(Method::LcsRl);
    assert!(RlRun::new(cfg.clone(), &cube())
        .unwrap()
        .with_initial_model(params.clone())
        .is_ok());
    let mut other_s = params.clone();
    other_s.s *= 2.0;
    let e = RlRun::new(cfg.clone(), &cube())
        .unwrap()
        .with_initial_model(other_s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("lcs.s") && e.contains("set [lcs] s ="), "{e}");
    let mut other_c = cfg;
    other_c.lcs.learn_c = !params.learn_c;
    let e = RlRun::new(other_c, &cube())
        .unwrap()
        .with_initial_model(params)
        .unwrap_err()
        .to_string();
    assert!(e.contains("learn_c"), "{e}");
}
