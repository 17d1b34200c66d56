//! The task interface (Gymnasium-style): reset with a seed or an explicit goal, step with an
//! action, get next state, reward, done and info. One [`Env`] owns one `MjData`; the compiled
//! `MjModel` is shared (an `Arc`) between clones, so clones are cheap and `Send`.

use std::sync::Arc;

use mujoco_rs::mujoco_c::mjtWarning;
use mujoco_rs::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::cost::{goal_errors, stage_cost, Goal};
use crate::model::mjcf;
use crate::task::Task;
use crate::{TaskError, NU, NX};

/// Degrees of freedom of the three fingers (the object's free joint follows).
const NQ_FINGERS: usize = 9;

/// What [`Env::step`] returns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepResult {
    /// x_{t+1}.
    pub state: [f64; NX],
    /// r_t = −C(x_t, u_t), minus `fail_penalty` at the last step if not successful (eq. 14).
    pub reward: f64,
    /// t + 1 == episode_len.
    pub done: bool,
    pub info: StepInfo,
}

/// Diagnostics of one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// The success test of eq. 12 on x_{t+1}; at the last step (done) it is the episode's
    /// success.
    pub success: bool,
    /// ‖p_obj − p_goal‖ at x_{t+1} (m).
    pub pos_err: f64,
    /// |α_obj − α_goal| at x_{t+1} (rad).
    pub yaw_err: f64,
    /// C(x_t, u_t) with the executed (clipped) action (eq. 13).
    pub cost: f64,
    /// The object's tilt at x_{t+1}: the angle of its z axis from the world's (rad; 0 resting
    /// on its resting face, π/2 fallen on its side). Not in the state (eq. 9): a diagnostic.
    pub tilt: f64,
}

/// One TriFinger environment.
#[derive(Clone)]
pub struct Env {
    task: Task,
    data: MjData<Arc<MjModel>>,
    tip_sites: [usize; 3],
    goal: Goal,
    t: usize,
    state: [f64; NX],
    /// Continuous (unwrapped) yaw of the object at the last read.
    yaw: f64,
    /// OSC targets of the fingertips (world xyz).
    targets: [[f64; 3]; 3],
    /// Scratch: dense joint-space inertia M (nv × nv).
    m_dense: Vec<f64>,
    kd: f64,
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env")
            .field("task", &self.task.name)
            .field("t", &self.t)
            .field("goal", &self.goal)
            .field("state", &self.state)
            .finish()
    }
}

/// Compile the task's model with the object's density set so that its mass is `object.mass`.
pub fn compile_model(task: &Task) -> Result<MjModel, TaskError> {
    task.validate().map_err(|message| TaskError::Invalid {
        source_name: task.name.clone(),
        message,
    })?;
    let compile = |density: f64| {
        MjModel::from_xml_string(&mjcf(task, density)).map_err(|e| TaskError::Model(e.to_string()))
    };
    // Uniform density: compile once at 1000 kg/m³ to measure the volume (MuJoCo computes the
    // inertia of primitives and convex meshes alike), then at the density giving the mass.
    let probe = compile(1000.0)?;
    let body = probe
        .name_to_id(MjtObjBase::mjOBJ_BODY, "object")
        .ok_or_else(|| TaskError::Model("no body 'object' in the generated model".into()))?;
    let m1 = probe.body_mass()[body];
    if m1.is_nan() || m1 <= 0.0 {
        return Err(TaskError::Model(format!(
            "object volume is not positive (mass {m1} at 1000 kg/m³)"
        )));
    }
    compile(1000.0 * task.object.mass / m1)
}

/// Continuous yaw: the raw angle moved by a multiple of 2π to be nearest the previous one.
fn unwrap_angle(raw: f64, prev: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    raw + two_pi * ((prev - raw) / two_pi).round()
}

/// Rotation about z of a unit quaternion (w, x, y, z) (the yaw of a z-y-x Euler decomposition).
fn quat_yaw(q: &[f64]) -> f64 {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

fn inv3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c = |r: usize, k: usize| {
        let (r1, r2) = ((r + 1) % 3, (r + 2) % 3);
        let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
        m[r1][k1] * m[r2][k2] - m[r1][k2] * m[r2][k1]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    if !det.is_finite() || det.abs() < 1e-300 {
        return None;
    }
    let mut inv = [[0.0; 3]; 3];
    for r in 0..3 {
        for k in 0..3 {
            inv[r][k] = c(k, r) / det;
        }
    }
    Some(inv)
}

impl Env {
    /// A new environment for `task` (compiles the MuJoCo model). Call [`Env::reset`] before
    /// stepping; until then the state is the nominal start.
    pub fn new(task: &Task) -> Result<Env, TaskError> {
        let model = Arc::new(compile_model(task)?);
        let mut tip_sites = [0; 3];
        for (i, s) in tip_sites.iter_mut().enumerate() {
            *s = model
                .name_to_id(MjtObjBase::mjOBJ_SITE, &format!("tip{i}"))
                .ok_or_else(|| TaskError::Model(format!("no site tip{i}")))?;
        }
        let nv = model.ffi().nv as usize;
        let data = MjData::new(model);
        let mut env = Env {
            task: task.clone(),
            data,
            tip_sites,
            goal: Goal {
                pos: [0.0, 0.0],
                yaw: 0.0,
            },
            t: 0,
            state: [0.0; NX],
            yaw: 0.0,
            targets: [[0.0; 3]; 3],
            m_dense: vec![0.0; nv * nv],
            kd: task.osc.kd(),
        };
        env.reset(0, None);
        Ok(env)
    }

    /// Start an episode. Every random draw comes from `seed`: the object's pose noise and the
    /// joint noise (stream 0) and, when `goal` is `None`, the goal (stream 1, eq. 11), so
    /// the initial state does not depend on whether the goal is given. Then the OSC holds the
    /// fingertips' xy at the task's height for `reset.settle_time`; returns x_0.
    pub fn reset(&mut self, seed: u64, goal: Option<Goal>) -> [f64; NX] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.goal = goal.unwrap_or_else(|| {
            let mut goal_rng = ChaCha8Rng::seed_from_u64(seed);
            goal_rng.set_stream(1);
            Goal::sample_in(&self.task.goal, &mut goal_rng)
        });
        let noise = &self.task.reset;
        let mut u = |h: f64| {
            if h > 0.0 {
                rng.random_range(-h..=h)
            } else {
                0.0
            }
        };
        let obj_x = u(noise.obj_pos);
        let obj_y = u(noise.obj_pos);
        let obj_yaw = u(noise.obj_yaw);
        let mut q = [0.0; NQ_FINGERS];
        for i in 0..3 {
            for j in 0..3 {
                q[3 * i + j] = self.task.robot.q0[j] + u(noise.joints);
            }
        }
        self.data.reset();
        {
            let qpos = self.data.qpos_mut();
            qpos[..NQ_FINGERS].copy_from_slice(&q);
            qpos[NQ_FINGERS] = obj_x;
            qpos[NQ_FINGERS + 1] = obj_y;
            qpos[NQ_FINGERS + 2] = self.task.object.shape.rest_height();
            qpos[NQ_FINGERS + 3..NQ_FINGERS + 7].copy_from_slice(&[
                (obj_yaw / 2.0).cos(),
                0.0,
                0.0,
                (obj_yaw / 2.0).sin(),
            ]);
        }
        self.data.forward();
        let h = self.task.osc.tip_height;
        for i in 0..3 {
            let p = self.data.site_xpos()[self.tip_sites[i]];
            self.targets[i] = [p[0], p[1], h];
        }
        let n_settle = (self.task.reset.settle_time / self.task.physics.timestep).round() as usize;
        for _ in 0..n_settle {
            self.osc_substep();
        }
        self.data.set_time(0.0);
        self.yaw = obj_yaw;
        self.t = 0;
        self.read_state();
        self.state
    }

    /// Apply u_t (6 numbers: Δp of the fingertips in xy, eq. 10), clipped to ±action_bound,
    /// for one control step of `physics.substeps` OSC substeps.
    pub fn step(&mut self, u: &[f64]) -> Result<StepResult, TaskError> {
        if u.len() != NU {
            return Err(TaskError::ActionLength {
                expected: NU,
                got: u.len(),
            });
        }
        if let Some((index, &value)) = u.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(TaskError::NonFiniteAction { index, value });
        }
        if self.t >= self.task.episode_len {
            return Err(TaskError::EpisodeOver { t: self.t });
        }
        let b = self.task.action_bound;
        let mut uc = [0.0; NU];
        for (c, v) in uc.iter_mut().zip(u) {
            *c = v.clamp(-b, b);
        }
        let x = self.state;
        let cost = stage_cost(&self.task.cost, &x, &uc, &self.goal);
        let h = self.task.osc.tip_height;
        for i in 0..3 {
            // eq. 10: u = Δp_tips, the OSC target is the current fingertip plus u.
            self.targets[i] = [x[3 + 2 * i] + uc[2 * i], x[4 + 2 * i] + uc[2 * i + 1], h];
        }
        let bad_before = self.bad_qacc_count();
        for _ in 0..self.task.physics.substeps {
            self.osc_substep();
        }
        if self.bad_qacc_count() != bad_before {
            return Err(TaskError::Simulation(format!(
                "MuJoCo reported a bad acceleration (unstable simulation) at step {} of task '{}'",
                self.t, self.task.name
            )));
        }
        self.read_state();
        self.t += 1;
        let done = self.t == self.task.episode_len;
        let (pos_err, yaw_err) = goal_errors(&self.state, &self.goal);
        let success = pos_err <= self.task.success_pos && yaw_err <= self.task.success_yaw;
        // eq. 14
        let mut reward = -cost;
        if done && !success {
            reward -= self.task.fail_penalty;
        }
        Ok(StepResult {
            state: self.state,
            reward,
            done,
            info: StepInfo {
                success,
                pos_err,
                yaw_err,
                cost,
                tilt: self.object_tilt(),
            },
        })
    }

    pub fn goal(&self) -> Goal {
        self.goal
    }

    pub fn task(&self) -> &Task {
        &self.task
    }

    /// x_t (eq. 9).
    pub fn state(&self) -> [f64; NX] {
        self.state
    }

    /// Control steps taken since the reset.
    pub fn t(&self) -> usize {
        self.t
    }

    /// Fingertip centres (world xyz, m), from the kinematics of the current state.
    pub fn tip_positions(&self) -> [[f64; 3]; 3] {
        let mut p = [[0.0; 3]; 3];
        for (i, pi) in p.iter_mut().enumerate() {
            *pi = self.data.site_xpos()[self.tip_sites[i]];
        }
        p
    }

    /// Object pose: position (world xyz) and orientation quaternion (w, x, y, z).
    pub fn object_pose(&self) -> ([f64; 3], [f64; 4]) {
        let q = &self.data.qpos()[NQ_FINGERS..NQ_FINGERS + 7];
        ([q[0], q[1], q[2]], [q[3], q[4], q[5], q[6]])
    }

    /// The angle of the object's z axis from the world's z (rad).
    pub fn object_tilt(&self) -> f64 {
        let (_, q) = self.object_pose();
        // The world z component of the body z axis: R[2][2] = 1 − 2(x² + y²).
        let zz = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]);
        zz.clamp(-1.0, 1.0).acos()
    }

    /// The MuJoCo data (read-only), for diagnostics and tests.
    pub fn mj_data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// Low-level: hold the fingertips at `targets_xy` (height `osc.tip_height`) for `substeps`
    /// OSC substeps, calling `observe` with the fingertip positions after each one. Does not
    /// advance t or update x (call [`Env::reset`] afterwards to start an episode).
    pub fn run_osc(
        &mut self,
        targets_xy: &[[f64; 2]; 3],
        substeps: usize,
        mut observe: impl FnMut(&[[f64; 3]; 3]),
    ) {
        let h = self.task.osc.tip_height;
        for i in 0..3 {
            self.targets[i] = [targets_xy[i][0], targets_xy[i][1], h];
        }
        for _ in 0..substeps {
            self.osc_substep();
            self.data.kinematics();
            observe(&self.tip_positions());
        }
    }

    fn bad_qacc_count(&self) -> i32 {
        self.data.warning()[mjtWarning::mjWARN_BADQACC as usize].number
    }

    /// Read x from the simulation (after the last substep's integration).
    fn read_state(&mut self) {
        self.data.kinematics();
        let (p, q) = self.object_pose();
        self.yaw = unwrap_angle(quat_yaw(&q), self.yaw);
        let tips = self.tip_positions();
        self.state = [
            p[0], p[1], self.yaw, tips[0][0], tips[0][1], tips[1][0], tips[1][1], tips[2][0],
            tips[2][1],
        ];
    }

    /// One 2 ms substep with operational-space control (docs/reference.md §6): per finger, the desired
    /// fingertip acceleration a = kp (p_target − p) − kd ṗ, Λ = (J M⁻¹ Jᵀ)⁻¹,
    /// τ = Jᵀ Λ a + bias (gravity, Coriolis). Each finger is its own kinematic tree, so J and
    /// M are 3 × 3 blocks.
    fn osc_substep(&mut self) {
        self.data.step1(); // positions, velocities, M and qfrc_bias at the current state
        let nv = self.m_dense.len().isqrt();
        self.data
            .full_m(&mut self.m_dense)
            .expect("M buffer has nv × nv entries");
        let kp = self.task.osc.kp;
        let mut tau = [0.0; NQ_FINGERS];
        for i in 0..3 {
            let (jacp, _) = self.data.jac_site(true, false, self.tip_sites[i]);
            let c0 = 3 * i;
            let mut j = [[0.0; 3]; 3];
            let mut mi = [[0.0; 3]; 3];
            for r in 0..3 {
                for k in 0..3 {
                    j[r][k] = jacp[r * nv + c0 + k];
                    mi[r][k] = self.m_dense[(c0 + r) * nv + c0 + k];
                }
            }
            let qd = &self.data.qvel()[c0..c0 + 3];
            let p = self.data.site_xpos()[self.tip_sites[i]];
            let mut a = [0.0; 3];
            for r in 0..3 {
                let v: f64 = (0..3).map(|k| j[r][k] * qd[k]).sum();
                a[r] = kp * (self.targets[i][r] - p[r]) - self.kd * v;
            }
            let minv = inv3(&mi).expect("the finger inertia matrix is positive definite");
            // X = J M⁻¹ Jᵀ, regularised slightly against singular (stretched) poses.
            let mut x = [[0.0; 3]; 3];
            for r in 0..3 {
                for k in 0..3 {
                    let mut s = 0.0;
                    for a1 in 0..3 {
                        for a2 in 0..3 {
                            s += j[r][a1] * minv[a1][a2] * j[k][a2];
                        }
                    }
                    x[r][k] = s;
                }
            }
            let tr = x[0][0] + x[1][1] + x[2][2];
            for (r, row) in x.iter_mut().enumerate() {
                row[r] += 1e-9 * tr;
            }
            let lambda = inv3(&x).unwrap_or([[0.0; 3]; 3]);
            let f: [f64; 3] = std::array::from_fn(|r| (0..3).map(|k| lambda[r][k] * a[k]).sum());
            let bias = &self.data.qfrc_bias()[c0..c0 + 3];
            for k in 0..3 {
                tau[c0 + k] = (0..3).map(|r| j[r][k] * f[r]).sum::<f64>() + bias[k];
            }
        }
        self.data.qfrc_applied_mut()[..NQ_FINGERS].copy_from_slice(&tau);
        self.data.step2();
    }
}

/// The simulation part of `lcsrl task check`: 3 seeded episodes (up to 50 steps each) of
/// zero actions. Each problem names the seed and step: MuJoCo unstable, a non-finite state,
/// fingertips not held at `osc.tip_height`, or the object leaving its rest (moved more than
/// 5 cm, sunk into or lifted off the table). Empty when the task simulates sanely.
pub fn simulation_problems(task: &Task) -> Result<Vec<String>, TaskError> {
    let mut env = Env::new(task)?;
    let rest = task.object.shape.rest_height();
    let mut out = Vec::new();
    for seed in 0..3 {
        let x0 = env.reset(seed, None);
        let (p0, _) = env.object_pose();
        let check = |env: &Env, x: &[f64; NX]| -> Option<String> {
            let (p, _) = env.object_pose();
            if x.iter().chain(&p).any(|v| !v.is_finite()) {
                Some("the state is not finite".to_string())
            } else if let Some(z) = env
                .tip_positions()
                .iter()
                .map(|t| t[2])
                .find(|z| (z - task.osc.tip_height).abs() > 0.02)
            {
                Some(format!(
                    "a fingertip is at height {z:.3} m, not held at osc.tip_height = {} m",
                    task.osc.tip_height
                ))
            } else if ((p[0] - p0[0]).powi(2) + (p[1] - p0[1]).powi(2)).sqrt() > 0.05 {
                Some("the object moved more than 5 cm under zero actions".to_string())
            } else if p[2] < rest - 0.02 || p[2] > rest + 0.05 {
                Some(format!(
                    "the object's reference point is at height {:.3} m, its rest height is {rest:.3} m",
                    p[2]
                ))
            } else {
                None
            }
        };
        if let Some(p) = check(&env, &x0) {
            out.push(format!("seed {seed}, after the reset: {p}"));
            continue;
        }
        for t in 0..task.episode_len.min(50) {
            match env.step(&[0.0; NU]) {
                Ok(r) => {
                    if let Some(p) = check(&env, &r.state) {
                        out.push(format!("seed {seed}, step {t}: {p}"));
                        break;
                    }
                }
                Err(e) => {
                    out.push(format!("seed {seed}, step {t}: {e}"));
                    break;
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrap_keeps_yaw_continuous_across_pi() {
        let prev = 3.1;
        let raw = -3.1; // just past +π
        let y = unwrap_angle(raw, prev);
        assert!((y - (2.0 * std::f64::consts::PI - 3.1)).abs() < 1e-12);
        assert_eq!(unwrap_angle(0.3, 0.2), 0.3);
    }

    #[test]
    fn quat_yaw_recovers_rotation_about_z() {
        for &a in &[-3.0, -0.7, 0.0, 0.4, 2.9] {
            let q = [(a / 2.0f64).cos(), 0.0, 0.0, (a / 2.0f64).sin()];
            assert!((quat_yaw(&q) - a).abs() < 1e-12);
        }
    }
}
