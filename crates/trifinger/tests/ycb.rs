//! The YCB object tasks (issue 8): each loads from its cached convex decomposition (installed
//! by `bash scripts/setup_ycb.sh`, which scripts/test.sh runs), rests stably on the table,
//! and can be pushed by the fingertips through the controller of docs/reference.md §6.

use mujoco_rs::prelude::*;
use trifinger::task::Shape;
use trifinger::{ycb, Env, Task, TaskError};

const OBJECTS: [&str; 6] = ["sugar-box", "fish-can", "mug", "wrench", "clamp", "banana"];

fn tip_xy(x: &[f64; 9], i: usize) -> [f64; 2] {
    [x[3 + 2 * i], x[4 + 2 * i]]
}

/// Tilt (rad) of the body z axis from the world z, from a unit quaternion (w, x, y, z).
fn tilt(q: [f64; 4]) -> f64 {
    let zz = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]);
    zz.clamp(-1.0, 1.0).acos()
}

#[test]
fn each_object_loads_with_its_mass_and_the_centre_of_mass_as_origin() {
    for name in OBJECTS {
        let task = Task::builtin(name).unwrap();
        let cache = match &task.object.shape {
            Shape::Ycb { name, parts } => {
                assert!(!parts.is_empty(), "{name}: resolved at load");
                name.clone()
            }
            s => panic!("{name}: shape {s:?}"),
        };
        let cached = ycb::read_cached(&cache).unwrap();
        // The task file names the object and only the name is written back.
        let text = task.to_toml();
        assert!(
            text.contains("type = \"ycb\"") && !text.contains("vertices"),
            "{text}"
        );
        assert_eq!(Task::from_toml_str(&text).unwrap(), task);
        let env = Env::new(&task).unwrap();
        let model = env.mj_data().model();
        let body = model.name_to_id(MjtObjBase::mjOBJ_BODY, "object").unwrap();
        let m = model.body_mass()[body];
        assert!((m - task.object.mass).abs() < 1e-9, "{name}: mass {m}");
        // MuJoCo's centre of mass of the parts is the object frame's origin (p_obj).
        let ipos = model.body_ipos()[body];
        let off = (ipos[0].powi(2) + ipos[1].powi(2) + ipos[2].powi(2)).sqrt();
        assert!(
            off < 1e-4,
            "{name}: centre of mass {ipos:?} from the origin"
        );
        assert!(
            (task.object.shape.rest_height() - cached.rest_height).abs() < 1e-6,
            "{name}"
        );
        eprintln!(
            "{name}: {} convex parts, extent {:.0?} mm, centre of mass {:.1} mm above the table",
            cached.parts.len(),
            cached.extent.map(|e| e * 1000.0),
            cached.rest_height * 1000.0
        );
    }
}

#[test]
fn each_object_rests_stably_for_2_s() {
    for name in OBJECTS {
        let task = Task::builtin(name).unwrap();
        let mut env = Env::new(&task).unwrap();
        let x0 = env.reset(3, None);
        let (p0, q0) = env.object_pose();
        assert!(
            (p0[2] - task.object.shape.rest_height()).abs() < 1e-3,
            "{name}: starts at z {} (rest {})",
            p0[2],
            task.object.shape.rest_height()
        );
        assert!(tilt(q0) < 0.03, "{name}: starts tilted by {}", tilt(q0));
        // The fingertips hold their start positions for 2 s.
        let hold = [0, 1, 2].map(|i| tip_xy(&x0, i));
        let n = (2.0 / task.physics.timestep).round() as usize;
        env.run_osc(&hold, n, |_| {});
        let (p, q) = env.object_pose();
        let drift = (p[0] - p0[0]).hypot(p[1] - p0[1]);
        let dz = (p[2] - p0[2]).abs();
        let dtilt = (tilt(q) - tilt(q0)).abs();
        let yaw = |q: [f64; 4]| {
            (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
        };
        let dyaw = (yaw(q) - yaw(q0)).abs();
        eprintln!("{name}: after 2 s drift {drift:.1e} m, dz {dz:.1e} m, tilt change {dtilt:.1e} rad, yaw change {dyaw:.1e} rad");
        assert!(drift < 1e-3, "{name}: slid {drift} m");
        assert!(dz < 1e-3, "{name}: sank or rose {dz} m");
        assert!(dtilt < 0.01, "{name}: tilted by {dtilt} rad");
        assert!(dyaw < 0.01, "{name}: turned by {dyaw} rad");
    }
}

#[test]
fn each_object_is_pushed_by_one_fingertip() {
    // Finger 0 starts on the +x side of every object (the object frames are chosen so that it
    // is clear of it) and pushes along −x for 15 steps; the others hold.
    for name in OBJECTS {
        let task = Task::builtin(name).unwrap();
        let mut env = Env::new(&task).unwrap();
        let x0 = env.reset(1, None);
        let mut x = x0;
        for _ in 0..15 {
            x = env.step(&[-0.015, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap().state;
        }
        let dx = x[0] - x0[0];
        eprintln!("{name}: pushed {dx:+.3} m along x in 15 steps");
        assert!(dx < -0.02, "{name}: moved only {dx} m");
    }
}

/// Normal force (N) that fingertip i exerts on the object (its contacts with the table are
/// left out).
fn tip_on_object_force(env: &Env, i: usize) -> f64 {
    let d = env.mj_data();
    let m = d.model();
    let tip = m
        .name_to_id(MjtObjBase::mjOBJ_GEOM, &format!("tip{i}"))
        .unwrap() as i32;
    let body = m.name_to_id(MjtObjBase::mjOBJ_BODY, "object").unwrap() as i32;
    let mut f = 0.0;
    for (k, c) in d.contact().iter().enumerate() {
        let other = if c.geom[0] == tip {
            c.geom[1]
        } else if c.geom[1] == tip {
            c.geom[0]
        } else {
            continue;
        };
        if m.geom_bodyid()[other as usize] == body {
            f += d.contact_force(k)[0];
        }
    }
    f
}

#[test]
fn a_fingertip_pushes_with_about_0_3_newton_too_little_for_the_real_masses() {
    // The finding behind the YCB tasks' masses (docs/trifinger.md, "YCB objects"): the OSC commands an
    // acceleration, kp Δp with Δp <= 0.015 m (target = current tip + u), so a blocked
    // fingertip pushes with about Λ kp 0.015 m, Λ = (J M⁻¹ Jᵀ)⁻¹ its reflected mass (a few
    // tens of grams). An immovable cube: each finger in turn pushes toward it for 3 s.
    let mut task = Task::builtin("cube-real").unwrap();
    task.object.mass = 1000.0;
    task.episode_len = 30;
    let mut forces = vec![];
    for i in 0..3 {
        let mut env = Env::new(&task).unwrap();
        let x0 = env.reset(0, None);
        let p = tip_xy(&x0, i);
        let n = p[0].hypot(p[1]);
        let mut u = [0.0; 6];
        u[2 * i] = -0.015 * p[0] / n;
        u[2 * i + 1] = -0.015 * p[1] / n;
        for _ in 0..task.episode_len {
            env.step(&u).unwrap();
        }
        forces.push(tip_on_object_force(&env, i));
    }
    eprintln!("steady push force of each fingertip: {forces:.3?} N");
    let g = 9.81;
    let mu = task.robot.table_friction.max(task.object.friction);
    for f in &forces {
        assert!(*f > 0.15 && *f < 0.5, "fingertip force {f} N");
    }
    let all_three: f64 = forces.iter().sum();
    // The real masses (docs/reference.md §6) need mu m g to slide: even all three fingertips together
    // cannot slide the real sugar box (514 g) or wrench (252 g); one cannot slide the real
    // cube (94 g). The tasks' masses (x 0.01/0.094, as the baseline's cube) need at most 0.27 N.
    for (what, m) in [("sugar box", 0.514), ("wrench", 0.252)] {
        assert!(mu * m * g > all_three, "{what}: {} N", mu * m * g);
    }
    assert!(mu * 0.094 * g > forces[0]);
    for name in OBJECTS {
        let t = Task::builtin(name).unwrap();
        assert!(mu * t.object.mass * g < forces.iter().cloned().fold(f64::MAX, f64::min));
    }
}

#[test]
fn the_sugar_box_is_its_scans_bounding_box_on_its_side_and_the_scan_is_kept() {
    // Issue 14, ninth round: the built-in box lies on its 176 × 48 mm side, 93 mm tall, x along
    // its length, as the bounding box of its scan in that pose (8 vertices); `sugar_box_scan`
    // is the scan's hull in the same pose, `sugar_box_upright` (the pose before,
    // `experiments/sugar-box/sb-light.toml`) the scan on its 93 × 48 mm end.
    let bx = ycb::read_cached("sugar_box").unwrap();
    let scan = ycb::read_cached("sugar_box_scan").unwrap();
    let up = ycb::read_cached("sugar_box_upright").unwrap();
    assert_eq!(bx.parts.len(), 1);
    assert_eq!(bx.parts[0].len(), 8);
    let [x, y, z] = bx.extent;
    assert!(
        x > 0.17 && (0.04..0.055).contains(&y) && (0.085..0.1).contains(&z),
        "{:?}",
        bx.extent
    );
    // A box centred on its centre of mass: each vertex at ± half the extent.
    for v in &bx.parts[0] {
        for a in 0..3 {
            assert!((v[a].abs() - bx.extent[a] / 2.0).abs() < 1e-6, "{v:?}");
        }
    }
    assert!((bx.rest_height - z / 2.0).abs() < 1e-6);
    for a in 0..3 {
        assert!((scan.extent[a] - bx.extent[a]).abs() < 1e-6, "{a}");
    }
    // The same scan on its end: the same three sides (within the flattening).
    let [ux, uy, uz] = up.extent;
    assert!((x - uz).abs() < 0.006 && (y - uy).abs() < 0.006 && (z - ux).abs() < 0.006);
    assert!(bx.rest_height < 0.55 * up.rest_height);
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/sugar-box/sb-light.toml"
    );
    let task = Task::from_file(file).unwrap();
    assert!((task.object.shape.rest_height() - up.rest_height).abs() < 1e-6);
}

#[test]
fn unknown_or_missing_objects_are_named_with_the_command_to_run() {
    let dir = std::env::temp_dir().join(format!("ycb-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let e = ycb::read_cached_in(&dir, "fish_can").unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, TaskError::Ycb { .. })
            && msg.contains("fish_can")
            && msg.contains("bash scripts/setup_ycb.sh"),
        "{msg}"
    );
    std::fs::write(dir.join("mug.json"), "{\"format\": 1").unwrap();
    let msg = ycb::read_cached_in(&dir, "mug").unwrap_err().to_string();
    assert!(msg.contains("mug") && msg.contains("setup_ycb.sh"), "{msg}");
    std::fs::remove_dir_all(&dir).ok();
    let text = Task::builtin_toml("fish-can")
        .unwrap()
        .replace("name = \"fish_can\"", "name = \"pyramid\"");
    let msg = Task::from_toml_str(&text).unwrap_err().to_string();
    assert!(msg.contains("pyramid") && msg.contains("fish_can"), "{msg}");
}

#[test]
fn the_animation_draws_the_fish_cans_true_footprint() {
    // One frame of the fish can at rest: the silhouette (fill and outline) covers its
    // footprint, a disc 86 mm across (13 000 pixels at 1500 px/m), not more and not less.
    use trifinger::render::{write_gif, Frame};
    let task = Task::builtin("fish-can").unwrap();
    let mut env = Env::new(&task).unwrap();
    env.reset(2, None);
    let frames = vec![Frame::from_env(&env)];
    let goal = trifinger::Goal {
        pos: [0.1, 0.1],
        yaw: 0.0,
    };
    let path = std::env::temp_dir().join(format!("ycb-can-{}.gif", std::process::id()));
    write_gif(&path, &task, &goal, &frames, 100).unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::fs::File::open(&path).unwrap()).unwrap();
    let f = dec.read_next_frame().unwrap().unwrap();
    let blue = f
        .buffer
        .chunks(4)
        .filter(|c| c[2] > 200 && c[0] < 160 && c[1] < 180)
        .count() as f64;
    std::fs::remove_file(&path).ok();
    let d = ycb::read_cached("fish_can").unwrap().extent[0];
    let px_per_m = 480.0 / 0.32;
    let disc = std::f64::consts::PI * (d / 2.0 * px_per_m).powi(2);
    eprintln!("fish can silhouette: {blue} pixels, disc of {d} m: {disc:.0} pixels");
    assert!((blue / disc - 1.0).abs() < 0.1, "{blue} vs {disc}");
}

/// Issue 16, item 8: the scripted push policy (`lcsrl rollout --policy push`) reaches and
/// pushes every built-in object: over 6 goals 6 cm away in six directions it brings each object
/// at least 2 cm closer to the goal on at least one, and the cubes, the fish can, the mug and the
/// clamp on at least 4 (before the policy measured distances from the footprint's support at
/// the object's yaw, it stood off a long object by its largest radius: the clamp 1 of 6). Still
/// unreliable, and printed: the wrench and the banana (2–3 of 6), the real-mass cube (one
/// fingertip pushes 94 g slowly) and the tall sugar box (pushed, it also turns and slides
/// sideways).
#[test]
fn the_push_policy_reaches_and_pushes_every_builtin_object() {
    use trifinger::policy::PushPolicy;
    use trifinger::Goal;
    const RELIABLE: [&str; 5] = ["cube", "cube-jp", "fish-can", "mug", "clamp"];
    let mut failed = Vec::new();
    for name in Task::builtin_names() {
        let task = Task::builtin(name).unwrap();
        let mut env = Env::new(&task).unwrap();
        let mut policy = PushPolicy::new(&task);
        let mut closer = 0;
        let mut report = Vec::new();
        for k in 0..6 {
            let a = k as f64 * std::f64::consts::PI / 3.0 + 0.3;
            let x0 = env.reset(k, None);
            let goal = Goal {
                pos: [x0[0] + 0.06 * a.cos(), x0[1] + 0.06 * a.sin()],
                yaw: 0.0,
            };
            policy.reset();
            let mut x = x0;
            for _ in 0..task.episode_len {
                let u = policy.act(&x, &goal);
                x = env.step(&u).unwrap().state;
            }
            let d0 = (x0[0] - goal.pos[0]).hypot(x0[1] - goal.pos[1]);
            let d1 = (x[0] - goal.pos[0]).hypot(x[1] - goal.pos[1]);
            report.push(format!("{:.0}", (d0 - d1) * 1000.0));
            if d0 - d1 >= 0.02 {
                closer += 1;
            }
        }
        eprintln!("{name}: mm closer per goal {report:?}");
        let need = if RELIABLE.contains(name) { 4 } else { 1 };
        if closer < need {
            failed.push(format!(
                "{name} ({closer} of 6, needs {need}: {report:?} mm)"
            ));
        }
    }
    assert!(failed.is_empty(), "push policy fails on {failed:?}");
}

/// `object.mirror_symmetric`: a scan of a symmetric object may be declared mirror-symmetric, as
/// the built-in sugar box, fish can and mug are, and the wrench as an approximation (what needs
/// the task's symmetry then accepts it); a declaration the footprint contradicts is refused,
/// with the measured share named.
#[test]
fn only_objects_with_a_nearly_symmetric_footprint_may_be_declared_mirror_symmetric() {
    use trifinger::symmetry::{footprint_asymmetry, mirror_asymmetry, MAX_DECLARED_ASYMMETRY};
    for name in OBJECTS {
        let mut task = Task::builtin(name).unwrap();
        let declared = task.object.mirror_symmetric == Some(true);
        assert_eq!(
            declared,
            ["sugar-box", "fish-can", "mug", "wrench"].contains(&name),
            "{name}: the built-in tasks declare the (nearly) symmetric objects"
        );
        assert_eq!(mirror_asymmetry(&task).is_none(), declared, "{name}");
        task.object.mirror_symmetric = None;
        let a = footprint_asymmetry(&task);
        eprintln!(
            "{name}: {:.1}% of the footprint outside its reflection",
            100.0 * a
        );
        // A scan is not exactly symmetric; the sugar box, its scan's bounding box, is.
        assert_eq!(
            mirror_asymmetry(&task).is_none(),
            name == "sugar-box",
            "{name}: exact symmetry"
        );
        task.object.mirror_symmetric = Some(true);
        let text = task.to_toml();
        assert!(text.contains("mirror_symmetric = true"), "{text}");
        match Task::from_toml_str(&text) {
            Ok(t) => {
                assert!(a <= MAX_DECLARED_ASYMMETRY, "{name}: {a}");
                assert!(mirror_asymmetry(&t).is_none(), "{name}");
            }
            Err(e) => {
                assert!(a > MAX_DECLARED_ASYMMETRY, "{name}: {a}");
                let msg = e.to_string();
                assert!(
                    msg.contains("object.mirror_symmetric") && msg.contains('%'),
                    "{msg}"
                );
            }
        }
    }
    let fish = Task::builtin("fish-can").unwrap();
    assert!(footprint_asymmetry(&fish) < 0.06, "the can is nearly round");
    let banana = Task::builtin("banana").unwrap();
    assert!(
        footprint_asymmetry(&banana) > 0.4,
        "the banana is a crescent"
    );
}
