//! Scripted policies: uniform random actions, and a pushing policy that drives one fingertip
//! around and into the object toward the goal while the other two keep clear.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::cost::Goal;
use crate::task::Task;
use crate::{NU, NX};

/// Uniform random actions in [−action_bound, action_bound]^6 from a seeded generator.
pub struct RandomPolicy {
    rng: ChaCha8Rng,
    bound: f64,
}

impl RandomPolicy {
    pub fn new(task: &Task, seed: u64) -> RandomPolicy {
        RandomPolicy {
            rng: ChaCha8Rng::seed_from_u64(seed),
            bound: task.action_bound,
        }
    }

    pub fn act(&mut self, _x: &[f64; NX]) -> [f64; NU] {
        let b = self.bound;
        std::array::from_fn(|_| self.rng.random_range(-b..=b))
    }
}

/// Push the object toward the goal position with one fingertip: the fingertip nearest the
/// point behind the object (opposite the goal) goes there — around the object if the straight
/// path would cross it — and then pushes through the object's centre toward the goal; the
/// other fingertips step away from the object and the goal when they are in the way. Ignores
/// the yaw.
pub struct PushPolicy {
    bound: f64,
    /// Distance from the object centre at which the pusher is "behind" it (m).
    standoff: f64,
    /// Radius kept clear around the object by fingertips that go around it (m).
    clear: f64,
    pusher: Option<usize>,
}

impl PushPolicy {
    pub fn new(task: &Task) -> PushPolicy {
        // Radius of the object's footprint: the farthest point of its parts from the z axis.
        let footprint = task
            .object
            .shape
            .part_points()
            .iter()
            .flatten()
            .map(|p| p[0].hypot(p[1]))
            .fold(0.0, f64::max);
        let r = task.robot.tip_radius;
        PushPolicy {
            bound: task.action_bound,
            standoff: footprint + r + 0.005,
            clear: footprint + r + 0.015,
            pusher: None,
        }
    }

    /// Forget the chosen pusher (call at each reset).
    pub fn reset(&mut self) {
        self.pusher = None;
    }

    pub fn act(&mut self, x: &[f64; NX], goal: &Goal) -> [f64; NU] {
        let obj = [x[0], x[1]];
        let tip = |i: usize| [x[3 + 2 * i], x[4 + 2 * i]];
        let to_goal = [goal.pos[0] - obj[0], goal.pos[1] - obj[1]];
        let dist = to_goal[0].hypot(to_goal[1]);
        let d = if dist > 1e-9 {
            [to_goal[0] / dist, to_goal[1] / dist]
        } else {
            [0.0, 0.0]
        };
        let behind = [obj[0] - d[0] * self.standoff, obj[1] - d[1] * self.standoff];
        let pusher = *self.pusher.get_or_insert_with(|| {
            (0..3)
                .min_by(|&a, &b| {
                    let da = sub(tip(a), behind);
                    let db = sub(tip(b), behind);
                    norm(da).total_cmp(&norm(db))
                })
                .unwrap()
        });
        let mut u = [0.0; NU];
        for i in 0..3 {
            let p = tip(i);
            let target = if i == pusher {
                if dist < 0.003 {
                    p // close enough: hold
                } else {
                    let rel = sub(p, obj);
                    let along = rel[0] * d[0] + rel[1] * d[1];
                    let across = rel[0] * -d[1] + rel[1] * d[0];
                    if along < -0.5 * self.standoff && across.abs() < 0.01 {
                        // Behind the object and on its line: push through the centre, as far as
                        // the goal plus a little (the tip stops short of the centre in contact).
                        let reach = dist.min(self.bound) + 0.5 * self.standoff;
                        [
                            p[0] + d[0] * reach - across * -d[1],
                            p[1] + d[1] * reach - across * d[0],
                        ]
                    } else {
                        self.approach(p, behind, obj)
                    }
                }
            } else {
                // Keep clear of the object and of the goal.
                let mut t = p;
                for c in [obj, goal.pos] {
                    let rel = sub(t, c);
                    let r = norm(rel);
                    if r < self.clear + 0.01 && r > 1e-9 {
                        let s = (self.clear + 0.015) / r;
                        t = [c[0] + rel[0] * s, c[1] + rel[1] * s];
                    }
                }
                t
            };
            let b = self.bound;
            u[2 * i] = (target[0] - p[0]).clamp(-b, b);
            u[2 * i + 1] = (target[1] - p[1]).clamp(-b, b);
        }
        u
    }

    /// Next waypoint from p to `behind` (a point near the object): straight there when p's
    /// bearing from the object is within 0.6 rad of it, else 0.6 rad further around a circle
    /// of radius `clear` about the object (so the fingertip does not cross the object).
    fn approach(&self, p: [f64; 2], behind: [f64; 2], obj: [f64; 2]) -> [f64; 2] {
        let rel = sub(p, obj);
        let a_p = rel[1].atan2(rel[0]);
        let g = sub(behind, obj);
        let a_g = g[1].atan2(g[0]);
        let mut da = a_g - a_p;
        while da > std::f64::consts::PI {
            da -= 2.0 * std::f64::consts::PI;
        }
        while da < -std::f64::consts::PI {
            da += 2.0 * std::f64::consts::PI;
        }
        if da.abs() <= 0.6 {
            return behind;
        }
        let a = a_p + da.clamp(-0.6, 0.6);
        let r = norm(rel).max(self.clear);
        [obj[0] + r * a.cos(), obj[1] + r * a.sin()]
    }
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}
