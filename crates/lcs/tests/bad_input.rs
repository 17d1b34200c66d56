//! Bad input gives a clear error naming the problem: non-finite data, mismatched dimensions,
//! malformed model files.

use lcs::{train, Dataset, LcsDims, LcsError, LcsParams, Transition, VioConfig};
use nalgebra::DVector;

const DIMS: LcsDims = LcsDims {
    nx: 3,
    nu: 2,
    nl: 2,
};

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("lcs-bad-input-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn non_finite_data_are_rejected() {
    let good = Transition::new(&[0.0, 1.0, 2.0], &[0.5, 0.5], &[1.0, 1.0, 1.0]);
    for (field, bad) in [
        (
            "x[1] = NaN",
            Transition::new(&[0.0, f64::NAN, 2.0], &[0.5, 0.5], &[1.0, 1.0, 1.0]),
        ),
        (
            "u[0] = inf",
            Transition::new(&[0.0, 1.0, 2.0], &[f64::INFINITY, 0.5], &[1.0, 1.0, 1.0]),
        ),
        (
            "x'[2] = -inf",
            Transition::new(
                &[0.0, 1.0, 2.0],
                &[0.5, 0.5],
                &[1.0, 1.0, f64::NEG_INFINITY],
            ),
        ),
    ] {
        let e = Dataset::new(3, 2, &[good.clone(), bad]).unwrap_err();
        assert!(matches!(e, LcsError::NonFinite(_)), "{e}");
        let msg = e.to_string();
        assert!(msg.contains(&format!("transition 1: {field}")), "{msg}");
    }
    // Prediction with a non-finite state.
    let lcs = LcsParams::random(DIMS, 0.1, false, 0.5, 1).to_lcs();
    let e = lcs
        .predict(
            &DVector::from_vec(vec![0.0, f64::NAN, 0.0]),
            &DVector::zeros(2),
        )
        .unwrap_err();
    assert!(e.to_string().contains("x[1] = NaN"), "{e}");
}

#[test]
fn mismatched_dimensions_are_rejected() {
    let t = Transition::new(&[0.0, 1.0], &[0.5, 0.5], &[1.0, 1.0]);
    let e = Dataset::new(3, 2, &[t]).unwrap_err();
    assert!(
        e.to_string()
            .contains("transition 0: x has length 2, expected 3"),
        "{e}"
    );
    // Data of the wrong size for the model.
    let data = Dataset::new(4, 2, &[Transition::new(&[0.0; 4], &[0.0; 2], &[0.0; 4])]).unwrap();
    let mut p = LcsParams::random(DIMS, 0.1, false, 0.001, 1);
    let e = train(&mut p, &data, 1, &VioConfig::default(), 0).unwrap_err();
    assert!(
        e.to_string()
            .contains("data have nx = 4, nu = 2; the LCS has nx = 3, nu = 2"),
        "{e}"
    );
    let e = p.set_theta(&[0.0; 3]).unwrap_err();
    assert!(e.to_string().contains("Θ has length 3"), "{e}");
}

#[test]
fn malformed_model_files_are_rejected() {
    let p = LcsParams::random(DIMS, 0.1, false, 0.5, 2);
    let path = tmp("good.json");
    p.save(&path).unwrap();
    assert_eq!(LcsParams::load(&path).unwrap(), p);
    let text = std::fs::read_to_string(&path).unwrap();

    let missing = tmp("missing.json");
    let e = LcsParams::load(&missing).unwrap_err().to_string();
    assert!(e.contains("missing.json"), "{e}");

    let cases: Vec<(&str, String, &str)> = vec![
        (
            "truncated",
            text[..text.len() / 2].to_string(),
            "malformed model file",
        ),
        ("not json", "hello".into(), "malformed model file"),
        (
            "wrong format",
            text.replace("lcsrl-lcs-v1", "something-else"),
            "unknown format",
        ),
        // A non-finite number: JSON has no NaN; `null` or an out-of-range literal is what
        // a broken writer leaves.
        (
            "null entry",
            text.replacen("\"d\": [\n", "\"d\": [\n    null,\n", 1),
            "malformed",
        ),
        (
            "huge number",
            text.replacen("\"d\": [\n", "\"d\": [\n    1e999,\n", 1),
            "malformed",
        ),
        (
            "negative s",
            text.replace("\"s\": 0.1", "\"s\": -0.1"),
            "s must be positive",
        ),
        (
            "wrong nλ",
            text.replace("\"nl\": 2", "\"nl\": 3"),
            "C must be 3x3",
        ),
        (
            "missing field",
            text.replace("\"learn_c\"", "\"learn\""),
            "malformed",
        ),
    ];
    for (what, body, expect) in cases {
        let f = tmp(&format!("{}.json", what.replace(' ', "_")));
        std::fs::write(&f, body).unwrap();
        let e = LcsParams::load(&f).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(expect), "{what}: {msg}");
        if matches!(e, LcsError::ModelFile(_)) {
            assert!(
                msg.contains(f.to_str().unwrap()),
                "{what}: the path is named: {msg}"
            );
        }
    }
}
