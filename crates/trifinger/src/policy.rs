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
        random_action(self.bound, &mut self.rng)
    }
}

/// One uniform random action in [−bound, bound]^6 (the components drawn in order).
pub fn random_action(bound: f64, rng: &mut impl Rng) -> [f64; NU] {
    std::array::from_fn(|_| rng.random_range(-bound..=bound))
}

/// Push the object toward the goal position with one fingertip: the fingertip nearest the
/// point behind the object (opposite the goal) goes there — around the object if the straight
/// path would cross it — and then pushes through the object's centre toward the goal; the
/// other fingertips step away from the object and the goal when they are in the way. Ignores
/// the yaw. Distances from the object are taken along each direction from its footprint at its
/// current yaw (its support function), so a long object (the wrench, the clamp, the banana) is
/// approached as closely from its narrow side as a compact one.
pub struct PushPolicy {
    bound: f64,
    /// The footprint's points in the object frame (x, y), from its parts.
    footprint: Vec<[f64; 2]>,
    /// Fingertip radius (m).
    tip_radius: f64,
    pusher: Option<usize>,
}

/// Gap (m) between the fingertip and the object's footprint at the point behind it.
const STANDOFF_GAP: f64 = 0.005;
/// Gap (m) kept between a fingertip going around the object and its footprint.
const CLEAR_GAP: f64 = 0.015;

impl PushPolicy {
    pub fn new(task: &Task) -> PushPolicy {
        let footprint = task
            .object
            .shape
            .part_points()
            .iter()
            .flatten()
            .map(|p| [p[0], p[1]])
            .collect();
        PushPolicy {
            bound: task.action_bound,
            footprint,
            tip_radius: task.robot.tip_radius,
            pusher: None,
        }
    }

    /// Forget the chosen pusher (call at each reset).
    pub fn reset(&mut self) {
        self.pusher = None;
    }

    /// The footprint's extent from its centre along the unit direction `v` (world frame) at
    /// yaw α: max over its points p of (R(α) p)·v.
    fn support(&self, yaw: f64, v: [f64; 2]) -> f64 {
        let (s, c) = yaw.sin_cos();
        // (R p)·v = pᵀ (Rᵀ v)
        let w = [c * v[0] + s * v[1], -s * v[0] + c * v[1]];
        self.footprint
            .iter()
            .map(|p| p[0] * w[0] + p[1] * w[1])
            .fold(0.0, f64::max)
    }

    /// Distance from the object's centre at which a fingertip in direction `v` clears the
    /// footprint by `gap`.
    fn reach(&self, yaw: f64, v: [f64; 2], gap: f64) -> f64 {
        self.support(yaw, v) + self.tip_radius + gap
    }

    pub fn act(&mut self, x: &[f64; NX], goal: &Goal) -> [f64; NU] {
        let obj = [x[0], x[1]];
        let yaw = x[2];
        let tip = |i: usize| [x[3 + 2 * i], x[4 + 2 * i]];
        let to_goal = [goal.pos[0] - obj[0], goal.pos[1] - obj[1]];
        let dist = to_goal[0].hypot(to_goal[1]);
        let d = if dist > 1e-9 {
            [to_goal[0] / dist, to_goal[1] / dist]
        } else {
            [0.0, 0.0]
        };
        let standoff = self.reach(yaw, [-d[0], -d[1]], STANDOFF_GAP);
        let behind = [obj[0] - d[0] * standoff, obj[1] - d[1] * standoff];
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
                    if along < -0.5 * standoff && across.abs() < 0.01 {
                        // Behind the object and on its line: push through the centre, as far as
                        // the goal plus a little (the tip stops short of the centre in contact).
                        let reach = dist.min(self.bound) + 0.5 * standoff;
                        [
                            p[0] + d[0] * reach - across * -d[1],
                            p[1] + d[1] * reach - across * d[0],
                        ]
                    } else {
                        self.approach(p, behind, obj, yaw)
                    }
                }
            } else {
                // Keep clear of the object and of the goal.
                let mut t = p;
                for (c, clear) in [(obj, true), (goal.pos, false)] {
                    let rel = sub(t, c);
                    let r = norm(rel);
                    if r <= 1e-9 {
                        continue;
                    }
                    let dir = [rel[0] / r, rel[1] / r];
                    // Around the object its footprint in that direction; around the goal the
                    // object's largest extent (it will arrive there).
                    let keep = if clear {
                        self.reach(yaw, dir, CLEAR_GAP)
                    } else {
                        self.footprint.iter().map(|q| norm(*q)).fold(0.0, f64::max)
                            + self.tip_radius
                            + CLEAR_GAP
                    };
                    if r < keep + 0.01 {
                        let s = (keep + 0.015) / r;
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
    /// bearing from the object is within 0.6 rad of it, else 0.6 rad further around the
    /// object, at the distance that clears its footprint in that direction (so the fingertip
    /// does not cross the object).
    fn approach(&self, p: [f64; 2], behind: [f64; 2], obj: [f64; 2], yaw: f64) -> [f64; 2] {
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
        let v = [a.cos(), a.sin()];
        let r = self.reach(yaw, v, CLEAR_GAP);
        [obj[0] + r * v[0], obj[1] + r * v[1]]
    }
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}
