//! [`Task::validate`]: values that parse but make no sense.

use super::{Part, Shape, Task};

/// The most control steps of an episode.
pub const MAX_EPISODE_LEN: usize = 100_000;
/// The most MuJoCo substeps per control step.
pub const MAX_SUBSTEPS: usize = 100_000;
/// The longest settling at reset (s).
pub const MAX_SETTLE_S: f64 = 60.0;

impl Task {
    /// Checks values that parse but make no sense; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        self.validate_loop_limits()?;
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
        self.validate_object()?;
        self.validate_robot()?;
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

    /// Limits on what the simulation loops over: a value past them is a typo, not a task.
    fn validate_loop_limits(&self) -> Result<(), String> {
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
        Ok(())
    }

    /// The `object` section: mass, friction, shape, declared mirror symmetry.
    fn validate_object(&self) -> Result<(), String> {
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
        Ok(())
    }

    /// The `robot` section: sizes, masses, frictions, joint ranges containing q0.
    fn validate_robot(&self) -> Result<(), String> {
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
        Ok(())
    }
}

fn pos(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} must be a positive number, got {v}"))
    }
}

fn nonneg(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(format!("{name} must be a non-negative number, got {v}"))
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
