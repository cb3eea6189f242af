//! The error of a configuration value: which key, and what is wrong with it.
//!
//! Every layer validates its own table (the env, `sim`, `sim.servo`, the GA's `ga`, the
//! robot's `[bus]`…) and says which key is at fault, so a user fixes the right line and
//! the server can answer `bad_kwargs` naming it.

/// A configuration value that is unknown, malformed or out of range.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}", self.describe())]
pub struct ConfigError {
    /// The dotted key at fault (`sim.dt`, `ga.population`), or the table or source when
    /// no single key is (`sim.servo`, a file's path); empty when nothing narrower than
    /// the whole document applies.
    pub key: String,
    /// What is wrong with it.
    pub reason: String,
}

impl ConfigError {
    /// An error of `key`.
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { key: key.into(), reason: reason.into() }
    }

    /// An error of the whole document, no key in particular.
    pub fn document(reason: impl Into<String>) -> Self {
        Self::new("", reason)
    }

    /// The same error seen from the enclosing table: key `dt` of table `sim` is `sim.dt`.
    pub fn within(mut self, table: &str) -> Self {
        self.key = if self.key.is_empty() { table.to_string() } else { format!("{table}.{}", self.key) };
        self
    }

    /// The same error, with where the document came from (a file, a preset) in front of
    /// its reason.
    pub fn from_source(mut self, source: &str) -> Self {
        self.reason = format!("{} (in {source})", self.reason);
        self
    }

    fn describe(&self) -> String {
        if self.key.is_empty() {
            self.reason.clone()
        } else {
            format!("{}: {}", self.key, self.reason)
        }
    }
}

/// A TOML document that does not parse, or does not fit the typed configuration. toml
/// names the offending key in its message.
impl From<toml::de::Error> for ConfigError {
    fn from(e: toml::de::Error) -> Self {
        Self::document(e.to_string().trim_end())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_leads_the_message_and_tables_nest() {
        let e = ConfigError::new("dt", "must be in [0.0001, 0.05] s, got 0").within("sim");
        assert_eq!(e.key, "sim.dt");
        assert_eq!(e.to_string(), "sim.dt: must be in [0.0001, 0.05] s, got 0");
        assert_eq!(ConfigError::document("empty").within("sim").key, "sim");
        assert_eq!(ConfigError::document("no key").to_string(), "no key");
        assert_eq!(ConfigError::new("x", "bad").from_source("run.toml").to_string(), "x: bad (in run.toml)");
    }
}
