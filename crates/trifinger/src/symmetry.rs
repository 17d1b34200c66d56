//! The task's mirror symmetry (docs/reference.md §3): reflecting the world in its x–z plane
//! (y → −y) maps the robot to itself — finger 0 sits at azimuth 0 and stays, fingers 1 and 2
//! (azimuths ±120°) swap — and maps the reset and goal distributions (symmetric intervals) to
//! themselves. When the object is mirror-symmetric in its own x–z plane (the cube, boxes and
//! upright cylinders; [`mirror_asymmetry`] says), the reflection of a transition
//! (x_t, u_t, x_{t+1}) is a transition of the same system, up to MuJoCo's floating point
//! (`tests/env.rs` checks a reflected episode against the simulation).
//!
//! On x = [p_obj (2), α_obj, p_tip0 (2), p_tip1 (2), p_tip2 (2)] (eq. 9) the reflection is
//! (p_x, p_y, α) → (p_x, −p_y, −α), tip0's (x, y) → (x, −y), tips 1 and 2 swapped and
//! reflected; on u = Δp_tips (eq. 10) the same as on the tips.

use crate::cost::Goal;
use crate::task::{Part, Shape, Task};
use crate::{NU, NX};

/// The reflection of one fingertip block (x, y) → (x, −y), tips 1 and 2 swapped, on a vector
/// whose fingertip blocks start at `off`.
fn mirror_tips(v: &[f64], off: usize, out: &mut [f64]) {
    for (tip, src) in [(0, 0), (1, 2), (2, 1)] {
        out[off + 2 * tip] = v[off + 2 * src];
        out[off + 2 * tip + 1] = -v[off + 2 * src + 1];
    }
}

/// The reflected state.
pub fn mirror_state(x: &[f64]) -> [f64; NX] {
    assert_eq!(
        x.len(),
        NX,
        "mirror_state: x has {} entries, not {NX}",
        x.len()
    );
    let mut out = [0.0; NX];
    out[0] = x[0];
    out[1] = -x[1];
    out[2] = -x[2];
    mirror_tips(x, 3, &mut out);
    out
}

/// The reflected action.
pub fn mirror_action(u: &[f64]) -> [f64; NU] {
    assert_eq!(
        u.len(),
        NU,
        "mirror_action: u has {} entries, not {NU}",
        u.len()
    );
    let mut out = [0.0; NU];
    mirror_tips(u, 0, &mut out);
    out
}

/// The reflected goal.
pub fn mirror_goal(g: &Goal) -> Goal {
    Goal {
        pos: [g.pos[0], -g.pos[1]],
        yaw: -g.yaw,
    }
}

const TOL: f64 = 1e-9;

fn mirror_point(p: &[f64; 3]) -> [f64; 3] {
    [p[0], -p[1], p[2]]
}

/// A rotation R reflected (M R M with M = diag(1, −1, 1)), as a quaternion (w, x, y, z).
fn mirror_quat(q: &[f64; 4]) -> [f64; 4] {
    [q[0], -q[1], q[2], -q[3]]
}

fn close(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= TOL)
}

/// Same rotation: q or −q.
fn same_rotation(a: &[f64; 4], b: &[f64; 4]) -> bool {
    close(a, b) || close(a, &b.map(|v| -v))
}

fn sorted(mut v: Vec<[f64; 3]>) -> Vec<[f64; 3]> {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    v
}

/// The part's reflection, when it is a part of the same kind that can be compared exactly.
fn mirrored_equals(p: &Part, q: &Part) -> bool {
    match (p, q) {
        (
            Part::Box {
                half_extents: h1,
                pos: p1,
                quat: q1,
            },
            Part::Box {
                half_extents: h2,
                pos: p2,
                quat: q2,
            },
        ) => close(h1, h2) && close(&mirror_point(p1), p2) && same_rotation(&mirror_quat(q1), q2),
        (
            Part::Cylinder {
                radius: r1,
                half_height: hh1,
                pos: p1,
                quat: q1,
            },
            Part::Cylinder {
                radius: r2,
                half_height: hh2,
                pos: p2,
                quat: q2,
            },
        ) => {
            close(&[*r1, *hh1], &[*r2, *hh2])
                && close(&mirror_point(p1), p2)
                && same_rotation(&mirror_quat(q1), q2)
        }
        (
            Part::Sphere {
                radius: r1,
                pos: p1,
            },
            Part::Sphere {
                radius: r2,
                pos: p2,
            },
        ) => (r1 - r2).abs() <= TOL && close(&mirror_point(p1), p2),
        (Part::Mesh { vertices: v1 }, Part::Mesh { vertices: v2 }) => {
            v1.len() == v2.len()
                && sorted(v1.iter().map(mirror_point).collect())
                    .iter()
                    .zip(sorted(v2.clone()).iter())
                    .all(|(a, b)| close(a, b))
        }
        _ => false,
    }
}

/// Why the task is not mirror-symmetric (its object's shape, part by part), or `None` when
/// it is. Boxes and cylinders centred on the object frame are; a set of parts is when every
/// part's reflection is one of the parts (same kind, size, position and rotation); so is an
/// object declared symmetric (`object.mirror_symmetric`, a scan of a symmetric object).
pub fn mirror_asymmetry(task: &Task) -> Option<String> {
    if task.object.mirror_symmetric == Some(true) {
        return None;
    }
    let parts = match &task.object.shape {
        Shape::Box { .. } | Shape::Cylinder { .. } => return None,
        s => s.parts(),
    };
    for (k, p) in parts.iter().enumerate() {
        if !parts.iter().any(|q| mirrored_equals(p, q)) {
            return Some(format!(
                "task '{}': the reflection (y → −y) of its object's part {k} is not one of its \
                 {} parts, so the object is not mirror-symmetric",
                task.name,
                parts.len()
            ));
        }
    }
    None
}

/// The 2-D convex hull (counter-clockwise, Andrew's monotone chain) of points seen from above.
fn hull_2d(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let seq: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in seq {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Whether `p` is inside the counter-clockwise convex polygon `poly` (edges included).
fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    poly.len() >= 3
        && (0..poly.len()).all(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0
        })
}

/// How far the object's footprint (its outline seen from above, the union of its convex parts'
/// shadows) is from mirror-symmetric: the fraction of its area that its reflection (y → −y)
/// does not cover, on a 200 × 200 grid over its bounding box. 0 for boxes and cylinders; a
/// few per cent for the scans of symmetric objects (noise of the scan and of the convex
/// decomposition); more for objects whose reflection is another object.
pub fn footprint_asymmetry(task: &Task) -> f64 {
    footprint_asymmetry_of(&task.object.shape)
}

/// The most footprint asymmetry ([`footprint_asymmetry`]) an object declared mirror-symmetric
/// may have, a fifth: the scans of the symmetric YCB objects measure 4–13% (the fish can
/// 4.1%, the mug 12.2%, the sugar box 2.2% on its side (12.9% upright); `tests/ycb.rs`), the wrench, whose jaw is on one
/// side, 14.6% (declared all the same, as an approximation that measured better), the clamp 33%
/// and the banana 53%. A plausibility check on the declaration, not
/// a proof of symmetry: what a declared object's reflection really does is measured, not
/// assumed (docs/results.md, issue 14's eighth round).
pub const MAX_DECLARED_ASYMMETRY: f64 = 0.2;

fn footprint_asymmetry_of(shape: &Shape) -> f64 {
    let shadows: Vec<Vec<[f64; 2]>> = shape
        .part_points()
        .into_iter()
        .map(|pts| hull_2d(pts.iter().map(|p| [p[0], p[1]]).collect()))
        .collect();
    let all = shadows.iter().flatten();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in all {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    // The grid is symmetric in y so that a cell's reflection is a cell.
    let ymax = lo[1].abs().max(hi[1].abs());
    const N: usize = 200;
    let cell = |i: usize, lo: f64, hi: f64| lo + (i as f64 + 0.5) * (hi - lo) / N as f64;
    let covered = |p: [f64; 2]| shadows.iter().any(|s| inside(s, p));
    let (mut area, mut outside) = (0usize, 0usize);
    for i in 0..N {
        for j in 0..N {
            let p = [cell(i, lo[0], hi[0]), cell(j, -ymax, ymax)];
            if covered(p) {
                area += 1;
                if !covered([p[0], -p[1]]) {
                    outside += 1;
                }
            }
        }
    }
    if area == 0 {
        return 0.0;
    }
    outside as f64 / area as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reflection_is_an_involution_that_swaps_tips_1_and_2() {
        let x: Vec<f64> = (0..NX).map(|i| i as f64 + 1.0).collect();
        let m = mirror_state(&x);
        assert_eq!(m, [1.0, -2.0, -3.0, 4.0, -5.0, 8.0, -9.0, 6.0, -7.0]);
        assert_eq!(mirror_state(&m).to_vec(), x);
        let u: Vec<f64> = (0..NU).map(|i| i as f64 + 1.0).collect();
        assert_eq!(mirror_action(&u), [1.0, -2.0, 5.0, -6.0, 3.0, -4.0]);
        assert_eq!(mirror_action(&mirror_action(&u)).to_vec(), u);
    }

    #[test]
    fn the_cube_is_symmetric_and_an_off_axis_part_is_not() {
        assert!(mirror_asymmetry(&Task::builtin("cube").unwrap()).is_none());
        let mut t = Task::builtin("cube").unwrap();
        let part = |y: f64| Part::Sphere {
            radius: 0.01,
            pos: [0.0, y, 0.0],
        };
        t.object.shape = Shape::ConvexParts {
            parts: vec![part(0.02), part(-0.02)],
        };
        assert!(mirror_asymmetry(&t).is_none());
        t.object.shape = Shape::ConvexParts {
            parts: vec![part(0.02)],
        };
        let why = mirror_asymmetry(&t).expect("one off-axis sphere is not symmetric");
        assert!(why.contains("part 0"), "{why}");
    }

    #[test]
    fn the_footprint_asymmetry_is_zero_for_a_box_and_the_uncovered_share_otherwise() {
        let mut t = Task::builtin("cube").unwrap();
        assert!(footprint_asymmetry(&t) < 1e-12);
        // A 4 × 2 cm box 5 mm off the axis (y in [−5, 15] mm): its reflection covers y in
        // [−15, 5] mm, so half its area.
        t.object.shape = Shape::ConvexParts {
            parts: vec![Part::Box {
                half_extents: [0.02, 0.01, 0.01],
                pos: [0.0, 0.005, 0.0],
                quat: identity(),
            }],
        };
        let a = footprint_asymmetry(&t);
        assert!((a - 0.5).abs() < 0.02, "{a}");
        // Two boxes placed symmetrically: symmetric again.
        t.object.shape = Shape::ConvexParts {
            parts: [0.005, -0.005]
                .map(|y| Part::Box {
                    half_extents: [0.02, 0.01, 0.01],
                    pos: [0.0, y, 0.0],
                    quat: identity(),
                })
                .to_vec(),
        };
        assert!(footprint_asymmetry(&t) < 1e-12);
    }

    fn identity() -> [f64; 4] {
        [1.0, 0.0, 0.0, 0.0]
    }
}
