//! The crate's error type.

use std::path::PathBuf;

/// A config that cannot be used: names the field (or the file), what was expected and what was
/// found.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A field's value is invalid.
    #[error("config field `{field}`: expected {expected}, found {found}")]
    Field {
        /// The field (dotted for nested fields, e.g. `value_goals.p_cur`).
        field: String,
        /// What was expected.
        expected: String,
        /// What was found.
        found: String,
    },
    /// A field the config does not have.
    #[error("config field `{field}`: unknown (expected one of {known})")]
    Unknown {
        /// The field as written.
        field: String,
        /// Every field the config has, comma-separated.
        known: String,
    },
    /// The file is not TOML or JSON of an object.
    #[error("config file {path}: {message}")]
    Syntax {
        /// The file (`(text)` for text given directly).
        path: PathBuf,
        /// The parser's message, or what the top level was.
        message: String,
    },
    /// The file cannot be read.
    #[error("config file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, ConfigError>;

impl ConfigError {
    /// A [`ConfigError::Field`].
    pub fn field(
        field: impl Into<String>,
        expected: impl Into<String>,
        found: impl std::fmt::Display,
    ) -> Self {
        ConfigError::Field {
            field: field.into(),
            expected: expected.into(),
            found: found.to_string(),
        }
    }
}
