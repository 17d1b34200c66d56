//! The options reference (docs/options.md), rendered from the declarations: every option of
//! a training configuration with its type, default, allowed range and doc, one table per
//! section. A test keeps docs/options.md equal to [`options_reference`]; after changing a
//! declaration, `LCSRL_WRITE_DOCS=1 cargo test -p learn --release --lib reference` rewrites
//! it.

use crate::config::TrainConfig;

/// The reference as markdown.
pub fn options_reference() -> String {
    let defaults = toml::Value::try_from(TrainConfig::default()).expect("defaults serialise");
    let mut out = String::from(
        "# Training options\n\n\
         Every key of a training configuration (`lcsrl train --config FILE`, `configs/`), generated \
         from the declarations in the code (`#[option(default = ..., range = ...)]` on each \
         field: crates/learn/src/config.rs, crates/learn/src/ppo/settings.rs, \
         crates/learn/src/pddm/mod.rs, crates/lcs/src/violation.rs); do not edit by hand. A \
         value outside its range is refused before any work, naming the key. Ranges that \
         depend on another key are stated in the description and checked too. Regenerate with \
         `LCSRL_WRITE_DOCS=1 cargo test -p learn --release --lib reference`.\n",
    );
    let mut section = None;
    for o in TrainConfig::options() {
        let (sec, name) = match o.key.rsplit_once('.') {
            Some((s, n)) => (s, n),
            None => ("", o.key),
        };
        if section != Some(sec) {
            section = Some(sec);
            let title = if sec.is_empty() {
                "top level".to_string()
            } else {
                format!("`[{sec}]`")
            };
            out.push_str(&format!(
                "\n## {title}\n\n| key | type | default | allowed | description |\n|---|---|---|---|---|\n"
            ));
        }
        let range = match o.range {
            Some(r) if r.integer => format!("integer in {}", integer_range(r)),
            Some(r) => r.to_string(),
            None => "—".into(),
        };
        out.push_str(&format!(
            "| `{name}` | `{}` | {} | {range} | {} |\n",
            o.ty,
            default_of(&defaults, o.key),
            o.doc
                .replace('|', "\\|")
                .replace("[`", "`")
                .replace("`]", "`")
        ));
    }
    out
}

/// An integer range with its open ends as the nearest included integers.
fn integer_range(r: options::Range) -> String {
    let lo = if r.lo_in { r.lo } else { r.lo + 1.0 };
    let hi = if r.hi_in { r.hi } else { r.hi - 1.0 };
    // The largest TOML integer does not print exactly as an f64.
    if hi >= crate::config::TOML_INT_MAX as f64 {
        return format!("[{lo}, 2^63 − 1]");
    }
    format!("[{}, {}]", options::Num(lo), options::Num(hi))
}

/// The default of `key` as TOML, "absent" when the default leaves it out.
fn default_of(defaults: &toml::Value, key: &str) -> String {
    let mut v = defaults;
    for part in key.split('.') {
        match v.get(part) {
            Some(next) => v = next,
            None => return "absent".into(),
        }
    }
    let s = match v {
        toml::Value::Table(t) if t.is_empty() => "{}".to_string(),
        // Small and large rates as 1e-8, not 0.00000001.
        toml::Value::Float(f) if *f != 0.0 && (f.abs() < 1e-3 || f.abs() > 1e6) => {
            options::Num(*f).to_string()
        }
        other => other.to_string(),
    };
    format!("`{}`", s.replace('|', "\\|"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// docs/options.md is the reference of today's declarations.
    #[test]
    fn docs_options_md_is_generated_from_the_declarations() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/options.md");
        let want = options_reference();
        if std::env::var_os("LCSRL_WRITE_DOCS").is_some() {
            std::fs::write(&path, &want).expect("write docs/options.md");
        }
        let have = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            have == want,
            "docs/options.md is not the reference of the declarations; regenerate it with \
             `LCSRL_WRITE_DOCS=1 cargo test -p learn --release --lib reference`"
        );
    }

    /// Every option is in the reference once, with a doc, and every declared range admits
    /// its default.
    #[test]
    fn every_option_is_documented_once_and_its_default_is_in_range() {
        let opts = TrainConfig::options();
        let mut keys: Vec<&str> = opts.iter().map(|o| o.key).collect();
        let n = keys.len();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), n, "a key twice");
        assert!(n > 100, "{n} options");
        for o in &opts {
            assert!(!o.doc.is_empty(), "{} has no doc", o.key);
        }
        TrainConfig::default()
            .check_ranges()
            .expect("defaults in range");
        for k in ["ppo.lr", "mpc.horizon", "vio.xi", "pddm.samples", "seed"] {
            assert!(keys.contains(&k), "{k}");
        }
    }
}
