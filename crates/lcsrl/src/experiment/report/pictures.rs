//! The report's pictures: success curves per task and per transfer (DIR/*.png).

use std::path::{Path, PathBuf};

use anyhow::Result;

use super::aggregate::{find, Group};
use crate::experiment::grid::TRANSFER_SUFFIX;
use crate::plot::{success_curves, Curve};

pub(super) fn to_curve(g: &Group) -> Curve {
    Curve {
        label: format!("{} ({} seeds)", g.method, g.seeds),
        points: g.curve.iter().map(|c| (c.0, c.1)).collect(),
        band: Some(g.curve.iter().map(|c| (c.0, c.2, c.3)).collect()),
    }
}

/// Pictures: per task the from-scratch methods; per transferred method scratch vs cube.
pub(super) fn draw_curves(dir: &Path, tasks: &[String], groups: &[Group]) -> Result<Vec<PathBuf>> {
    let mut pictures = Vec::new();
    for t in tasks {
        let scratch: Vec<Curve> = groups
            .iter()
            .filter(|g| &g.task == t && !g.method.ends_with(TRANSFER_SUFFIX))
            .map(to_curve)
            .collect();
        if !scratch.is_empty() {
            let p = dir.join(format!("curves-{t}.png"));
            success_curves(
                &p,
                &format!("{t}: success, mean and 95% t-interval over seeds"),
                &scratch,
            )?;
            pictures.push(p);
        }
        let mut transfer = Vec::new();
        for g in groups.iter().filter(|g| &g.task == t) {
            if let Some(base) = g.method.strip_suffix(TRANSFER_SUFFIX) {
                if let Some(s) = find(groups, t, base) {
                    transfer.push(to_curve(s));
                }
                transfer.push(to_curve(g));
            }
        }
        if !transfer.is_empty() {
            let p = dir.join(format!("transfer-{t}.png"));
            success_curves(
                &p,
                &format!("{t}: from scratch and from the cube's LCS (95% t-interval)"),
                &transfer,
            )?;
            pictures.push(p);
        }
    }
    Ok(pictures)
}
