//! The TriFinger task against MuJoCo itself (issue 2, "What must be shown").

use std::sync::Arc;

use mujoco_rs::prelude::*;
use trifinger::policy::{PushPolicy, RandomPolicy};
use trifinger::task::{Part, Shape};
use trifinger::{Env, Goal, Task, TaskError};

fn cube() -> Task {
    Task::builtin("cube").unwrap()
}

#[test]
fn osc_reaches_targets_within_2mm_in_1s_and_holds_the_height_within_3mm() {
    for name in Task::builtin_names() {
        let task = Task::builtin(name).unwrap();
        let mut env = Env::new(&task).unwrap();
        let x0 = env.reset(5, None);
        // Each fingertip to a point 3 cm away (2 cm outward, 2 cm sideways): reachable, and
        // clear of the object.
        let mut targets = [[0.0; 2]; 3];
        for i in 0..3 {
            let (px, py) = (x0[3 + 2 * i], x0[4 + 2 * i]);
            let r = px.hypot(py);
            let (ox, oy) = (px / r, py / r);
            targets[i] = [px + 0.02 * ox - 0.02 * oy, py + 0.02 * oy + 0.02 * ox];
        }
        let h = task.osc.tip_height;
        let n = (1.0 / task.physics.timestep).round() as usize; // 1 s
        let mut worst_height: f64 = 0.0;
        let mut last = [[0.0; 3]; 3];
        env.run_osc(&targets, n, |tips| {
            for t in tips {
                worst_height = worst_height.max((t[2] - h).abs());
            }
            last = *tips;
        });
        for i in 0..3 {
            let err = (last[i][0] - targets[i][0]).hypot(last[i][1] - targets[i][1]);
            assert!(
                err < 0.002,
                "{name}: fingertip {i} is {err} m from its target after 1 s"
            );
        }
        assert!(
            worst_height < 0.003,
            "{name}: height deviated by {worst_height} m"
        );
        let worst_err = (0..3)
            .map(|i| (last[i][0] - targets[i][0]).hypot(last[i][1] - targets[i][1]))
            .fold(0.0, f64::max);
        eprintln!("{name}: after 1 s the worst fingertip error is {worst_err:.2e} m, worst height deviation {worst_height:.2e} m");
        // And the state after a reset starts at the held height.
        env.reset(5, None);
        for t in env.tip_positions() {
            assert!(
                (t[2] - h).abs() < 0.003,
                "{name}: tip height {} after reset",
                t[2]
            );
        }
    }
}

#[test]
fn state_equals_mujoco_site_and_body_positions() {
    let task = cube();
    let mut env = Env::new(&task).unwrap();
    env.reset(11, None);
    let mut policy = RandomPolicy::new(&task, 11);
    for _ in 0..8 {
        let u = policy.act(&env.state());
        let step = env.step(&u).unwrap();
        assert_eq!(step.info.tilt, env.object_tilt());
    }
    let x = env.state();
    // An independent MjData at the env's qpos, forward kinematics from scratch.
    let model: Arc<MjModel> = env.mj_data().model_clone();
    let mut data = MjData::new(model.clone());
    data.qpos_mut().copy_from_slice(env.mj_data().qpos());
    data.forward();
    for i in 0..3 {
        let site = model
            .name_to_id(MjtObjBase::mjOBJ_SITE, &format!("tip{i}"))
            .unwrap();
        let p = data.site_xpos()[site];
        assert_eq!([x[3 + 2 * i], x[4 + 2 * i]], [p[0], p[1]], "fingertip {i}");
        let geom = model
            .name_to_id(MjtObjBase::mjOBJ_GEOM, &format!("tip{i}"))
            .unwrap();
        let g = data.geom_xpos()[geom];
        assert!((g[0] - p[0]).abs() < 1e-12 && (g[1] - p[1]).abs() < 1e-12);
    }
    let body = model.name_to_id(MjtObjBase::mjOBJ_BODY, "object").unwrap();
    let b = data.xpos()[body];
    assert_eq!([x[0], x[1]], [b[0], b[1]]);
    let m = data.xmat()[body]; // row-major rotation

    // The step's tilt diagnostic is the angle of the body's z axis from the world's.
    assert!((env.object_tilt() - m[8].clamp(-1.0, 1.0).acos()).abs() < 1e-7);
    let yaw = m[3].atan2(m[0]);
    let d = (x[2] - yaw).rem_euclid(2.0 * std::f64::consts::PI);
    assert!(
        d.min(2.0 * std::f64::consts::PI - d) < 1e-9,
        "yaw {} vs {}",
        x[2],
        yaw
    );
}

#[test]
fn pushing_with_one_fingertip_moves_the_cube_the_way_it_is_pushed() {
    // Finger 0 sits on the +x side: drive it straight along −x, the others hold still.
    let task = cube();
    let mut env = Env::new(&task).unwrap();
    let x0 = env.reset(2, None);
    let mut x = x0;
    for _ in 0..12 {
        x = env.step(&[-0.015, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap().state;
    }
    let dx = x[0] - x0[0];
    assert!(dx < -0.02, "cube moved {dx} m along x (pushed along −x)");
    assert!((x[1] - x0[1]).abs() < dx.abs(), "mostly along the push");
}

#[test]
fn push_policy_moves_the_cube_toward_goals() {
    let task = cube();
    let mut env = Env::new(&task).unwrap();
    let mut policy = PushPolicy::new(&task);
    let mut improved = 0;
    let goals = [
        [-0.06, 0.0],
        [0.05, 0.05],
        [0.0, -0.06],
        [0.06, -0.03],
        [-0.04, 0.05],
    ];
    for (k, g) in goals.iter().enumerate() {
        let goal = Goal { pos: *g, yaw: 0.0 };
        let x0 = env.reset(k as u64, Some(goal));
        policy.reset();
        let mut x = x0;
        for _ in 0..task.episode_len {
            let u = policy.act(&x, &goal);
            x = env.step(&u).unwrap().state;
        }
        let d0 = (x0[0] - g[0]).hypot(x0[1] - g[1]);
        let d1 = (x[0] - g[0]).hypot(x[1] - g[1]);
        // Displacement along the direction to the goal.
        let along = ((x[0] - x0[0]) * (g[0] - x0[0]) + (x[1] - x0[1]) * (g[1] - x0[1])) / d0;
        if d1 < 0.5 * d0 && along > 0.02 {
            improved += 1;
        }
    }
    assert!(
        improved >= 4,
        "push policy brought only {improved} of 5 cubes halfway to the goal"
    );
}

#[test]
fn same_seed_same_trajectory_bit_for_bit() {
    let task = cube();
    let run = |seed: u64| {
        let mut env = Env::new(&task).unwrap();
        let mut policy = RandomPolicy::new(&task, seed);
        let mut states = vec![env.reset(seed, None)];
        let mut rewards = vec![];
        for _ in 0..task.episode_len {
            let r = env.step(&policy.act(states.last().unwrap())).unwrap();
            states.push(r.state);
            rewards.push(r.reward);
        }
        (env.goal(), states, rewards)
    };
    let a = run(7);
    let b = run(7);
    let bits =
        |v: &Vec<[f64; 9]>| -> Vec<u64> { v.iter().flatten().map(|f| f.to_bits()).collect() };
    assert_eq!(a.0, b.0);
    assert_eq!(bits(&a.1), bits(&b.1));
    assert_eq!(
        a.2.iter().map(|f| f.to_bits()).collect::<Vec<_>>(),
        b.2.iter().map(|f| f.to_bits()).collect::<Vec<_>>()
    );
    let c = run(8);
    assert_ne!(bits(&a.1), bits(&c.1), "different seeds differ");
    // A reused environment gives the same episode as a fresh one.
    let mut env = Env::new(&task).unwrap();
    env.reset(99, None);
    env.step(&[0.01; 6]).unwrap();
    let x0 = env.reset(7, None);
    assert_eq!(x0.map(f64::to_bits), a.1[0].map(f64::to_bits));
}

#[test]
fn explicit_goal_leaves_the_initial_state_unchanged() {
    let task = cube();
    let mut env = Env::new(&task).unwrap();
    let x_sampled = env.reset(3, None);
    let sampled = env.goal();
    assert!(sampled.pos[0].abs() <= 0.06 && sampled.yaw.abs() <= 0.5);
    let goal = Goal {
        pos: [0.01, -0.02],
        yaw: 0.3,
    };
    let x_given = env.reset(3, Some(goal));
    assert_eq!(env.goal(), goal);
    assert_eq!(x_sampled, x_given);
}

#[test]
fn reward_is_minus_cost_and_the_fail_penalty_at_the_end() {
    let task = cube();
    let mut env = Env::new(&task).unwrap();
    // A goal far away: no success within the episode with zero actions.
    env.reset(
        4,
        Some(Goal {
            pos: [0.06, 0.06],
            yaw: 0.5,
        }),
    );
    for t in 0..task.episode_len {
        let x = env.state();
        let u = [0.1, 0.0, 0.0, -0.1, 0.0, 0.0]; // clipped to ±0.015
        let r = env.step(&u).unwrap();
        let uc = [0.015, 0.0, 0.0, -0.015, 0.0, 0.0];
        let c = trifinger::stage_cost(&task.cost, &x, &uc, &env.goal());
        assert_eq!(r.info.cost, c);
        let last = t + 1 == task.episode_len;
        assert_eq!(r.done, last);
        let expect = if last { -c - task.fail_penalty } else { -c };
        assert_eq!(r.reward, expect);
        assert!(!r.info.success);
    }
    // Stepping past the end is an error.
    let e = env.step(&[0.0; 6]).unwrap_err();
    assert!(matches!(e, TaskError::EpisodeOver { t: 20 }), "{e}");
}

#[test]
fn bad_input_gives_errors_naming_the_problem() {
    let task = cube();
    let mut env = Env::new(&task).unwrap();
    env.reset(0, None);
    let e = env.step(&[0.0; 5]).unwrap_err();
    assert!(matches!(
        e,
        TaskError::ActionLength {
            expected: 6,
            got: 5
        }
    ));
    assert!(e.to_string().contains("length 5"), "{e}");
    let e = env.step(&[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(e, TaskError::NonFiniteAction { index: 2, .. }));
    assert!(
        e.to_string().contains("component 2") && e.to_string().contains("NaN"),
        "{e}"
    );
    assert_eq!(env.t(), 0, "rejected actions do not advance the episode");

    let e = Task::builtin("pyramid").unwrap_err();
    assert!(
        e.to_string().contains("unknown task 'pyramid'") && e.to_string().contains("cube"),
        "{e}"
    );

    // Malformed files: bad syntax, a misspelt key, a wrong type, a missing section, a bad value.
    let dir = std::env::temp_dir().join(format!("trifinger-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = Task::builtin_toml("cube").unwrap();
    let cases = [
        (
            good.replace("episode_len = 20", "episode_len = = 20"),
            "episode_len",
        ),
        (
            good.replace("tip_obj = 10.0", "tip_obj_weight = 10.0"),
            "tip_obj_weight",
        ),
        (good.replace("kp = 1000.0", "kp = \"stiff\""), "kp"),
        (good.replace("[osc]", "[osc_removed]"), "osc"),
        (good.replace("mass = 0.01 ", "mass = -0.01 "), "object.mass"),
        (
            good.replace("type = \"box\"", "type = \"pyramid\""),
            "pyramid",
        ),
    ];
    for (k, (text, needle)) in cases.iter().enumerate() {
        assert_ne!(text, good, "case {k} changed nothing");
        let path = dir.join(format!("bad{k}.toml"));
        std::fs::write(&path, text).unwrap();
        let e = Task::from_file(&path).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains(needle) && msg.contains(&path.display().to_string()),
            "case {k}: message does not name '{needle}' and the file: {msg}"
        );
    }
    let e = Task::from_file(dir.join("missing.toml")).unwrap_err();
    assert!(
        matches!(e, TaskError::Io { .. }) && e.to_string().contains("missing.toml"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn tasks_round_trip_through_toml_and_set_the_object_mass() {
    for name in Task::builtin_names() {
        let task = Task::builtin(name).unwrap();
        assert_eq!(&task.name, name);
        let back = Task::from_toml_str(&task.to_toml()).unwrap();
        assert_eq!(task, back);
        let env = Env::new(&task).unwrap();
        let model = env.mj_data().model();
        let body = model.name_to_id(MjtObjBase::mjOBJ_BODY, "object").unwrap();
        let m = model.body_mass()[body];
        assert!(
            (m - task.object.mass).abs() < 1e-9 * task.object.mass.max(1.0),
            "{name}: {m}"
        );
    }
    assert_eq!(Task::builtin("cube-real").unwrap().object.mass, 0.094);
}

#[test]
fn object_shape_is_data_cylinders_and_convex_parts_rest_on_the_table() {
    let mut can = cube();
    can.name = "can".into();
    // Light enough for one fingertip: the OSC's push force is about Λ kp |u| per step.
    can.object.mass = 0.03;
    can.object.shape = Shape::Cylinder {
        radius: 0.04275,
        half_height: 0.01675,
    };
    // An L-shaped object from two convex parts, one of them a mesh.
    let mut ell = cube();
    ell.name = "ell".into();
    ell.object.shape = Shape::ConvexParts {
        parts: vec![
            Part::Box {
                half_extents: [0.04, 0.015, 0.015],
                pos: [0.0, 0.0, 0.0],
                quat: [1.0, 0.0, 0.0, 0.0],
            },
            Part::Mesh {
                vertices: vec![
                    [-0.04, 0.015, -0.015],
                    [-0.01, 0.015, -0.015],
                    [-0.04, 0.05, -0.015],
                    [-0.01, 0.05, -0.015],
                    [-0.04, 0.015, 0.015],
                    [-0.01, 0.015, 0.015],
                    [-0.04, 0.05, 0.015],
                    [-0.01, 0.05, 0.015],
                ],
            },
        ],
    };
    let text = ell.to_toml();
    assert!(
        text.contains("convex_parts") && text.contains("mesh"),
        "{text}"
    );
    assert_eq!(Task::from_toml_str(&text).unwrap(), ell);
    for task in [can, ell] {
        let mut env = Env::new(&task).unwrap();
        env.reset(1, None);
        let (p, q) = env.object_pose();
        let rest = task.object.shape.rest_height();
        assert!(
            (p[2] - rest).abs() < 1e-3,
            "{}: z {} vs rest {}",
            task.name,
            p[2],
            rest
        );
        assert!(q[0] > 0.999, "{} stays flat", task.name);
        let model = env.mj_data().model();
        let body = model.name_to_id(MjtObjBase::mjOBJ_BODY, "object").unwrap();
        assert!((model.body_mass()[body] - task.object.mass).abs() < 1e-9);
        // The object can be pushed: finger 0 along −x.
        let x0 = env.state();
        let mut x = x0;
        for _ in 0..12 {
            x = env.step(&[-0.015, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap().state;
        }
        assert!(
            x[0] - x0[0] < -0.01,
            "{}: moved {}",
            task.name,
            x[0] - x0[0]
        );
    }
}

#[test]
fn env_is_send_and_clones_continue_identically() {
    fn assert_send<T: Send>() {}
    assert_send::<Env>();
    let task = cube();
    let mut env = Env::new(&task).unwrap();
    env.reset(21, None);
    env.step(&[0.01, 0.0, 0.0, 0.01, -0.01, 0.0]).unwrap();
    let mut twin = env.clone();
    let u = [-0.01, 0.005, 0.0, 0.0, 0.01, 0.01];
    let a = env.step(&u).unwrap();
    let b = std::thread::spawn(move || twin.step(&u).unwrap())
        .join()
        .unwrap();
    assert_eq!(a.state.map(f64::to_bits), b.state.map(f64::to_bits));
}

#[test]
fn yaw_is_continuous_through_plus_minus_pi() {
    // Start the cube near yaw −π (the reset noise widened to ±π), then turn it further
    // negative with an off-centre push: the state's yaw must pass below −π without a jump.
    let mut task = cube();
    task.reset.obj_yaw = 3.1;
    let mut env = Env::new(&task).unwrap();
    let seed = (0..200)
        .find(|&s| env.reset(s, None)[2] < -2.9)
        .expect("a seed with the start yaw below −2.9");
    let x0 = env.reset(seed, None);
    // Finger 0 (on the +x side) moves to y = −1.5 cm below the cube centre, then pushes along −x.
    let mut yaws = vec![x0[2]];
    let mut x = x0;
    for k in 0..task.episode_len {
        let u = if k < 2 {
            [
                0.0,
                (x0[1] - 0.015 - x[4]).clamp(-0.015, 0.015),
                0.0,
                0.0,
                0.0,
                0.0,
            ]
        } else {
            [-0.015, 0.0, 0.0, 0.0, 0.0, 0.0]
        };
        x = env.step(&u).unwrap().state;
        yaws.push(x[2]);
    }
    for w in yaws.windows(2) {
        assert!((w[1] - w[0]).abs() < 0.5, "yaw jumped: {yaws:?}");
    }
    let min = yaws.iter().cloned().fold(f64::MAX, f64::min);
    assert!(
        min < -std::f64::consts::PI - 0.1,
        "the cube did not turn past −π: {yaws:?}"
    );
}

#[test]
fn rollout_animation_has_one_frame_per_state() {
    use trifinger::render::{write_gif, Frame};
    let task = cube();
    let mut env = Env::new(&task).unwrap();
    env.reset(7, None);
    let mut policy = PushPolicy::new(&task);
    let mut frames = vec![Frame::from_env(&env)];
    for _ in 0..4 {
        let u = policy.act(&env.state(), &env.goal());
        env.step(&u).unwrap();
        frames.push(Frame::from_env(&env));
    }
    let path = std::env::temp_dir().join(format!("trifinger-gif-{}.gif", std::process::id()));
    write_gif(&path, &task, &env.goal(), &frames, 100).unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::fs::File::open(&path).unwrap()).unwrap();
    let (w, h) = (dec.width() as usize, dec.height() as usize);
    let mut n = 0;
    let mut first: Option<Vec<u8>> = None;
    let mut differs = false;
    while let Some(f) = dec.read_next_frame().unwrap() {
        assert_eq!((f.width as usize, f.height as usize), (w, h));
        // Object (blue fill), fingertips (red) and goal (green) are all drawn.
        let px: Vec<[u8; 4]> = f
            .buffer
            .chunks(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect();
        assert!(
            px.iter().any(|p| p[0] > 200 && p[1] < 60 && p[2] < 60),
            "red fingertips"
        );
        assert!(
            px.iter().any(|p| p[1] > 200 && p[0] < 60 && p[2] < 60),
            "green goal"
        );
        assert!(
            px.iter().any(|p| p[2] > 200 && p[0] < 160 && p[1] < 180),
            "blue object"
        );
        match &first {
            None => first = Some(f.buffer.to_vec()),
            Some(b) => differs |= b != &f.buffer.to_vec(),
        }
        n += 1;
    }
    assert_eq!(n, frames.len());
    assert!(differs, "the fingertips move between frames");
    std::fs::remove_file(&path).ok();
}

/// The reflection y → −y (`trifinger::symmetry`) maps an episode of the cube to an episode of
/// the cube: the mirrored actions from the mirrored start reach the mirrored states.
#[test]
fn a_reflected_episode_is_an_episode_of_the_simulation() {
    use trifinger::symmetry::{mirror_action, mirror_asymmetry, mirror_goal, mirror_state};
    let mut task = cube();
    assert_eq!(mirror_asymmetry(&task), None);
    // A start that is its own reflection: no reset noise.
    task.reset.obj_pos = 0.0;
    task.reset.obj_yaw = 0.0;
    task.reset.joints = 0.0;
    let mut env = Env::new(&task).unwrap();
    let mut mirrored = Env::new(&task).unwrap();
    let mut policy = PushPolicy::new(&task);
    let mut worst: f64 = 0.0;
    let mut moved: f64 = 0.0;
    for (k, g) in [[0.05, 0.04], [-0.03, -0.05], [0.0, 0.06]]
        .iter()
        .enumerate()
    {
        let goal = Goal { pos: *g, yaw: 0.3 };
        let x0 = env.reset(k as u64, Some(goal));
        let m0 = mirrored.reset(k as u64, Some(mirror_goal(&goal)));
        assert!(close(&mirror_state(&x0), &m0, 1e-9), "{x0:?} vs {m0:?}");
        policy.reset();
        let mut x = x0;
        for _ in 0..task.episode_len {
            let u = policy.act(&x, &goal);
            x = env.step(&u).unwrap().state;
            let m = mirrored.step(&mirror_action(&u)).unwrap().state;
            let want = mirror_state(&x);
            for i in 0..x.len() {
                worst = worst.max((want[i] - m[i]).abs());
            }
        }
        moved = moved.max((x[0] - x0[0]).hypot(x[1] - x0[1]));
    }
    assert!(moved > 0.02, "the pushes moved the cube only {moved} m");
    eprintln!("reflected episode: worst difference {worst:e}, cube moved {moved} m");
    assert!(
        worst < 1e-6,
        "reflected episode differs by {worst} (m or rad)"
    );
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}
