//! Configurations and checkpoints written before `[mpc.native]` (issue 40), whose native
//! solver's options were the `mpc.native_*` keys: they load as the same configuration, the
//! keys moved into `mpc.native` (a key given both ways is an error naming both).

use crate::LearnError;

use super::TrainConfig;

/// The old `[mpc]` key and its `[mpc.native]` name (`mpc::NativeOptions`).
pub const NATIVE_KEYS: [(&str, &str); 6] = [
    ("native_mu_warm", "mu_init_warm"),
    ("native_warm", "warm_entry"),
    ("native_tol", "tol"),
    ("native_corrector", "corrector"),
    ("native_active_set", "active_set"),
    ("native_active_set_backoff", "active_set_backoff"),
];

/// Moves the old keys of a configuration's `mpc` object (JSON) into `mpc.native`; whether
/// there were any.
pub fn upgrade(cfg: &mut serde_json::Value) -> Result<bool, LearnError> {
    let Some(mpc) = cfg.get_mut("mpc").and_then(|m| m.as_object_mut()) else {
        return Ok(false);
    };
    let mut moved = Vec::new();
    for (old, new) in NATIVE_KEYS {
        if let Some(v) = mpc.remove(old) {
            moved.push((old, new, v));
        }
    }
    if moved.is_empty() {
        return Ok(false);
    }
    let native = mpc
        .entry("native")
        .or_insert_with(|| serde_json::Value::Object(Default::default()));
    let Some(native) = native.as_object_mut() else {
        return Err(LearnError::Config(
            "mpc.native: expected a table of the native solver's options".into(),
        ));
    };
    for (old, new, v) in moved {
        if native.contains_key(new) {
            return Err(LearnError::Config(format!(
                "mpc.{old} and mpc.native.{new} are one option: give it once, as mpc.native.{new}"
            )));
        }
        native.insert(new.to_string(), v);
    }
    Ok(true)
}

/// A TOML configuration with the old keys, upgraded; `None` for one without them (or one
/// that does not parse: [`TrainConfig::from_toml_str`] names its error).
pub(super) fn from_old_toml(text: &str) -> Result<Option<TrainConfig>, LearnError> {
    let Ok(table) = toml::from_str::<toml::Table>(text) else {
        return Ok(None);
    };
    let mut v = serde_json::to_value(&table)
        .map_err(|e| LearnError::Config(format!("configuration: {e}")))?;
    if !upgrade(&mut v)? {
        return Ok(None);
    }
    serde_json::from_value(v)
        .map(Some)
        .map_err(|e| LearnError::Config(format!("{e} (in a configuration with the old mpc.native_* keys; see docs/options.md's [mpc.native])")))
}

/// A checkpoint's JSON with the old keys in its configuration (`cfg`), upgraded; `None`
/// when it has none (the common case, checked on the text before any parse).
pub fn upgrade_checkpoint(text: &str) -> Result<Option<String>, LearnError> {
    if !NATIVE_KEYS
        .iter()
        .any(|(old, _)| text.contains(&format!("\"{old}\"")))
    {
        return Ok(None);
    }
    let mut v: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| LearnError::Checkpoint(format!("malformed checkpoint: {e}")))?;
    let Some(cfg) = v.get_mut("cfg") else {
        return Ok(None);
    };
    if !upgrade(cfg)? {
        return Ok(None);
    }
    Ok(Some(v.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const OLD: &str = "method = \"lcs-rl\"\n[mpc]\nhorizon = 7\nnative_mu_warm = 0.01\nnative_warm = \"path\"\nnative_tol = 1e-8\nnative_corrector = true\nnative_active_set = true\nnative_active_set_backoff = true\n";
    const NEW: &str = "method = \"lcs-rl\"\n[mpc]\nhorizon = 7\n[mpc.native]\nmu_init_warm = 0.01\nwarm_entry = \"path\"\ntol = 1e-8\ncorrector = true\nactive_set = true\nactive_set_backoff = true\n";

    /// A configuration with the old keys is the same configuration as with `[mpc.native]`.
    #[test]
    fn old_keys_load_as_the_native_section() {
        let old = TrainConfig::from_toml_str(OLD).unwrap();
        let new = TrainConfig::from_toml_str(NEW).unwrap();
        assert_eq!(old, new);
        assert_eq!(new.mpc.native.mu_init_warm, 0.01);
        assert_eq!(new.mpc.native.warm_entry, mpc::WarmEntry::Path);
        assert!(new.mpc.native.active_set_backoff);
        // Written back, it has the new form only.
        let text = new.to_toml();
        assert!(
            text.contains("[mpc.native]") && !text.contains("native_"),
            "{text}"
        );
        assert_eq!(TrainConfig::from_toml_str(&text).unwrap(), new);
    }

    /// One option given both ways is refused, naming both; an old key out of its range is
    /// named by its new key.
    #[test]
    fn old_and_new_key_together_are_refused() {
        let both = "[mpc]\nnative_tol = 1e-8\n[mpc.native]\ntol = 1e-9\n";
        let e = TrainConfig::from_toml_str(both).unwrap_err().to_string();
        assert!(
            e.contains("mpc.native_tol") && e.contains("mpc.native.tol"),
            "{e}"
        );
        let bad = "[mpc]\nnative_tol = 1e-3\n";
        let e = TrainConfig::from_toml_str(bad).unwrap_err().to_string();
        assert!(e.contains("mpc.native.tol"), "{e}");
        let unknown = "[mpc]\nnative_tol = 1e-8\nhorizn = 3\n";
        let e = TrainConfig::from_toml_str(unknown).unwrap_err().to_string();
        assert!(e.contains("horizn"), "{e}");
    }

    /// A checkpoint's configuration with the old keys is upgraded; one without is left as it
    /// is (no parse).
    #[test]
    fn checkpoints_with_old_keys_are_upgraded() {
        let cfg = TrainConfig::from_toml_str(NEW).unwrap();
        let mut v = serde_json::json!({ "cfg": serde_json::to_value(&cfg).unwrap(), "iter": 3 });
        assert!(upgrade_checkpoint(&v.to_string()).unwrap().is_none());
        let mpc = v["cfg"]["mpc"].as_object_mut().unwrap();
        let native = mpc.remove("native").unwrap();
        for (old, new) in NATIVE_KEYS {
            mpc.insert(old.to_string(), native[new].clone());
        }
        let up = upgrade_checkpoint(&v.to_string()).unwrap().unwrap();
        let back: serde_json::Value = serde_json::from_str(&up).unwrap();
        let restored: TrainConfig = serde_json::from_value(back["cfg"].clone()).unwrap();
        assert_eq!(restored, cfg);
        assert_eq!(back["iter"], 3);
    }
}
