//! Stage-section schemas: each stage declares the section it reads, how to check it and
//! which of its keys apply live; [`crate::Config::parse`] runs every declared schema, so
//! `dapf config check`, `dapf start` and `dapf reload` reject the same values the stage
//! itself would refuse, with the file, line and key.
//!
//! A schema's check is the stage's own: it reads the section into the stage's typed struct
//! ([`typed`]) and runs the stage's `validate`, so there is one copy of every rule.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::de::DeserializeOwned;
use toml::{Table, Value};

/// The stage sections of a configuration file, by name.
pub type Sections = BTreeMap<String, Table>;

/// What a schema found wrong: the dotted key (`camera.rate_hz`, `driver.kp[2]`) and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaError {
    /// Dotted key from the top of the file; array indices in brackets.
    pub key: String,
    /// What is wrong, with the value and what is allowed.
    pub reason: String,
}

impl fmt::Display for SchemaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.key, self.reason)
    }
}

impl SchemaError {
    /// A stage's validation error for `[section]`. Stage errors name their key first
    /// (`camera.rate_hz = NaN outside [5, 60]`, `driver.kp[1] = -1: …`); that leading
    /// dotted key is taken as the error's key, else the section itself.
    pub fn from_stage(section: &str, error: &dyn fmt::Display) -> Self {
        let reason = error.to_string();
        let key = leading_key(section, &reason).unwrap_or(section).to_owned();
        Self { key, reason }
    }
}

/// The dotted key `message` starts with, if it names one of `[section]`.
fn leading_key<'a>(section: &str, message: &'a str) -> Option<&'a str> {
    let end = message
        .find(|c: char| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '[' | ']')))
        .unwrap_or(message.len());
    let key = message[..end].trim_end_matches('.');
    let below = key.strip_prefix(section)?;
    (below.is_empty() || below.starts_with('.')).then_some(key)
}

/// The schema of one stage section.
#[derive(Clone, Copy)]
pub struct SectionSchema {
    /// The section's name (`camera`).
    pub name: &'static str,
    /// Its keys (below the section) that a running stage applies without a restart; a
    /// process may list these, or keys below them, in `live`.
    pub live: &'static [&'static str],
    /// Checks the section (reading others it depends on; absent ones are the stages'
    /// defaults); the path is the configuration file's, which anchors relative paths.
    pub check: fn(&Sections, &Path) -> Result<(), SchemaError>,
}

impl fmt::Debug for SectionSchema {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SectionSchema")
            .field("name", &self.name)
            .field("live", &self.live)
            .finish_non_exhaustive()
    }
}

impl SectionSchema {
    /// Whether `dotted` (`driver.speed_scale`, `apf.ssm.enabled`) is one of this section's
    /// live keys or lies below one.
    #[must_use]
    pub fn is_live(&self, dotted: &str) -> bool {
        let Some(below) = dotted
            .strip_prefix(self.name)
            .and_then(|r| r.strip_prefix('.'))
        else {
            return false;
        };
        self.live.iter().any(|live| {
            below == *live
                || below
                    .strip_prefix(live)
                    .is_some_and(|rest| rest.starts_with('.'))
        })
    }
}

/// `[section]` of `sections` read as the stage's typed `T` (an absent section is an empty
/// table, so `T`'s defaults); a wrong type or an unknown key names its dotted key.
pub fn typed<T: DeserializeOwned>(sections: &Sections, section: &str) -> Result<T, SchemaError> {
    let table = sections.get(section).cloned().unwrap_or_default();
    serde_path_to_error::deserialize(Value::Table(table)).map_err(|e| {
        let path = e.path().to_string();
        let (field, reason) = crate::plain_reason(e.into_inner().message());
        let mut key = if path == "." {
            section.to_owned()
        } else {
            format!("{section}.{path}")
        };
        // An unknown key: its own name, not its table's.
        if let Some(field) = field.filter(|f| !key.ends_with(&format!(".{f}"))) {
            key = format!("{key}.{field}");
        }
        SchemaError { key, reason }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize, Debug, Default)]
    #[serde(deny_unknown_fields, default)]
    struct Inner {
        gain: f64,
    }

    #[derive(serde::Deserialize, Debug, Default)]
    #[serde(deny_unknown_fields, default)]
    struct Stage {
        rate_hz: f64,
        inner: Inner,
    }

    fn sections(text: &str) -> Sections {
        let doc: Table = text.parse().unwrap();
        doc.into_iter()
            .map(|(k, v)| (k, v.as_table().unwrap().clone()))
            .collect()
    }

    #[test]
    fn typed_errors_name_the_nested_key() {
        let s = sections("[stage]\nrate_hz = 1.0\n[stage.inner]\ngain = \"x\"\n");
        let e = typed::<Stage>(&s, "stage").unwrap_err();
        assert_eq!(e.key, "stage.inner.gain", "{e}");
        let s = sections("[stage.inner]\ngian = 1.0\n");
        let e = typed::<Stage>(&s, "stage").unwrap_err();
        assert_eq!(e.key, "stage.inner.gian", "{e}");
        assert_eq!(e.reason, "unknown key (allowed: gain)", "{e}");
        assert!(typed::<Stage>(&Sections::new(), "stage").is_ok());
    }

    #[test]
    fn stage_errors_keep_their_leading_key() {
        let e = SchemaError::from_stage("camera", &"camera.position[2] = NaN outside [0, 1]");
        assert_eq!(e.key, "camera.position[2]");
        let e = SchemaError::from_stage("camera", &"cameras: no");
        assert_eq!(e.key, "camera");
        let e = SchemaError::from_stage("driver", &"joint 2 needs 1 s");
        assert_eq!(e.key, "driver");
    }

    #[test]
    fn live_keys_cover_what_lies_below_them() {
        let schema = SectionSchema {
            name: "apf",
            live: &["rho_m", "ssm"],
            check: |_, _| Ok(()),
        };
        assert!(schema.is_live("apf.rho_m"));
        assert!(schema.is_live("apf.ssm"));
        assert!(schema.is_live("apf.ssm.enabled"));
        assert!(!schema.is_live("apf.rho"));
        assert!(!schema.is_live("apf.rho_m_x"));
        assert!(!schema.is_live("apf"));
        assert!(!schema.is_live("driver.rho_m"));
    }
}
