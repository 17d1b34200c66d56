//! The Markdown tables of table1.md: Table I on the final models, the seed protocol's check,
//! the curves' Table I, the cube (Fig. 3) and the transfer (Fig. 4).

use learn::stats::mean_ci;

use super::aggregate::{find, Final, Group};
use super::paper::{paper_final, PAPER_CUBE, PAPER_TABLE1};
use crate::experiment::grid::{CUBE, TRANSFER_SUFFIX};

/// Table I as the paper measures it: each seed's final model on 1000 goals.
pub(super) fn table_final(finals: &[Final]) -> String {
    if finals.is_empty() {
        return String::new();
    }
    let (lo, hi) = (
        finals.iter().map(|f| f.goals.0).min().unwrap_or(0),
        finals.iter().map(|f| f.goals.1).max().unwrap_or(0),
    );
    let goals = if lo == hi {
        lo.to_string()
    } else {
        format!("{lo}–{hi}")
    };
    let mut md = format!(
        "## Table I: final models on {goals} goals\n\n\
         Each seed's final model on {goals} goals of goal set {seed} (`lcsrl eval --model \
         CELL/model.json --goals {goals} --seed {seed}`, cached as CELL/{file}); mean ± half-width \
         of the 95% t-interval over seeds, the worst seed, and the paper's final figure (10 \
         seeds, 1000 goals).\n\n",
        seed = crate::experiment::final_eval::GOALS_SEED,
        file = crate::experiment::final_eval::FILE
    );
    md.push_str("| task | method | seeds | final success per seed (%) | mean ± 95% t | worst seed | paper (final) |\n");
    md.push_str("|---|---|---|---|---|---|---|\n");
    for f in finals {
        let per: Vec<String> = f
            .seeds
            .iter()
            .map(|s| format!("{:.1}", 100.0 * s.1))
            .collect();
        let ids: Vec<u64> = f.seeds.iter().filter_map(|s| s.0.parse().ok()).collect();
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} (seed {}) | {} |\n",
            f.task.replace('-', " "),
            method_name(&f.method),
            crate::cmd::experiment::seed_list(&ids),
            per.join(" "),
            pct(f.mean, f.ci95, f.seeds.len()),
            100.0 * f.worst,
            f.worst_seed,
            paper_final(&f.task, &f.method)
        ));
    }
    let missing: Vec<String> = finals
        .iter()
        .filter(|f| !f.unevaluated.is_empty())
        .map(|f| format!("{}/{} seeds {}", f.task, f.method, f.unevaluated.join(",")))
        .collect();
    if !missing.is_empty() {
        md.push_str(&format!(
            "\nNot evaluated on 1000 goals: {}\n",
            missing.join("; ")
        ));
    }
    md.push('\n');
    md.push_str(&table_halves(finals));
    md
}

/// The seed protocol's check (docs/seeds.md) for every group holding seeds 1–10: the mean of
/// seeds 6–10 against the 95% t-interval of seeds 1–5.
pub(super) fn table_halves(finals: &[Final]) -> String {
    let of = |f: &Final, ids: std::ops::RangeInclusive<u64>| -> Option<Vec<f64>> {
        ids.map(|i| {
            f.seeds
                .iter()
                .find(|s| s.0.parse::<u64>().ok() == Some(i))
                .map(|s| s.1)
        })
        .collect()
    };
    let rows: Vec<String> = finals
        .iter()
        .filter_map(|f| {
            let (a, b) = (of(f, 1..=5)?, of(f, 6..=10)?);
            let (ma, ha) = mean_ci(&a);
            let (mb, _) = mean_ci(&b);
            let inside = (mb - ma).abs() <= ha;
            Some(format!(
                "| {} | {} | {} | {:.1} | {} |\n",
                f.task.replace('-', " "),
                method_name(&f.method),
                pct(ma, ha, a.len()),
                100.0 * mb,
                if inside { "yes" } else { "**no**" }
            ))
        })
        .collect();
    if rows.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "### Seeds 6–10 against seeds 1–5\n\n\
         The seed protocol's check (docs/seeds.md): does the mean of seeds 6–10 lie within the \
         95% t-interval of seeds 1–5?\n\n\
         | task | method | seeds 1–5: mean ± 95% t | seeds 6–10: mean | inside |\n|---|---|---|---|---|\n",
    );
    for r in rows {
        md.push_str(&r);
    }
    md.push('\n');
    md
}

pub(super) fn method_name(m: &str) -> String {
    let (base, from) = match m.strip_suffix(TRANSFER_SUFFIX) {
        Some(b) => (b, " from the cube"),
        None => (m, ""),
    };
    let b = match base {
        "vio" => "L_vio only",
        "lcs-rl" => "LCS-RL",
        "ppo" => "PPO only",
        "pddm" => "PDDM",
        other => other,
    };
    format!("{b}{from}")
}

/// "mean ± half-width (seeds)" in percent; a single seed has no interval.
pub(super) fn pct(m: f64, h: f64, seeds: usize) -> String {
    if seeds < 2 {
        format!("{:.1} (1)", 100.0 * m)
    } else {
        format!("{:.1} ± {:.1} ({seeds})", 100.0 * m, 100.0 * h)
    }
}

/// A table entry: the group's peak or final success, mean ± t-interval (seeds).
pub(super) fn ours(g: Option<&Group>, peak: bool) -> String {
    match g {
        Some(g) if peak => pct(g.peak_mean, g.peak_ci95, g.seeds),
        Some(g) => pct(g.final_mean, g.final_ci95, g.seeds),
        None => "–".into(),
    }
}

/// Table I: the objects, violation loss only against LCS-RL, beside the paper's.
pub(super) fn table_objects(tasks: &[String], groups: &[Group]) -> String {
    let objects: Vec<&String> = tasks.iter().filter(|t| *t != CUBE).collect();
    let mut md = String::new();
    if objects.is_empty() {
        return md;
    }
    md.push_str(
        "## Curves' Table I (100 fixed goals): the objects, violation loss only against LCS-RL\n\n",
    );
    md.push_str(
        "| object | | peak, L_vio only | peak, LCS-RL | final, L_vio only | final, LCS-RL |\n",
    );
    md.push_str("|---|---|---|---|---|---|\n");
    for t in &objects {
        let paper = PAPER_TABLE1.iter().find(|(n, _)| n == t).map(|(_, v)| v);
        let p = |k: usize| {
            paper
                .map(|v| format!("{:.1} ± {:.1}", v[k].0, v[k].1))
                .unwrap_or("–".into())
        };
        md.push_str(&format!(
            "| {} | paper | {} | {} | {} | {} |\n",
            t.replace('-', " "),
            p(0),
            p(1),
            p(2),
            p(3)
        ));
        let (v, l) = (find(groups, t, "vio"), find(groups, t, "lcs-rl"));
        md.push_str(&format!(
            "| | ours | {} | {} | {} | {} |\n",
            ours(v, true),
            ours(l, true),
            ours(v, false),
            ours(l, false)
        ));
    }
    md.push('\n');
    md
}

/// Fig. 3: the cube's methods beside the paper's figures.
pub(super) fn table_cube(groups: &[Group]) -> String {
    let mut md = String::from("## Fig. 3: the cube\n\n");
    md.push_str(
        "| method | paper | ours: peak | ours: final | minutes of data |\n|---|---|---|---|---|\n",
    );
    for g in groups.iter().filter(|g| g.task == CUBE) {
        let paper = PAPER_CUBE
            .iter()
            .find(|(n, _)| *n == g.method)
            .map(|(_, s)| *s)
            .unwrap_or("–");
        md.push_str(&format!(
            "| {} | {paper} | {} | {} | {:.1} |\n",
            method_name(&g.method),
            ours(Some(g), true),
            ours(Some(g), false),
            g.final_minutes
        ));
    }
    md.push('\n');
    md
}

/// Fig. 4: transfer from the cube's learned LCS, scratch against from-cube per object.
pub(super) fn table_transfer(groups: &[Group]) -> String {
    let transfers: Vec<&Group> = groups
        .iter()
        .filter(|g| g.method.ends_with(TRANSFER_SUFFIX))
        .collect();
    let mut md = String::new();
    if transfers.is_empty() {
        return md;
    }
    md.push_str("## Fig. 4: transfer from the cube's learned LCS (same seed)\n\n");
    md.push_str("The paper: starting from the cube's model speeds up every object and ends higher on all but the sugar box. \
                 \"Mean over the run\" averages each seed's evaluations (higher = learns faster).\n\n");
    md.push_str("| object | method | peak: scratch | peak: from cube | final: scratch | final: from cube | mean over the run: scratch | from cube |\n");
    md.push_str("|---|---|---|---|---|---|---|---|\n");
    for g in transfers {
        let base = g.method.trim_end_matches(TRANSFER_SUFFIX);
        let s = find(groups, &g.task, base);
        let mean = |g: Option<&Group>| {
            g.map(|g| pct(g.curve_mean, g.curve_mean_ci95, g.seeds))
                .unwrap_or("–".into())
        };
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
            g.task.replace('-', " "),
            method_name(base),
            ours(s, true),
            ours(Some(g), true),
            ours(s, false),
            ours(Some(g), false),
            mean(s),
            mean(Some(g))
        ));
    }
    md.push('\n');
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn group(task: &str, xs: &[f64]) -> Final {
        Final {
            task: task.into(),
            method: "lcs-rl".into(),
            goals: (1000, 1000),
            seeds: xs
                .iter()
                .enumerate()
                .map(|(i, x)| ((i + 1).to_string(), *x))
                .collect(),
            mean: 0.0,
            ci95: 0.0,
            worst: 0.0,
            worst_seed: String::new(),
            unevaluated: vec![],
        }
    }

    #[test]
    fn the_halves_check_compares_seeds_6_to_10_with_the_interval_of_1_to_5() {
        let same = group(
            "cube",
            &[0.9, 0.92, 0.88, 0.91, 0.89, 0.9, 0.91, 0.89, 0.9, 0.9],
        );
        let shifted = group(
            "mug",
            &[0.9, 0.92, 0.88, 0.91, 0.89, 0.6, 0.61, 0.59, 0.6, 0.6],
        );
        let short = group("wrench", &[0.9, 0.92, 0.88]);
        let t = table_halves(&[same, shifted, short]);
        assert!(
            t.contains("| cube | LCS-RL | 90.0 ± 2.0 (5) | 90.0 | yes |"),
            "{t}"
        );
        assert!(
            t.contains("| mug | LCS-RL | 90.0 ± 2.0 (5) | 60.0 | **no** |"),
            "{t}"
        );
        assert!(!t.contains("wrench"), "{t}");
        assert_eq!(table_halves(&[group("cube", &[0.9; 5])]), "");
    }
}
