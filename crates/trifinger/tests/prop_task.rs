//! Property-based tests of the task parser (issue 16, item 9): a built-in task file with any
//! value replaced or removed, and any text, never panics; it either loads a task that passes
//! validation and the physical sanity checks' code, or fails with a named error.

use proptest::prelude::*;
use trifinger::Task;

/// TOML values that break parsers and checks.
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
    "1.5",
    "1000000000",
    "\"x\"",
    "true",
    "[]",
    "[1.0, 2.0]",
    "[0.0, 0.0, 0.0, 0.0]",
    "{}",
    "{ type = \"box\", half_extents = [0.0, 1.0, 1.0] }",
    "{ type = \"mesh\", vertices = [[0.0, 0.0, 0.0]] }",
    "{ type = \"convex_parts\", parts = [] }",
    "{ type = \"cylinder\", radius = 1e308, half_height = 1e308 }",
    "{ type = \"ycb\", name = \"nothing\" }",
];

/// Dotted paths of every leaf value (array elements included) of a TOML table.
fn leaves(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                out.push(p.clone());
                leaves(&p, v, out);
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                let p = format!("{prefix}.{i}");
                out.push(p.clone());
                leaves(&p, v, out);
            }
        }
        _ => {}
    }
}

/// Replaces (or, with `None`, removes) the value at a dotted path.
fn set(v: &mut toml::Value, path: &str, new: Option<toml::Value>) {
    let (head, rest) = match path.split_once('.') {
        Some((h, r)) => (h, Some(r)),
        None => (path, None),
    };
    match (v, rest) {
        (toml::Value::Table(t), None) => match new {
            Some(n) => {
                t.insert(head.to_string(), n);
            }
            None => {
                t.remove(head);
            }
        },
        (toml::Value::Array(a), None) => {
            let i: usize = head.parse().unwrap();
            match new {
                Some(n) => a[i] = n,
                None => {
                    a.remove(i);
                }
            }
        }
        (toml::Value::Table(t), Some(r)) => set(t.get_mut(head).unwrap(), r, new),
        (toml::Value::Array(a), Some(r)) => set(&mut a[head.parse::<usize>().unwrap()], r, new),
        _ => unreachable!(),
    }
}

fn nasty_value(s: &str) -> toml::Value {
    let t: toml::Table = toml::from_str(&format!("v = {s}")).unwrap();
    t["v"].clone()
}

/// Loading never panics; a loaded task is valid, its checks run, and it round-trips.
fn check(text: &str) -> Result<(), TestCaseError> {
    match Task::from_toml_str(text) {
        Ok(t) => {
            prop_assert!(t.validate().is_ok());
            let _ = t.sanity_problems();
            let back = Task::from_toml_str(&t.to_toml());
            prop_assert!(back.is_ok(), "does not round-trip: {}", back.unwrap_err());
        }
        Err(e) => {
            let m = e.to_string();
            prop_assert!(m.contains("task") || m.contains("YCB"), "{}", m);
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
    fn a_value_replaced_or_removed_never_panics(
        task in prop::sample::select(vec!["cube", "cube-real", "cube-jp"]),
        pick in any::<prop::sample::Index>(),
        nasty in prop::option::weighted(0.9, prop::sample::select(NASTY)),
    ) {
        let mut v: toml::Value = toml::from_str(Task::builtin_toml(task).unwrap()).unwrap();
        let mut paths = Vec::new();
        leaves("", &v, &mut paths);
        let path = &paths[pick.index(paths.len())];
        set(&mut v, path, nasty.map(nasty_value));
        check(&toml::to_string(&v).unwrap())?;
    }

    #[test]
    fn two_values_replaced_never_panic(
        picks in prop::collection::vec((any::<prop::sample::Index>(), prop::sample::select(NASTY)), 2),
    ) {
        let mut v: toml::Value = toml::from_str(Task::builtin_toml("cube").unwrap()).unwrap();
        for (pick, nasty) in picks {
            let mut paths = Vec::new();
            leaves("", &v, &mut paths);
            let path = paths[pick.index(paths.len())].clone();
            set(&mut v, &path, Some(nasty_value(nasty)));
        }
        check(&toml::to_string(&v).unwrap())?;
    }

    #[test]
    fn any_text_never_panics(text in "\\PC{0,200}") {
        check(&text)?;
    }

    #[test]
    fn random_box_and_mesh_shapes_never_panic(
        h in prop::array::uniform3(-1.0..1.0f64),
        verts in prop::collection::vec(prop::array::uniform3(-0.2..0.2f64), 0..8),
    ) {
        let base = Task::builtin_toml("cube").unwrap();
        let cut = |shape: String| {
            base.lines()
                .map(|l| if l.starts_with("shape = ") { shape.clone() } else { l.to_string() })
                .collect::<Vec<_>>()
                .join("\n")
        };
        check(&cut(format!("shape = {{ type = \"box\", half_extents = {h:?} }}")))?;
        let vs: Vec<String> = verts.iter().map(|v| format!("{v:?}")).collect();
        check(&cut(format!(
            "shape = {{ type = \"convex_parts\", parts = [{{ type = \"mesh\", vertices = [{}] }}] }}",
            vs.join(", ")
        )))?;
    }
}
