//! Property-based tests of the model file loader (issue 16, item 9): random and mutated JSON
//! never panics, and either loads a model whose every derived matrix is finite or fails with a
//! named error.

use lcs::{LcsDims, LcsError, LcsParams};
use proptest::prelude::*;

/// Values that break parsers: out of range, not numbers, wrong types.
const NASTY: &[&str] = &[
    "-1",
    "0",
    "-0.0",
    "1e308",
    "-1e308",
    "1e309",
    "1e200",
    "18446744073709551616",
    "99999999999999999999999",
    "4294967296",
    "1000000000000",
    "0.5",
    "null",
    "\"x\"",
    "[]",
    "[[]]",
    "{}",
    "true",
];

/// Byte spans of the numbers in a JSON text.
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'-' || b[i].is_ascii_digit() {
            let start = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_digit() || b"+-.eE".contains(&b[i])) {
                i += 1;
            }
            out.push((start, i));
        } else if b[i] == b'"' {
            // Skip strings ("lcsrl-lcs-v1" has digits).
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += 1;
            }
            i += 1;
        } else {
            i += 1;
        }
    }
    out
}

fn model_json(nx: usize, nu: usize, nl: usize, learn_c: bool, seed: u64) -> String {
    LcsParams::random(LcsDims { nx, nu, nl }, 0.1, learn_c, 0.5, seed).to_json()
}

/// A loaded model is usable: its LCS (with F = G Gᵀ + s·I + H − Hᵀ) passes validation.
fn check(r: Result<LcsParams, LcsError>) -> Result<(), TestCaseError> {
    match r {
        Ok(p) => {
            prop_assert!(p.s > 0.0 && p.s.is_finite());
            let v = p.to_lcs().validate();
            prop_assert!(
                v.is_ok(),
                "loaded, but its LCS is invalid: {}",
                v.unwrap_err()
            );
        }
        Err(e) => prop_assert!(!e.to_string().trim().is_empty()),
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
    fn a_number_replaced_by_any_value_never_panics(
        nx in 1usize..5, nu in 1usize..4, nl in 1usize..4, learn_c: bool, seed: u64,
        pick in any::<prop::sample::Index>(), nasty in prop::sample::select(NASTY),
    ) {
        let text = model_json(nx, nu, nl, learn_c, seed);
        let spans = number_spans(&text);
        let (a, b) = spans[pick.index(spans.len())];
        let mutated = format!("{}{}{}", &text[..a], nasty, &text[b..]);
        check(LcsParams::from_json(&mutated))?;
    }

    #[test]
    fn a_truncated_or_spliced_file_never_panics(
        nx in 1usize..5, nu in 1usize..4, nl in 1usize..4, seed: u64,
        cut in any::<prop::sample::Index>(), junk in "[\\[\\]{}0-9,.:\"a-zA-Z -]{0,12}",
    ) {
        let text = model_json(nx, nu, nl, false, seed);
        let mut at = cut.index(text.len());
        while !text.is_char_boundary(at) {
            at -= 1;
        }
        check(LcsParams::from_json(&text[..at]))?;
        check(LcsParams::from_json(&format!("{}{junk}{}", &text[..at], &text[at..])))?;
    }

    #[test]
    fn any_text_never_panics(text in "\\PC{0,200}") {
        check(LcsParams::from_json(&text))?;
    }

    #[test]
    fn a_valid_model_round_trips(nx in 1usize..5, nu in 1usize..4, nl in 1usize..4, learn_c: bool, seed: u64) {
        let text = model_json(nx, nu, nl, learn_c, seed);
        let p = LcsParams::from_json(&text).unwrap();
        prop_assert_eq!(p.to_json(), text);
    }
}

#[test]
fn huge_finite_entries_that_overflow_f_are_refused() {
    // G = 1e200: F = G Gᵀ + s·I overflows to inf; the loader must refuse it.
    let text = model_json(2, 2, 2, false, 1);
    let spans = number_spans(&text);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let g00 = v["G"][0][0].to_string();
    let (a, b) = *spans
        .iter()
        .find(|(a, b)| text[*a..*b] == g00 && text[..*a].contains("\"G\""))
        .unwrap();
    let mutated = format!("{}1e200{}", &text[..a], &text[b..]);
    let e = LcsParams::from_json(&mutated).unwrap_err().to_string();
    assert!(e.contains('F'), "{e}");
}
