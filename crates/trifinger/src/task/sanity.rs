//! [`Task::sanity_problems`]: physical sanity beyond [`Task::validate`].

use super::Task;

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

impl Task {
    /// Physical sanity of a task that [`Task::validate`] accepts: values that make no sense
    /// for a table-top TriFinger task (see [`SANITY_CHECKS`]). Each problem names the key,
    /// its value and the range expected; empty when the task is plausible.
    pub fn sanity_problems(&self) -> Vec<String> {
        let size = object_size(&self.object.shape);
        let mut out = self.range_problems(size);
        out.extend(self.coupling_problems(size));
        out
    }

    /// Single values out of their expected range.
    fn range_problems(&self, size: [f64; 3]) -> Vec<String> {
        let mut out = Vec::new();
        let mut want = |key: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            if !(lo..=hi).contains(&v) {
                out.push(format!(
                    "{key} = {v} {unit}: expected in [{lo}, {hi}] {unit}"
                ));
            }
        };
        let r = &self.robot;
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
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            want(
                &format!("object size along {axis}"),
                size[k],
                2e-3,
                0.3,
                "m",
            );
        }
        out
    }

    /// Values that do not fit together: the controller with the timestep, the object with
    /// the robot, the held tip height with the fingers.
    fn coupling_problems(&self, size: [f64; 3]) -> Vec<String> {
        let mut extra = Vec::new();
        let r = &self.robot;
        let reach = r.link_lengths[0] + r.link_lengths[1];
        // The OSC's stiffness resolved by the timestep: √kp·dt well below MuJoCo's
        // stability limit of about 2 for explicit integration.
        let w_dt = self.osc.kp.sqrt() * self.physics.timestep;
        if w_dt > 0.5 {
            extra.push(format!(
                "osc.kp = {} with physics.timestep = {} s: √kp·timestep = {w_dt:.2} > 0.5, the controller would make the simulation unstable",
                self.osc.kp, self.physics.timestep
            ));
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
        extra
    }
}

/// The extent of the object along x, y and z (m).
fn object_size(shape: &super::Shape) -> [f64; 3] {
    let pts: Vec<[f64; 3]> = shape.part_points().concat();
    let extent = |k: usize| {
        let lo = pts.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
        let hi = pts.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
        hi - lo
    };
    [extent(0), extent(1), extent(2)]
}
