//! Library error types.

use std::path::PathBuf;

/// Errors of the trainer library.
#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    /// The dataset file is malformed; names the field, what was expected and what was found.
    #[error("dataset {path}: field `{field}`: expected {expected}, found {found}")]
    Dataset {
        /// The file.
        path: PathBuf,
        /// The array (or property) that is wrong.
        field: String,
        /// What was expected.
        expected: String,
        /// What was found.
        found: String,
    },
    /// An input file other than a dataset (e.g. the states file of `lavl-train value`) is
    /// malformed; names the array, what was expected and what was found.
    #[error("{path}: array `{field}`: expected {expected}, found {found}")]
    Input {
        /// The file.
        path: PathBuf,
        /// The array that is wrong.
        field: String,
        /// What was expected.
        expected: String,
        /// What was found.
        found: String,
    },
    /// A checkpoint is malformed or inconsistent with the config.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A config value is invalid.
    #[error(transparent)]
    Config(#[from] lavl_train_config::ConfigError),
    /// Input of the wrong size to a library call.
    #[error("{what}: expected {expected} values, found {found}")]
    Shape {
        /// What input.
        what: String,
        /// Expected length.
        expected: usize,
        /// Actual length.
        found: usize,
    },
    /// I/O failure on a path.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Result alias of the library.
pub type Result<T> = std::result::Result<T, TrainerError>;

impl TrainerError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        TrainerError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn config(
        field: impl Into<String>,
        expected: impl Into<String>,
        found: impl std::fmt::Display,
    ) -> Self {
        TrainerError::Config(lavl_train_config::ConfigError::field(
            field, expected, found,
        ))
    }
}
