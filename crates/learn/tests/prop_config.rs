//! Property-based tests of the training configuration parser (issue 16, item 9): the fully
//! resolved default configuration with any value replaced by a nasty one, two at once, or
//! any text, never panics; it either loads a configuration that validates and round-trips,
//! or fails with a `configuration:` error that names a key.

use learn::TrainConfig;
use proptest::prelude::*;

const NASTY: &[&str] = &[
    "-1",
    "0",
    "0.0",
    "-0.0",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "1e-308",
    "9223372036854775807",
    "99999999999999999999",
    "1.5",
    "7",
    "1000000000",
    "\"x\"",
    "\"\"",
    "true",
    "[]",
    "[0]",
    "{}",
];

/// (section, key) of every `key = value` line of a TOML text, with the line's index.
fn keys(text: &str) -> Vec<(usize, String)> {
    let mut section = String::new();
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if t.starts_with('[') {
            section = t.trim_matches(|c| c == '[' || c == ']').to_string();
        } else if let Some((k, _)) = t.split_once('=') {
            let k = k.trim();
            out.push((
                i,
                if section.is_empty() {
                    k.to_string()
                } else {
                    format!("{section}.{k}")
                },
            ));
        }
    }
    out
}

/// The default configuration with inline arrays (one `key = value` per line).
fn flat_toml() -> String {
    toml::to_string(&TrainConfig::default()).unwrap()
}

fn replace_line(text: &str, i: usize, value: &str) -> String {
    text.lines()
        .enumerate()
        .map(|(j, l)| match (j == i, l.split_once('=')) {
            (true, Some((k, _))) => format!("{k}= {value}"),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every key name a configuration error may mention.
fn all_keys() -> Vec<String> {
    keys(&flat_toml())
        .into_iter()
        .map(|(_, k)| k.rsplit('.').next().unwrap().to_string())
        .collect()
}

fn check(text: &str, changed: &[&str]) -> Result<(), TestCaseError> {
    match TrainConfig::from_toml_str(text) {
        Ok(c) => {
            prop_assert!(c.validate().is_ok());
            let back = TrainConfig::from_toml_str(&c.to_toml());
            prop_assert!(back.is_ok(), "does not round-trip: {}", back.unwrap_err());
            prop_assert_eq!(back.unwrap(), c);
        }
        Err(e) => {
            let m = e.to_string();
            prop_assert!(m.starts_with("configuration: "), "{}", m);
            // A value error names the key that was changed (or the key it must agree with).
            // (A syntax error is named by its line instead.)
            if !changed.is_empty() && !m.contains("TOML parse error at line") {
                let named = changed
                    .iter()
                    .any(|k| m.contains(k.rsplit('.').next().unwrap()))
                    || all_keys().iter().any(|k| {
                        m.contains(&format!(".{k}"))
                            || m.starts_with(&format!("configuration: {k}"))
                    });
                prop_assert!(named, "names no key: {}", m);
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 256,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn a_value_replaced_never_panics_and_is_named(
        pick in any::<prop::sample::Index>(), nasty in prop::sample::select(NASTY),
    ) {
        let text = flat_toml();
        let ks = keys(&text);
        let (line, key) = &ks[pick.index(ks.len())];
        check(&replace_line(&text, *line, nasty), &[key])?;
    }

    #[test]
    fn two_values_replaced_never_panic(
        picks in prop::collection::vec((any::<prop::sample::Index>(), prop::sample::select(NASTY)), 2),
    ) {
        let mut text = flat_toml();
        let mut changed = Vec::new();
        for (pick, nasty) in &picks {
            let ks = keys(&text);
            let (line, key) = ks[pick.index(ks.len())].clone();
            text = replace_line(&text, line, nasty);
            changed.push(key);
        }
        let changed: Vec<&str> = changed.iter().map(|s| s.as_str()).collect();
        check(&text, &changed)?;
    }

    #[test]
    fn any_text_never_panics(text in "\\PC{0,200}") {
        check(&text, &[])?;
    }

    #[test]
    fn any_line_appended_never_panics(line in "[a-z_.\\[\\]]{1,12} ?=? ?[0-9a-z.\"\\[\\]-]{0,10}") {
        let text = format!("{}\n{line}\n", flat_toml());
        check(&text, &[])?;
    }
}
