//! Typed errors of the library. The binary adds context with `anyhow`.

use thiserror::Error;

/// Everything the library reports as a failure of its input or of a run.
#[derive(Debug, Error)]
pub enum DemError {
    /// A parameter given by the user is outside its valid range. `name` is the option or
    /// field, `expected` says what would be accepted.
    #[error("invalid {name} = {value}: expected {expected}")]
    InvalidParameter {
        name: String,
        value: String,
        expected: String,
    },
    /// The requested packing cannot be made by the chosen protocol.
    #[error("cannot make the packing: {0}")]
    Packing(String),
    /// The generated network is not a rigid solid (mean coordination below about 2D).
    #[error(
        "the bond network is not rigid: mean coordination z = {z:.2} < {threshold:.1} (≈ 2·D for central forces). {hint}"
    )]
    NotRigid {
        z: f64,
        threshold: f64,
        hint: String,
    },
    /// A simulation produced a non-finite value.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// Reading or writing a file failed.
    #[error("{path}: {error}")]
    Io {
        path: String,
        /// The operating system's error (its text is part of the message, not a source).
        error: std::io::Error,
    },
    /// A file could not be parsed.
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    /// A stop was requested (SIGINT or SIGTERM): where the run stopped.
    #[error("interrupted {0}")]
    Interrupted(String),
}

impl DemError {
    /// Shorthand for [`DemError::InvalidParameter`].
    pub fn invalid(
        name: impl Into<String>,
        value: impl std::fmt::Display,
        expected: impl Into<String>,
    ) -> Self {
        DemError::InvalidParameter {
            name: name.into(),
            value: value.to_string(),
            expected: expected.into(),
        }
    }
}

/// Result type of the library.
pub type Result<T> = std::result::Result<T, DemError>;
