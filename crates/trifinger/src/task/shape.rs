//! The object's shape: convex parts, their surface points and the resting height.

use serde::{Deserialize, Serialize};

use crate::TaskError;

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
