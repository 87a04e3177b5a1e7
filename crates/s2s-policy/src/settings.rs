//! Settings changed by name: `s2s train collector --set model.KEY=VALUE` and a run's
//! `[collector-model]` table both write TOML values over a preset's model or training settings.

use serde::Serialize;
use serde::de::DeserializeOwned;

/// Keys of a collector model that a setting may not change: what the data, the text encoder or
/// the preset's name decide.
pub const FIXED_MODEL_KEYS: [&str; 5] = ["preset", "cameras", "state-dim", "action-dim", "text-dim"];

/// `base` with `sets` (kebab-case keys, TOML values) written over it. An unknown key, or a value
/// of the wrong type, is an error naming `section.key` (and, for an unknown one, the known keys).
pub fn with_settings<T: Serialize + DeserializeOwned + Clone>(base: &T, sets: &toml::Table, section: &str) -> Result<T, String> {
    // Untouched settings are not round-tripped (TOML has no integers above i64::MAX, and a seed
    // may be one).
    if sets.is_empty() {
        return Ok(base.clone());
    }
    let base_table = toml::Table::try_from(base).map_err(|error| format!("serialising the {section} settings: {error}"))?;
    // Each setting on its own first, so that an error names the one at fault.
    for (key, value) in sets {
        if !base_table.contains_key(key) {
            let known: Vec<&str> = base_table.keys().map(String::as_str).collect();
            return Err(format!("{section}.{key}: no such setting (known: {})", known.join(", ")));
        }
        let mut one = base_table.clone();
        one.insert(key.clone(), value.clone());
        one.try_into::<T>().map_err(|error| format!("{section}.{key}: {}", error.message()))?;
    }
    let mut table = base_table;
    table.extend(sets.iter().map(|(key, value)| (key.clone(), value.clone())));
    table.try_into().map_err(|error: toml::de::Error| format!("{section}: {}", error.message()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SuperTinyConfig;

    #[test]
    fn a_setting_changes_its_key_and_a_wrong_one_is_named() {
        let base = SuperTinyConfig::cpu(2, 8, 8);
        let mut sets = toml::Table::new();
        sets.insert("state-input".into(), toml::Value::Boolean(false));
        sets.insert("dropout".into(), toml::Value::Float(0.0));
        let changed = with_settings(&base, &sets, "model").expect("known keys of the right type");
        assert_eq!(changed, SuperTinyConfig { state_input: false, dropout: 0.0, ..base.clone() });
        let mut unknown = toml::Table::new();
        unknown.insert("no-such-key".into(), toml::Value::Integer(1));
        let error = with_settings(&base, &unknown, "collector-model").unwrap_err();
        assert!(error.starts_with("collector-model.no-such-key: no such setting (known: "), "{error}");
        let mut wrong_type = toml::Table::new();
        wrong_type.insert("state-input".into(), toml::Value::String("maybe".into()));
        assert!(with_settings(&base, &wrong_type, "model").unwrap_err().starts_with("model.state-input: "));
    }
}
