//! Top-down animation of a rollout (GIF): the object's outline, its path, the fingertips and
//! the goal pose.

use std::path::Path;

use plotters::prelude::*;

use crate::cost::Goal;
use crate::env::Env;
use crate::task::{quat_rotate, Task};

/// What one animation frame shows.
#[derive(Clone, Debug)]
pub struct Frame {
    pub obj_pos: [f64; 3],
    /// (w, x, y, z)
    pub obj_quat: [f64; 4],
    pub tips: [[f64; 3]; 3],
}

impl Frame {
    pub fn from_env(env: &Env) -> Frame {
        let (obj_pos, obj_quat) = env.object_pose();
        Frame {
            obj_pos,
            obj_quat,
            tips: env.tip_positions(),
        }
    }
}

/// Convex hull (counter-clockwise) of 2-D points, Andrew's monotone chain.
fn hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut h: Vec<(f64, f64)> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = h.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], p) <= 0.0 {
                h.pop();
            }
            h.push(p);
        }
        h.pop();
    }
    h
}

/// Outlines (one polygon per convex part) of the object at a pose, in world xy.
pub fn outlines(task: &Task, pos: [f64; 3], quat: [f64; 4]) -> Vec<Vec<(f64, f64)>> {
    task.object
        .shape
        .part_points()
        .iter()
        .map(|pts| {
            hull(
                pts.iter()
                    .map(|p| {
                        let r = quat_rotate(&quat, p);
                        (r[0] + pos[0], r[1] + pos[1])
                    })
                    .collect(),
            )
        })
        .collect()
}

/// Register a TrueType font for captions; `false` when none is installed (frames then have
/// no text).
fn register_caption_font() -> bool {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FONT.get_or_init(|| {
        for path in [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
        ] {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// Write a GIF with one frame per entry of `frames` (`delay_ms` each), viewed from above:
/// the arena [−`half_width`, `half_width`]², object outline (blue) and path, fingertips
/// (red discs), goal pose (green outline).
pub fn write_gif(
    path: &Path,
    task: &Task,
    goal: &Goal,
    frames: &[Frame],
    delay_ms: u32,
) -> Result<(), String> {
    let size = 480u32;
    let half_width = 0.16;
    let px = |x: f64, y: f64| -> (i32, i32) {
        let s = size as f64 / (2.0 * half_width);
        (
            ((x + half_width) * s).round() as i32,
            ((half_width - y) * s).round() as i32,
        )
    };
    let scale = size as f64 / (2.0 * half_width);
    let caption = register_caption_font();
    let root = BitMapBackend::gif(path, (size, size), delay_ms)
        .map_err(|e| format!("cannot create {}: {e}", path.display()))?
        .into_drawing_area();
    let err = |e: DrawingAreaErrorKind<_>| format!("drawing {}: {e}", path.display());
    let goal_pos = [goal.pos[0], goal.pos[1], 0.0];
    let goal_quat = [(goal.yaw / 2.0).cos(), 0.0, 0.0, (goal.yaw / 2.0).sin()];
    let goal_lines = outlines(task, goal_pos, goal_quat);
    let tip_r = ((task.robot.tip_radius * scale).round() as i32).max(2);
    for (k, f) in frames.iter().enumerate() {
        root.fill(&WHITE).map_err(err)?;
        // Grid every 5 cm.
        for g in -3..=3 {
            let v = g as f64 * 0.05;
            let style = RGBColor(225, 225, 225).stroke_width(1);
            root.draw(&PathElement::new(
                vec![px(v, -half_width), px(v, half_width)],
                style,
            ))
            .map_err(err)?;
            root.draw(&PathElement::new(
                vec![px(-half_width, v), px(half_width, v)],
                style,
            ))
            .map_err(err)?;
        }
        for poly in &goal_lines {
            let mut pts: Vec<(i32, i32)> = poly.iter().map(|&(x, y)| px(x, y)).collect();
            pts.push(pts[0]);
            root.draw(&PathElement::new(pts, GREEN.stroke_width(3)))
                .map_err(err)?;
        }
        let (gx, gy) = px(goal.pos[0], goal.pos[1]);
        root.draw(&Cross::new((gx, gy), 6, GREEN.stroke_width(2)))
            .map_err(err)?;
        for poly in outlines(task, f.obj_pos, f.obj_quat) {
            let pts: Vec<(i32, i32)> = poly.iter().map(|&(x, y)| px(x, y)).collect();
            root.draw(&Polygon::new(pts.clone(), RGBColor(120, 150, 230).filled()))
                .map_err(err)?;
            let mut closed = pts;
            closed.push(closed[0]);
            root.draw(&PathElement::new(closed, BLUE.stroke_width(2)))
                .map_err(err)?;
        }
        let path_px: Vec<(i32, i32)> = frames[..=k]
            .iter()
            .map(|g| px(g.obj_pos[0], g.obj_pos[1]))
            .collect();
        root.draw(&PathElement::new(path_px, BLUE.stroke_width(1)))
            .map_err(err)?;
        for (i, t) in f.tips.iter().enumerate() {
            let c = px(t[0], t[1]);
            root.draw(&Circle::new(c, tip_r, RED.filled()))
                .map_err(err)?;
            if caption {
                root.draw(&Text::new(
                    format!("{i}"),
                    (c.0 + tip_r + 2, c.1 - tip_r - 2),
                    ("sans-serif", 14).into_font().color(&BLACK),
                ))
                .map_err(err)?;
            }
        }
        if caption {
            root.draw(&Text::new(
                format!(
                    "{}  t = {:.1} s  (step {k}/{})",
                    task.name,
                    k as f64 * task.control_dt(),
                    frames.len().saturating_sub(1)
                ),
                (8, 8),
                ("sans-serif", 16).into_font().color(&BLACK),
            ))
            .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_square_with_interior_point() {
        let h = hull(vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
        ]);
        assert_eq!(h.len(), 4);
        assert!(!h.contains(&(0.5, 0.5)));
    }
}
