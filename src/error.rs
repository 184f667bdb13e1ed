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
        // A number of many digits (1e-320, 1e308 in full) in scientific notation.
        let mut value = value.to_string();
        if value.len() > 24
            && let Ok(x) = value.parse::<f64>()
        {
            value = format!("{x:e}");
        }
        DemError::InvalidParameter {
            name: name.into(),
            value,
            expected: expected.into(),
        }
    }
}

/// The form in which an error travels between ranks ([`crate::cluster::map`]): the
/// same variants, with the operating system's error kept as its message.
#[derive(serde::Serialize, serde::Deserialize)]
enum WireError {
    InvalidParameter {
        name: String,
        value: String,
        expected: String,
    },
    Packing(String),
    NotRigid {
        z: f64,
        threshold: f64,
        hint: String,
    },
    Numerical(String),
    Io {
        path: String,
        error: String,
    },
    Parse {
        path: String,
        message: String,
    },
    Interrupted(String),
}

impl serde::Serialize for DemError {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        self.wire().serialize(s)
    }
}

impl<'de> serde::Deserialize<'de> for DemError {
    fn deserialize<De: serde::Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        Ok(match WireError::deserialize(d)? {
            WireError::InvalidParameter {
                name,
                value,
                expected,
            } => DemError::InvalidParameter {
                name,
                value,
                expected,
            },
            WireError::Packing(m) => DemError::Packing(m),
            WireError::NotRigid { z, threshold, hint } => DemError::NotRigid { z, threshold, hint },
            WireError::Numerical(m) => DemError::Numerical(m),
            WireError::Io { path, error } => DemError::Io {
                path,
                error: std::io::Error::other(error),
            },
            WireError::Parse { path, message } => DemError::Parse { path, message },
            WireError::Interrupted(m) => DemError::Interrupted(m),
        })
    }
}

impl DemError {
    /// The wire form.
    fn wire(&self) -> WireError {
        match self {
            DemError::InvalidParameter {
                name,
                value,
                expected,
            } => WireError::InvalidParameter {
                name: name.clone(),
                value: value.clone(),
                expected: expected.clone(),
            },
            DemError::Packing(m) => WireError::Packing(m.clone()),
            DemError::NotRigid { z, threshold, hint } => WireError::NotRigid {
                z: *z,
                threshold: *threshold,
                hint: hint.clone(),
            },
            DemError::Numerical(m) => WireError::Numerical(m.clone()),
            DemError::Io { path, error } => WireError::Io {
                path: path.clone(),
                error: error.to_string(),
            },
            DemError::Parse { path, message } => WireError::Parse {
                path: path.clone(),
                message: message.clone(),
            },
            DemError::Interrupted(m) => WireError::Interrupted(m.clone()),
        }
    }
}

/// Result type of the library.
pub type Result<T> = std::result::Result<T, DemError>;

/// Accepted ranges of the physical inputs, wide enough for any material and sample of
/// this model and narrow enough that no computation overflows or underflows: what
/// every reader and option checks.
pub mod limits {
    /// α, β (Pa).
    pub const STRESS_PA: (f64, f64) = (1.0, 1e15);
    /// Mass density (kg/m³).
    pub const DENSITY_KG_M3: (f64, f64) = (1e-3, 1e6);
    /// Sample and body lengths (m).
    pub const LENGTH_M: (f64, f64) = (1e-9, 1e3);
    /// Packing fraction Θ (overlapping particles: above 1 is usual).
    pub const THETA: (f64, f64) = (0.0, 20.0);

    /// Whether `x` is in `[lo, hi]` (for Θ: in `(0, hi]`).
    pub fn within(x: f64, (lo, hi): (f64, f64)) -> bool {
        x.is_finite() && x > 0.0 && x >= lo && x <= hi
    }
}
