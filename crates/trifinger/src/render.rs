//! Top-down animation of a rollout (GIF) or one frame (PNG): the object's true outline (the
//! boundary of the union of its convex parts' projections, so a YCB object's decomposition
//! shows as one silhouette), its path, the fingertips and the goal pose.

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

/// Is p strictly inside the convex counter-clockwise polygon `poly`?
fn inside_convex(p: (f64, f64), poly: &[(f64, f64)]) -> bool {
    poly.len() >= 3
        && (0..poly.len()).all(|k| {
            let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
            (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0) > 1e-12
        })
}

/// The boundary of the union of convex polygons, as segments: each polygon's edges cut into
/// pieces of at most `step`, keeping the pieces whose midpoint is inside no other polygon.
pub fn union_boundary(polys: &[Vec<(f64, f64)>], step: f64) -> Vec<[(f64, f64); 2]> {
    let mut out = Vec::new();
    for (i, poly) in polys.iter().enumerate() {
        for k in 0..poly.len() {
            let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
            let n = (((b.0 - a.0).hypot(b.1 - a.1) / step).ceil() as usize).max(1);
            for j in 0..n {
                let at = |t: f64| (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                let (p, q) = (at(j as f64 / n as f64), at((j + 1) as f64 / n as f64));
                let mid = ((p.0 + q.0) / 2.0, (p.1 + q.1) / 2.0);
                let covered = polys
                    .iter()
                    .enumerate()
                    .any(|(m, other)| m != i && inside_convex(mid, other));
                if !covered {
                    out.push([p, q]);
                }
            }
        }
    }
    out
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

/// Size of a frame (pixels) and half-width of the arena it shows (m).
const SIZE: u32 = 480;
const HALF_WIDTH: f64 = 0.16;

/// Draw frame `k` of `frames` on `root`: the arena [−HALF_WIDTH, HALF_WIDTH]², the goal pose
/// (green outline), the object (blue silhouette) and its path so far, the fingertips (red).
fn draw_frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    task: &Task,
    goal: &Goal,
    frames: &[Frame],
    k: usize,
) -> Result<(), String> {
    let px = |x: f64, y: f64| -> (i32, i32) {
        let s = SIZE as f64 / (2.0 * HALF_WIDTH);
        (
            ((x + HALF_WIDTH) * s).round() as i32,
            ((HALF_WIDTH - y) * s).round() as i32,
        )
    };
    let scale = SIZE as f64 / (2.0 * HALF_WIDTH);
    let caption = register_caption_font();
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("drawing: {e}");
    let goal_pos = [goal.pos[0], goal.pos[1], 0.0];
    let goal_quat = [(goal.yaw / 2.0).cos(), 0.0, 0.0, (goal.yaw / 2.0).sin()];
    let tip_r = ((task.robot.tip_radius * scale).round() as i32).max(2);
    let f = &frames[k];
    root.fill(&WHITE).map_err(err)?;
    // Grid every 5 cm.
    for g in -3..=3 {
        let v = g as f64 * 0.05;
        let style = RGBColor(225, 225, 225).stroke_width(1);
        root.draw(&PathElement::new(
            vec![px(v, -HALF_WIDTH), px(v, HALF_WIDTH)],
            style,
        ))
        .map_err(err)?;
        root.draw(&PathElement::new(
            vec![px(-HALF_WIDTH, v), px(HALF_WIDTH, v)],
            style,
        ))
        .map_err(err)?;
    }
    for [a, b] in union_boundary(&outlines(task, goal_pos, goal_quat), 0.002) {
        root.draw(&PathElement::new(
            vec![px(a.0, a.1), px(b.0, b.1)],
            GREEN.stroke_width(3),
        ))
        .map_err(err)?;
    }
    let (gx, gy) = px(goal.pos[0], goal.pos[1]);
    root.draw(&Cross::new((gx, gy), 6, GREEN.stroke_width(2)))
        .map_err(err)?;
    let polys = outlines(task, f.obj_pos, f.obj_quat);
    for poly in &polys {
        let pts: Vec<(i32, i32)> = poly.iter().map(|&(x, y)| px(x, y)).collect();
        root.draw(&Polygon::new(pts, RGBColor(120, 150, 230).filled()))
            .map_err(err)?;
    }
    for [a, b] in union_boundary(&polys, 0.002) {
        root.draw(&PathElement::new(
            vec![px(a.0, a.1), px(b.0, b.1)],
            BLUE.stroke_width(2),
        ))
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
    Ok(())
}

/// Write a GIF with one frame per entry of `frames` (`delay_ms` each), viewed from above:
/// the arena [−0.16, 0.16]² m, object outline (blue) and path, fingertips (red discs), goal
/// pose (green outline).
pub fn write_gif(
    path: &Path,
    task: &Task,
    goal: &Goal,
    frames: &[Frame],
    delay_ms: u32,
) -> Result<(), String> {
    let root = BitMapBackend::gif(path, (SIZE, SIZE), delay_ms)
        .map_err(|e| format!("cannot create {}: {e}", path.display()))?
        .into_drawing_area();
    for k in 0..frames.len() {
        draw_frame(&root, task, goal, frames, k).map_err(|e| format!("{}: {e}", path.display()))?;
        root.present()
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

/// Write frame `k` of `frames` (drawn as in [`write_gif`], with the path up to it) as a PNG.
pub fn write_png(
    path: &Path,
    task: &Task,
    goal: &Goal,
    frames: &[Frame],
    k: usize,
) -> Result<(), String> {
    if k >= frames.len() {
        return Err(format!("frame {k} of {} frames", frames.len()));
    }
    let root = BitMapBackend::new(path, (SIZE, SIZE)).into_drawing_area();
    draw_frame(&root, task, goal, frames, k).map_err(|e| format!("{}: {e}", path.display()))?;
    root.present()
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Frame `k` of `frames` (drawn as in [`write_gif`], with the path up to it) as RGB pixels:
/// `FRAME_SIZE` rows of `FRAME_SIZE` pixels, 3 bytes each, row-major from the top left.
pub fn frame_rgb(task: &Task, goal: &Goal, frames: &[Frame], k: usize) -> Result<Vec<u8>, String> {
    if k >= frames.len() {
        return Err(format!("frame {k} of {} frames", frames.len()));
    }
    let mut buf = vec![0u8; (SIZE * SIZE * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (SIZE, SIZE)).into_drawing_area();
        draw_frame(&root, task, goal, frames, k)?;
        root.present().map_err(|e| format!("drawing: {e}"))?;
    }
    Ok(buf)
}

/// Width and height of a frame in pixels.
pub const FRAME_SIZE: u32 = SIZE;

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

    #[test]
    fn union_boundary_drops_edges_inside_other_parts() {
        // Two unit squares overlapping in a 0.5 × 0.5 square, [0, 1]² and [0.5, 1.5]²: the
        // union's perimeter is 4 + 4 − 2 (each loses two half edges inside the other).
        let sq = |o: f64| hull(vec![(o, o), (o + 1.0, o), (o + 1.0, o + 1.0), (o, o + 1.0)]);
        let (a, b) = (sq(0.0), sq(0.5));
        let segs = union_boundary(&[a.clone(), b.clone()], 0.01);
        let len: f64 = segs.iter().map(|[p, q]| (q.0 - p.0).hypot(q.1 - p.1)).sum();
        assert!((len - 6.0).abs() < 0.03, "perimeter {len}");
        for [p, q] in &segs {
            let mid = ((p.0 + q.0) / 2.0, (p.1 + q.1) / 2.0);
            assert!(
                !inside_convex(mid, &a) && !inside_convex(mid, &b),
                "a kept piece at {mid:?} is inside a part"
            );
        }
    }
}
