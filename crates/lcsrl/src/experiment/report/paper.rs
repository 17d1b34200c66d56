//! The paper's numbers (Table I, Fig. 3) to set beside ours.

use crate::experiment::grid::CUBE;

/// Table I of the paper (docs/reference.md §7): peak vio, peak LCS-RL, final vio, final LCS-RL (mean ±
/// 95%, percent, 10 seeds, 1000 goals).
pub(super) const PAPER_TABLE1: [(&str, [(f64, f64); 4]); 6] = [
    (
        "sugar-box",
        [(87.5, 9.2), (95.9, 2.4), (44.3, 26.2), (95.9, 2.4)],
    ),
    (
        "fish-can",
        [(59.1, 7.3), (69.9, 8.1), (38.8, 13.1), (69.9, 8.1)],
    ),
    ("mug", [(32.5, 8.4), (44.6, 3.9), (10.0, 6.3), (44.6, 3.9)]),
    (
        "wrench",
        [(45.5, 8.7), (60.0, 6.5), (11.5, 8.6), (59.5, 6.6)],
    ),
    (
        "clamp",
        [(24.7, 5.3), (39.3, 9.7), (6.1, 5.6), (38.7, 10.2)],
    ),
    (
        "banana",
        [(28.4, 5.8), (35.5, 5.3), (7.5, 6.6), (35.5, 5.3)],
    ),
];

/// The paper's cube (Fig. 3, docs/reference.md §7), as text.
pub(super) const PAPER_CUBE: [(&str, &str); 4] = [
    ("vio", "peak 55 after 7 min, final ≈ 30"),
    ("lcs-rl", "65 at 25 min, final 71.4"),
    ("ppo", "final ≈ 10"),
    ("pddm", "final ≈ 20"),
];

/// The paper's final figure of (task, method) as text, where it gives one.
pub(super) fn paper_final(task: &str, method: &str) -> String {
    if task == CUBE {
        return match method {
            "lcs-rl" => "71.4".into(),
            "vio" => "≈ 30".into(),
            "ppo" => "≈ 10".into(),
            "pddm" => "≈ 20".into(),
            _ => "–".into(),
        };
    }
    let k = match method {
        "lcs-rl" => 3,
        "vio" => 2,
        _ => return "–".into(),
    };
    PAPER_TABLE1
        .iter()
        .find(|(n, _)| *n == task)
        .map(|(_, v)| format!("{:.1} ± {:.1}", v[k].0, v[k].1))
        .unwrap_or("–".into())
}
