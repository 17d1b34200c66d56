//! Task description: a TOML file (built-in ones in `tasks/`), everything that defines one
//! TriFinger task — cost weights, reset and goal distributions, robot, object, controller.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::TaskError;

/// The most control steps of an episode.
pub const MAX_EPISODE_LEN: usize = 100_000;
/// The most MuJoCo substeps per control step.
pub const MAX_SUBSTEPS: usize = 100_000;
/// The longest settling at reset (s).
pub const MAX_SETTLE_S: f64 = 60.0;

/// What [`Task::sanity_problems`] and `lcsrl task check` check beyond [`Task::validate`].
pub const SANITY_CHECKS: &[&str] = &[
    "action_bound in [0.1 mm, 10 cm] per step; success_pos in [0.1 mm, 20 cm], success_yaw in [0.001, π] rad",
    "goal.pos and reset.obj_pos at most 30 cm; goal.yaw and reset.obj_yaw at most π; reset.joints at most 0.5 rad",
    "object.mass in [1 g, 5 kg]; object size along x, y and z in [2 mm, 30 cm], lower than robot.base_height",
    "every friction coefficient in [0, 2]",
    "robot.base_height in [5 cm, 1 m], base_radius at most 50 cm, link lengths in [2 cm, 50 cm], link masses in [1 g, 5 kg], link and tip radii in [1 mm, 5 cm]",
    "osc.tip_height above the tip radius, below the finger bases and within the links' reach",
    "osc.kp in [1, 1e5] 1/s², kd at most 1e3 1/s, √kp·timestep at most 0.5 (a stable controller)",
    "physics.timestep in [1e-5, 0.01] s, a control step (timestep × substeps) in [1 ms, 1 s]",
    "the simulation: 3 seeded episodes of zero actions stay stable, finite, and keep the object on the table",
];

/// Built-in tasks: (name, TOML text).
const BUILTIN: &[(&str, &str)] = &[
    ("cube", include_str!("../tasks/cube.toml")),
    ("cube-real", include_str!("../tasks/cube-real.toml")),
    ("cube-jp", include_str!("../tasks/cube-jp.toml")),
    ("sugar-box", include_str!("../tasks/sugar-box.toml")),
    ("fish-can", include_str!("../tasks/fish-can.toml")),
    ("mug", include_str!("../tasks/mug.toml")),
    ("wrench", include_str!("../tasks/wrench.toml")),
    ("clamp", include_str!("../tasks/clamp.toml")),
    ("banana", include_str!("../tasks/banana.toml")),
];

/// Weights of the stage cost C and the final cost C_f (paper eq. 13).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostWeights {
    /// Σ_i ‖p_tip_i − p_obj‖² in C.
    pub tip_obj: f64,
    /// ‖p_obj − p_goal‖² in C.
    pub obj_pos: f64,
    /// (α − α_goal)² in C.
    pub obj_yaw: f64,
    /// ‖u‖² in C.
    pub u: f64,
    /// Σ_i ‖p_tip_i − p_obj‖² in C_f.
    pub final_tip_obj: f64,
    /// ‖p_obj − p_goal‖² in C_f.
    pub final_obj_pos: f64,
    /// (α − α_goal)² in C_f.
    pub final_obj_yaw: f64,
}

impl Default for CostWeights {
    /// The paper's weights (eq. 13).
    fn default() -> Self {
        CostWeights {
            tip_obj: 10.0,
            obj_pos: 200.0,
            obj_yaw: 0.3,
            u: 200.0,
            final_tip_obj: 6.0,
            final_obj_pos: 200.0,
            final_obj_yaw: 1.5,
        }
    }
}

/// Goal distribution (eq. 11): uniform in [−pos, pos]² × [−yaw, yaw].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalRange {
    pub pos: f64,
    pub yaw: f64,
}

/// Reset distribution: uniform noise half-widths around the nominal start.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetNoise {
    /// Object xy noise (m) around the origin.
    pub obj_pos: f64,
    /// Object yaw noise (rad) around 0.
    pub obj_yaw: f64,
    /// Joint noise (rad) around `robot.q0`.
    pub joints: f64,
    /// Seconds of OSC holding the fingertips' xy at `osc.tip_height` before x0 is read.
    pub settle_time: f64,
}

/// One convex piece of an object: a primitive or a convex mesh, placed in the object frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Part {
    Box {
        half_extents: [f64; 3],
        #[serde(default)]
        pos: [f64; 3],
        /// Orientation as a unit quaternion (w, x, y, z).
        #[serde(default = "identity_quat")]
        quat: [f64; 4],
    },
    Cylinder {
        radius: f64,
        half_height: f64,
        #[serde(default)]
        pos: [f64; 3],
        #[serde(default = "identity_quat")]
        quat: [f64; 4],
    },
    Sphere {
        radius: f64,
        #[serde(default)]
        pos: [f64; 3],
    },
    /// The convex hull of these vertices (object frame, m).
    Mesh { vertices: Vec<[f64; 3]> },
}

fn identity_quat() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

/// Shape of the object, as data: one primitive or a union of convex parts (e.g. a convex
/// decomposition of a scanned mesh), or a YCB object by name. The object frame's origin is
/// its reference point (p_obj in the state); its lowest point rests on the table at reset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    Box {
        half_extents: [f64; 3],
    },
    /// Axis along z.
    Cylinder {
        radius: f64,
        half_height: f64,
    },
    ConvexParts {
        parts: Vec<Part>,
    },
    /// A scanned YCB object (`sugar_box`, `fish_can`, `mug`, `wrench`, `clamp`, `banana`, and
    /// the sugar box's scan on its side `sugar_box_scan` and on its end `sugar_box_upright`):
    /// its cached convex decomposition, read when the task is loaded ([`Shape::resolve`];
    /// see [`crate::ycb`] for the object frame). Only the name is written back to TOML.
    Ycb {
        name: String,
        #[serde(skip)]
        parts: Vec<Part>,
    },
}

impl Shape {
    /// The shape's convex parts.
    pub fn parts(&self) -> Vec<Part> {
        match self {
            Shape::Box { half_extents } => vec![Part::Box {
                half_extents: *half_extents,
                pos: [0.0; 3],
                quat: identity_quat(),
            }],
            Shape::Cylinder {
                radius,
                half_height,
            } => vec![Part::Cylinder {
                radius: *radius,
                half_height: *half_height,
                pos: [0.0; 3],
                quat: identity_quat(),
            }],
            Shape::ConvexParts { parts } | Shape::Ycb { parts, .. } => parts.clone(),
        }
    }

    /// Read the convex parts of a [`Shape::Ycb`] from the cache (installed by the set-up,
    /// see [`crate::ycb::load`]); other shapes are data already.
    pub fn resolve(&mut self) -> Result<(), TaskError> {
        if let Shape::Ycb { name, parts } = self {
            if parts.is_empty() {
                *parts = crate::ycb::load(name)?;
            }
        }
        Ok(())
    }

    /// Points on the surface of each part (object frame); the convex hull of a part's points
    /// is the part (cylinders and spheres sampled every 10°). Used for the outline and for
    /// the resting height.
    pub fn part_points(&self) -> Vec<Vec<[f64; 3]>> {
        self.parts().iter().map(part_points).collect()
    }

    /// Height of the object frame's origin above its lowest point.
    pub fn rest_height(&self) -> f64 {
        let min_z = self
            .part_points()
            .iter()
            .flatten()
            .map(|p| p[2])
            .fold(f64::INFINITY, f64::min);
        -min_z
    }
}

fn part_points(part: &Part) -> Vec<[f64; 3]> {
    let ring = |r: f64, z: f64| -> Vec<[f64; 3]> {
        (0..36)
            .map(|k| {
                let a = k as f64 * std::f64::consts::PI / 18.0;
                [r * a.cos(), r * a.sin(), z]
            })
            .collect()
    };
    let (local, pos, quat): (Vec<[f64; 3]>, [f64; 3], [f64; 4]) = match part {
        Part::Box {
            half_extents: h,
            pos,
            quat,
        } => {
            let mut v = Vec::with_capacity(8);
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    for sz in [-1.0, 1.0] {
                        v.push([sx * h[0], sy * h[1], sz * h[2]]);
                    }
                }
            }
            (v, *pos, *quat)
        }
        Part::Cylinder {
            radius,
            half_height,
            pos,
            quat,
        } => {
            let mut v = ring(*radius, -half_height);
            v.extend(ring(*radius, *half_height));
            (v, *pos, *quat)
        }
        Part::Sphere { radius, pos } => {
            let mut v = Vec::new();
            for k in -8..=8 {
                let el = k as f64 * std::f64::consts::PI / 16.0;
                v.extend(ring(radius * el.cos(), radius * el.sin()));
            }
            (v, *pos, identity_quat())
        }
        Part::Mesh { vertices } => (vertices.clone(), [0.0; 3], identity_quat()),
    };
    local
        .iter()
        .map(|p| {
            let r = quat_rotate(&quat, p);
            [r[0] + pos[0], r[1] + pos[1], r[2] + pos[2]]
        })
        .collect()
}

/// Rotate v by the unit quaternion q = (w, x, y, z).
pub(crate) fn quat_rotate(q: &[f64; 4], v: &[f64; 3]) -> [f64; 3] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let (w, x, y, z) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    // t = 2 (q_v × v); v' = v + w t + q_v × t
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// The manipulated object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Object {
    /// Total mass (kg); the density is uniform.
    pub mass: f64,
    /// Sliding friction coefficient of the object's surface (MuJoCo takes the max of a pair).
    pub friction: f64,
    pub shape: Shape,
    /// Declares the object mirror-symmetric in its own x–z plane though its shape data are not
    /// exactly (the scan of a symmetric object: a can, a box), so that what needs the task's
    /// mirror symmetry (`trifinger::symmetry`) treats it as symmetric. Refused when the
    /// footprint's measured asymmetry ([`crate::symmetry::footprint_asymmetry`]) exceeds
    /// [`crate::symmetry::MAX_DECLARED_ASYMMETRY`]. Absent: only exact symmetry counts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror_symmetric: Option<bool>,
}

/// The TriFinger robot (docs/reference.md §6): three 3-joint fingers 120° apart.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// Height of the finger bases (the upper joint) above the table (m).
    pub base_height: f64,
    /// Horizontal distance of each finger base from the arena centre (m).
    pub base_radius: f64,
    /// Middle link (middle joint to lower joint) and lower link (lower joint to the fingertip
    /// centre) lengths (m).
    pub link_lengths: [f64; 2],
    /// Masses of the upper, middle and lower links (kg; the lower includes the fingertip).
    pub link_masses: [f64; 3],
    /// Radius of the link capsules (m).
    pub link_radius: f64,
    /// Radius of the fingertip spheres (m).
    pub tip_radius: f64,
    /// Sliding friction coefficient of the fingertips.
    pub tip_friction: f64,
    /// Nominal initial joint angles of each finger (upper, middle, lower; rad).
    pub q0: [f64; 3],
    /// Joint ranges (rad) of the upper, middle and lower joints.
    pub joint_ranges: [[f64; 2]; 3],
    /// Sliding friction coefficient of the table.
    pub table_friction: f64,
}

/// Operational-space controller (docs/reference.md §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Osc {
    /// Stiffness of the desired fingertip acceleration kp Δp − kd ṗ (1/s²).
    pub kp: f64,
    /// Damping (1/s); defaults to 2 √kp (critical).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd: Option<f64>,
    /// Fingertip height held by the controller (m).
    pub tip_height: f64,
}

impl Osc {
    pub fn kd(&self) -> f64 {
        self.kd.unwrap_or(2.0 * self.kp.sqrt())
    }
}

/// Simulation timing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Physics {
    /// MuJoCo timestep (s), one OSC update per substep.
    pub timestep: f64,
    /// Substeps per control step.
    pub substeps: usize,
}

/// One TriFinger task (a TOML file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    pub name: String,
    /// Control steps per episode.
    pub episode_len: usize,
    /// Bound on each action component (m per step, eq. 10).
    pub action_bound: f64,
    /// Reward penalty at the last step when the task is not completed (eq. 14).
    pub fail_penalty: f64,
    /// Success tolerance on the object position (m, eq. 12).
    pub success_pos: f64,
    /// Success tolerance on the object yaw (rad, eq. 12).
    pub success_yaw: f64,
    pub cost: CostWeights,
    pub goal: GoalRange,
    pub reset: ResetNoise,
    pub object: Object,
    pub robot: Robot,
    pub osc: Osc,
    pub physics: Physics,
}

impl Task {
    /// Names of the built-in tasks.
    pub fn builtin_names() -> &'static [&'static str] {
        &[
            "cube",
            "cube-real",
            "cube-jp",
            "sugar-box",
            "fish-can",
            "mug",
            "wrench",
            "clamp",
            "banana",
        ]
    }

    /// A built-in task by name.
    pub fn builtin(name: &str) -> Result<Task, TaskError> {
        Task::parse(
            Task::builtin_toml(name)?,
            &format!("built-in task '{name}'"),
        )
    }

    /// The TOML text of a built-in task (to copy and change).
    pub fn builtin_toml(name: &str) -> Result<&'static str, TaskError> {
        BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| TaskError::UnknownTask {
                name: name.to_string(),
                known: Task::builtin_names().join(", "),
            })
    }

    /// A task from a TOML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Task, TaskError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| TaskError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Task::parse(&text, &path.display().to_string())
    }

    /// A task from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Task, TaskError> {
        Task::parse(text, "task TOML")
    }

    /// The task as TOML (round-trips through [`Task::from_toml_str`]).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Task always serialises to TOML")
    }

    fn parse(text: &str, source: &str) -> Result<Task, TaskError> {
        let mut task: Task = toml::from_str(text).map_err(|e| TaskError::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })?;
        task.object.shape.resolve()?;
        task.validate().map_err(|message| TaskError::Invalid {
            source_name: source.to_string(),
            message,
        })?;
        Ok(task)
    }

    /// Checks values that parse but make no sense; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| -> Result<(), String> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be a positive number, got {v}"))
            }
        };
        let nonneg = |name: &str, v: f64| -> Result<(), String> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be a non-negative number, got {v}"))
            }
        };
        // Limits on what the simulation loops over: a value past them is a typo, not a task.
        if !(1..=MAX_EPISODE_LEN).contains(&self.episode_len) {
            return Err(format!(
                "episode_len = {} must be an integer in [1, {MAX_EPISODE_LEN}]",
                self.episode_len
            ));
        }
        if !(1..=MAX_SUBSTEPS).contains(&self.physics.substeps) {
            return Err(format!(
                "physics.substeps = {} must be an integer in [1, {MAX_SUBSTEPS}]",
                self.physics.substeps
            ));
        }
        if self.reset.settle_time > MAX_SETTLE_S {
            return Err(format!(
                "reset.settle_time = {} must be at most {MAX_SETTLE_S} s",
                self.reset.settle_time
            ));
        }
        pos("action_bound", self.action_bound)?;
        nonneg("fail_penalty", self.fail_penalty)?;
        pos("success_pos", self.success_pos)?;
        pos("success_yaw", self.success_yaw)?;
        let c = &self.cost;
        for (n, v) in [
            ("cost.tip_obj", c.tip_obj),
            ("cost.obj_pos", c.obj_pos),
            ("cost.obj_yaw", c.obj_yaw),
            ("cost.u", c.u),
            ("cost.final_tip_obj", c.final_tip_obj),
            ("cost.final_obj_pos", c.final_obj_pos),
            ("cost.final_obj_yaw", c.final_obj_yaw),
        ] {
            nonneg(n, v)?;
        }
        nonneg("goal.pos", self.goal.pos)?;
        nonneg("goal.yaw", self.goal.yaw)?;
        nonneg("reset.obj_pos", self.reset.obj_pos)?;
        nonneg("reset.obj_yaw", self.reset.obj_yaw)?;
        nonneg("reset.joints", self.reset.joints)?;
        nonneg("reset.settle_time", self.reset.settle_time)?;
        pos("object.mass", self.object.mass)?;
        nonneg("object.friction", self.object.friction)?;
        validate_shape(&self.object.shape)?;
        if self.object.mirror_symmetric == Some(true) {
            let a = crate::symmetry::footprint_asymmetry(self);
            if a > crate::symmetry::MAX_DECLARED_ASYMMETRY {
                return Err(format!(
                    "object.mirror_symmetric = true, but {:.1}% of the object's footprint lies \
                     outside its reflection (y → −y; at most {:.0}% for a scan of a symmetric object)",
                    100.0 * a,
                    100.0 * crate::symmetry::MAX_DECLARED_ASYMMETRY
                ));
            }
        }
        let r = &self.robot;
        pos("robot.base_height", r.base_height)?;
        nonneg("robot.base_radius", r.base_radius)?;
        for (i, &l) in r.link_lengths.iter().enumerate() {
            pos(&format!("robot.link_lengths[{i}]"), l)?;
        }
        for (i, &m) in r.link_masses.iter().enumerate() {
            pos(&format!("robot.link_masses[{i}]"), m)?;
        }
        pos("robot.link_radius", r.link_radius)?;
        pos("robot.tip_radius", r.tip_radius)?;
        nonneg("robot.tip_friction", r.tip_friction)?;
        nonneg("robot.table_friction", r.table_friction)?;
        for (i, rg) in r.joint_ranges.iter().enumerate() {
            let ordered = rg[0] < rg[1] && rg[0] <= r.q0[i] && r.q0[i] <= rg[1];
            if !ordered {
                return Err(format!(
                    "robot.joint_ranges[{i}] = {rg:?} must be increasing and contain robot.q0[{i}] = {}",
                    r.q0[i]
                ));
            }
        }
        pos("osc.kp", self.osc.kp)?;
        if let Some(kd) = self.osc.kd {
            nonneg("osc.kd", kd)?;
        }
        pos("osc.tip_height", self.osc.tip_height)?;
        pos("physics.timestep", self.physics.timestep)?;
        if self.physics.timestep > 1.0 {
            return Err(format!(
                "physics.timestep = {} s must be at most 1 s",
                self.physics.timestep
            ));
        }
        Ok(())
    }

    /// Physical sanity of a task that [`Task::validate`] accepts: values that make no sense
    /// for a table-top TriFinger task (see [`SANITY_CHECKS`]). Each problem names the key,
    /// its value and the range expected; empty when the task is plausible.
    pub fn sanity_problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        let mut extra = Vec::new();
        let mut want = |key: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            if !(lo..=hi).contains(&v) {
                out.push(format!(
                    "{key} = {v} {unit}: expected in [{lo}, {hi}] {unit}"
                ));
            }
        };
        let r = &self.robot;
        let reach = r.link_lengths[0] + r.link_lengths[1];
        want("action_bound", self.action_bound, 1e-4, 0.1, "m");
        want("success_pos", self.success_pos, 1e-4, 0.2, "m");
        want(
            "success_yaw",
            self.success_yaw,
            1e-3,
            std::f64::consts::PI,
            "rad",
        );
        want("goal.pos", self.goal.pos, 0.0, 0.3, "m");
        want("goal.yaw", self.goal.yaw, 0.0, std::f64::consts::PI, "rad");
        want("reset.obj_pos", self.reset.obj_pos, 0.0, 0.3, "m");
        want(
            "reset.obj_yaw",
            self.reset.obj_yaw,
            0.0,
            std::f64::consts::PI,
            "rad",
        );
        want("reset.joints", self.reset.joints, 0.0, 0.5, "rad");
        want("object.mass", self.object.mass, 1e-3, 5.0, "kg");
        want("object.friction", self.object.friction, 0.0, 2.0, "");
        want("robot.tip_friction", r.tip_friction, 0.0, 2.0, "");
        want("robot.table_friction", r.table_friction, 0.0, 2.0, "");
        want("robot.base_height", r.base_height, 0.05, 1.0, "m");
        want("robot.base_radius", r.base_radius, 0.0, 0.5, "m");
        for i in 0..2 {
            want(
                &format!("robot.link_lengths[{i}]"),
                r.link_lengths[i],
                0.02,
                0.5,
                "m",
            );
        }
        for i in 0..3 {
            want(
                &format!("robot.link_masses[{i}]"),
                r.link_masses[i],
                1e-3,
                5.0,
                "kg",
            );
        }
        want("robot.link_radius", r.link_radius, 1e-3, 0.05, "m");
        want("robot.tip_radius", r.tip_radius, 1e-3, 0.05, "m");
        want("osc.kp", self.osc.kp, 1.0, 1e5, "1/s²");
        want("osc.kd", self.osc.kd(), 0.0, 1e3, "1/s");
        want("physics.timestep", self.physics.timestep, 1e-5, 0.01, "s");
        want(
            "control step (timestep × substeps)",
            self.control_dt(),
            1e-3,
            1.0,
            "s",
        );
        // The OSC's stiffness resolved by the timestep: √kp·dt well below MuJoCo's
        // stability limit of about 2 for explicit integration.
        let w_dt = self.osc.kp.sqrt() * self.physics.timestep;
        if w_dt > 0.5 {
            extra.push(format!(
                "osc.kp = {} with physics.timestep = {} s: √kp·timestep = {w_dt:.2} > 0.5, the controller would make the simulation unstable",
                self.osc.kp, self.physics.timestep
            ));
        }
        let pts: Vec<[f64; 3]> = self.object.shape.part_points().concat();
        let extent = |k: usize| {
            let lo = pts.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
            let hi = pts.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
            hi - lo
        };
        let size = [extent(0), extent(1), extent(2)];
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            want(
                &format!("object size along {axis}"),
                size[k],
                2e-3,
                0.3,
                "m",
            );
        }
        if size[2] >= r.base_height {
            extra.push(format!(
                "object height {:.3} m reaches robot.base_height = {} m: the fingers' bases are inside it",
                size[2], r.base_height
            ));
        }
        if !(self.osc.tip_height > r.tip_radius && self.osc.tip_height < r.base_height) {
            extra.push(format!(
                "osc.tip_height = {} m: the fingertips (radius {} m) must be held above the table and below the finger bases ({} m)",
                self.osc.tip_height, r.tip_radius, r.base_height
            ));
        } else if r.base_height - self.osc.tip_height > reach {
            extra.push(format!(
                "osc.tip_height = {} m is out of the fingers' reach: the bases are {} m above the table, the links {reach} m long",
                self.osc.tip_height, r.base_height
            ));
        }
        out.extend(extra);
        out
    }

    /// Duration of one control step (s).
    pub fn control_dt(&self) -> f64 {
        self.physics.timestep * self.physics.substeps as f64
    }
}

fn validate_shape(shape: &Shape) -> Result<(), String> {
    if let Shape::Ycb { name, parts } = shape {
        if parts.is_empty() {
            return Err(format!(
                "object.shape: YCB object '{name}' is not loaded (call Shape::resolve)"
            ));
        }
    }
    let parts = shape.parts();
    if parts.is_empty() {
        return Err("object.shape has no parts".into());
    }
    for (i, p) in parts.iter().enumerate() {
        let ok = match p {
            Part::Box {
                half_extents, quat, ..
            } => half_extents.iter().all(|h| h.is_finite() && *h > 0.0) && quat_ok(quat),
            Part::Cylinder {
                radius,
                half_height,
                quat,
                ..
            } => *radius > 0.0 && *half_height > 0.0 && quat_ok(quat),
            Part::Sphere { radius, .. } => *radius > 0.0,
            Part::Mesh { vertices } => {
                vertices.len() >= 4 && vertices.iter().flatten().all(|v| v.is_finite())
            }
        };
        if !ok {
            return Err(format!(
                "object.shape part {i} is invalid (sizes must be positive, quaternions non-zero, meshes at least 4 finite vertices): {p:?}"
            ));
        }
    }
    Ok(())
}

fn quat_ok(q: &[f64; 4]) -> bool {
    q.iter().all(|v| v.is_finite()) && q.iter().map(|v| v * v).sum::<f64>() > 1e-12
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_names_list_every_builtin_file() {
        let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, Task::builtin_names());
        for n in names {
            assert_eq!(Task::builtin(n).unwrap().name, n, "the file's name field");
        }
    }
}
