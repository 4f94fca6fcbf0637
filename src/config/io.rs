//! Reading and writing the tree as TOML: a user's file and overrides, a
//! recording's header, dotted `--set` paths.

use super::translate::*;
use super::tree::*;

impl Config {
    /// A user's config: the TOML `text` (any subset of fields) over the
    /// defaults of the environment and agent that it or the `overrides` name
    /// ([`Config::for_run`]) and of the run they describe (its β's sign:
    /// [`Config::with_run_defaults`]), then the overrides.
    pub fn from_user(text: Option<&str>, overrides: &[String]) -> Result<Config, ConfigError> {
        let named = match text {
            Some(t) => Config::from_toml(t)?,
            None => Config::default(),
        }
        .with_overrides(overrides)?;
        let base = Config::for_run(&named.env.name, named.agent);
        let run = base.clone().under_user(text, overrides)?;
        base.with_run_defaults(&run).under_user(text, overrides)
    }

    /// The user's `text` merged over `self`, then the overrides.
    fn under_user(self, text: Option<&str>, overrides: &[String]) -> Result<Config, ConfigError> {
        let mut tree: toml::Table =
            toml::from_str(&self.to_toml()).expect("a serialised config parses back into a table");
        if let Some(t) = text {
            let mut given: toml::Table =
                toml::from_str(t).map_err(|e| ConfigError::Parse(e.message().to_string()))?;
            move_keys(&mut given).map_err(ConfigError::Parse)?;
            merge(&mut tree, given);
        }
        let text = toml::to_string(&tree).expect("a toml table serialises");
        Config::from_toml(&text)?.with_overrides(overrides)
    }

    /// Parses a TOML document (missing fields take their defaults).
    /// Keys that moved ([`MOVED`]) are read at their new place.
    pub fn from_toml(text: &str) -> Result<Config, ConfigError> {
        let mut tree: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.message().to_string()))?;
        move_keys(&mut tree).map_err(ConfigError::Parse)?;
        if let Some(hint) = replaced_key(&tree) {
            return Err(ConfigError::Parse(hint));
        }
        tree.try_into()
            .map_err(|e| ConfigError::Parse(e.message().to_string()))
    }

    /// Parses the config a recording's header holds. A recording stores the
    /// whole tree, so a field missing from it was added after the recording was
    /// made: it takes the value that reproduces the code that made it
    /// ([`RECORDED_BEFORE`]), not today's default.
    pub fn from_recorded_toml(text: &str) -> Result<Config, ConfigError> {
        let mut tree: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.message().to_string()))?;
        move_keys(&mut tree).map_err(ConfigError::Parse)?;
        for (section, key, value) in RECORDED_BEFORE {
            if let Some(t) = table_at(&mut tree, section) {
                t.entry(key.to_string())
                    .or_insert_with(|| recorded_literal(value));
            }
        }
        for (section, key) in RECORDED_REMOVED {
            if let Some(toml::Value::Table(t)) = tree.get_mut(*section) {
                t.remove(*key);
            }
        }
        upgrade_model_switches(&mut tree);
        let text = toml::to_string(&tree).expect("a toml table serialises");
        Config::from_toml(&text)
    }

    /// Every leaf of the tree where `self` and `other` differ, by its
    /// dotted key, sorted: (key, self's value, other's value), a value as
    /// TOML writes it.
    pub fn differences(&self, other: &Config) -> Vec<(String, String, String)> {
        use std::collections::BTreeMap;
        fn flatten(prefix: &str, v: &toml::Value, out: &mut BTreeMap<String, String>) {
            match v {
                toml::Value::Table(t) => {
                    for (k, v) in t {
                        let key = match prefix.is_empty() {
                            true => k.clone(),
                            false => format!("{prefix}.{k}"),
                        };
                        flatten(&key, v, out);
                    }
                }
                other => {
                    out.insert(prefix.to_string(), other.to_string());
                }
            }
        }
        let flat = |c: &Config| {
            let mut out = BTreeMap::new();
            let tree: toml::Table = toml::from_str(&c.to_toml()).expect("a config serialises");
            flatten("", &toml::Value::Table(tree), &mut out);
            out
        };
        let (a, b) = (flat(self), flat(other));
        let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
        keys.sort();
        keys.dedup();
        let v =
            |m: &BTreeMap<String, String>, k: &str| m.get(k).cloned().unwrap_or("(none)".into());
        keys.into_iter()
            .filter(|k| a.get(*k) != b.get(*k))
            .map(|k| (k.clone(), v(&a, k), v(&b, k)))
            .collect()
    }

    /// The full tree as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the config tree is plain data and always serialises")
    }

    /// Applies `key=value` overrides, where `key` is a dotted path into the tree
    /// and `value` is a TOML value (`sac.lr=1e-3`, `model.hidden=[64,64]`,
    /// `env.name="stochastic2d"`; a bare word is taken as a string).
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Config, ConfigError> {
        if overrides.is_empty() {
            return Ok(self.clone());
        }
        let mut tree: toml::Table =
            toml::from_str(&self.to_toml()).expect("a serialised config parses back into a table");
        for item in overrides {
            let (key, raw) = item
                .split_once('=')
                .ok_or_else(|| ConfigError::OverrideSyntax(item.clone()))?;
            let key = key.trim();
            let key = moved_to(key).unwrap_or(key);
            let raw = raw.trim();
            let replaced = key.strip_prefix("model.").and_then(|k| k.split('.').next());
            if let Some(hint) = replaced.and_then(replaced_hint) {
                return Err(ConfigError::Override {
                    key: item.clone(),
                    reason: hint,
                });
            }
            let value = parse_toml_value(raw);
            set_path(&mut tree, key, value)?;
        }
        let text = toml::to_string(&tree).expect("a toml table serialises");
        toml::from_str(&text).map_err(|e| ConfigError::Override {
            key: overrides.join(" "),
            reason: e.message().to_string(),
        })
    }
}

fn merge(base: &mut toml::Table, top: toml::Table) {
    merge_at(base, top, "");
}

/// [`merge`] of the tables at `path`: a tagged choice ([`TAGGED`]) whose tag
/// `top` changes is replaced whole, as an override of its tag replaces it
/// (the old variant's settings belong to it alone).
fn merge_at(base: &mut toml::Table, top: toml::Table, path: &str) {
    for (k, v) in top {
        let at = if path.is_empty() {
            k.clone()
        } else {
            format!("{path}.{k}")
        };
        let retagged = |b: &toml::Table, t: &toml::Table| {
            TAGGED
                .iter()
                .any(|(p, tag)| *p == at && t.get(*tag).is_some_and(|v| b.get(*tag) != Some(v)))
        };
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) if !retagged(b, &t) => {
                merge_at(b, t, &at)
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn parse_toml_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.into())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

/// The tables that are one tagged choice ([`NextState`], [`Tilt`]), with
/// their tag: an override may set the whole table, change the tag (which
/// drops the old variant's settings: they belong to it alone), or add a
/// setting of the variant (which the variant then accepts or rejects by name).
const TAGGED: &[(&str, &str)] = &[("model.next_state", "draw"), ("model.tilt", "gradient")];

/// The tables a config leaves out of its TOML while they are their defaults
/// ([`crate::model::TrustRegion`]), so that configs recorded before they
/// existed stay this version's to the byte; an override of one of their
/// fields starts from the default table.
fn omitted_defaults() -> [(&'static str, toml::Table); 1] {
    [(
        "model.trust_region",
        toml::Table::try_from(crate::model::TrustRegion::default())
            .expect("a table of numbers serialises"),
    )]
}

/// The float fields a config leaves out of its TOML while they are unset
/// (`Option`s, for the same reason as [`omitted_defaults`]): an override may
/// add one.
const OMITTED_FLOATS: &[&str] = &["sac.actor_lr"];

fn set_path(tree: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), ConfigError> {
    for (path, default) in omitted_defaults() {
        let (section, last) = path.split_once('.').expect("in a section");
        if key.strip_prefix(path).is_some_and(|r| r.starts_with('.'))
            && let Some(toml::Value::Table(t)) = tree.get_mut(section)
        {
            t.entry(last).or_insert(toml::Value::Table(default));
        }
    }
    if let Some((path, tag)) = TAGGED.iter().find(|(p, _)| key == *p) {
        let value = match value {
            toml::Value::Table(t) => t,
            toml::Value::String(v) => [(tag.to_string(), toml::Value::String(v))]
                .into_iter()
                .collect(),
            _ => {
                return Err(ConfigError::Override {
                    key: key.into(),
                    reason: format!(
                        "{path} is a choice: give its {tag} (e.g. {path}.{tag}=...) or a table"
                    ),
                });
            }
        };
        let (section, last) = path
            .split_once('.')
            .expect("a tagged table is in a section");
        return match tree.get_mut(section) {
            Some(toml::Value::Table(t)) => {
                t.insert(last.to_string(), toml::Value::Table(value));
                Ok(())
            }
            _ => Err(ConfigError::Override {
                key: key.into(),
                reason: format!("{section:?} is not a config section"),
            }),
        };
    }
    if let Some((path, tag)) = TAGGED
        .iter()
        .find(|(p, _)| key.strip_prefix(*p).is_some_and(|r| r.starts_with('.')))
    {
        let field = &key[path.len() + 1..];
        let (section, last) = path
            .split_once('.')
            .expect("a tagged table is in a section");
        let Some(toml::Value::Table(choice)) = tree
            .get_mut(section)
            .and_then(|t| t.as_table_mut())
            .and_then(|t| t.get_mut(last))
        else {
            return Err(ConfigError::Override {
                key: key.into(),
                reason: format!("{path} is not in this config"),
            });
        };
        if field == *tag && choice.get(*tag) != Some(&value) {
            choice.clear();
        }
        choice.insert(field.to_string(), value);
        return Ok(());
    }
    let parts: Vec<&str> = key.split('.').collect();
    let (last, parents) = parts.split_last().expect("split yields at least one part");
    let mut table = tree;
    for p in parents {
        table = match table.get_mut(*p) {
            Some(toml::Value::Table(t)) => t,
            _ => {
                return Err(ConfigError::Override {
                    key: key.into(),
                    reason: format!("{p:?} is not a config section"),
                });
            }
        };
    }
    match table.get(*last) {
        None if OMITTED_FLOATS.contains(&key) => {
            let value = match value {
                toml::Value::Integer(i) => toml::Value::Float(i as f64),
                v => v,
            };
            table.insert((*last).to_string(), value);
            Ok(())
        }
        None => Err(ConfigError::Override {
            key: key.into(),
            reason: "no such config field (see `rsvac record --print-config`)".into(),
        }),
        Some(toml::Value::Table(_)) => Err(ConfigError::Override {
            key: key.into(),
            reason: "is a section, not a field".into(),
        }),
        Some(old) => {
            // Let an integer stand where a float is expected (`sac.lr=1`).
            let value = match (old, value) {
                (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
                (_, v) => v,
            };
            table.insert((*last).to_string(), value);
            Ok(())
        }
    }
}
