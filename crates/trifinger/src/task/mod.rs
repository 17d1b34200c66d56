//! Task description: a TOML file (built-in ones in `tasks/`), everything that defines one
//! TriFinger task — cost weights, reset and goal distributions, robot, object, controller.
//!
//! The [`Task`] type and its sections here; the object's shape in `shape`, loading (built-in
//! tasks, TOML) in `load`, the checks in `validate` and `sanity`.

use serde::{Deserialize, Serialize};

mod load;
mod sanity;
mod shape;
mod validate;

pub use sanity::SANITY_CHECKS;
pub(crate) use shape::quat_rotate;
pub use shape::{Part, Shape};
pub use validate::{MAX_EPISODE_LEN, MAX_SETTLE_S, MAX_SUBSTEPS};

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
    /// Duration of one control step (s).
    pub fn control_dt(&self) -> f64 {
        self.physics.timestep * self.physics.substeps as f64
    }
}
