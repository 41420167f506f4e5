//! The crate's one error type.
//!
//! Every fallible public function returns [`Result<T>`]. Messages name the file,
//! the field or the argument at fault and say what was expected, so an app can
//! show them to a developer unchanged.

use std::path::PathBuf;

/// Errors of the f3loc core.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },

    /// A map description (map_server YAML) is malformed or has a bad field.
    #[error("{path}: field `{field}`: {message}")]
    MapField {
        /// The YAML file.
        path: PathBuf,
        /// The offending field, e.g. `resolution`.
        field: &'static str,
        /// What is wrong and what was expected.
        message: String,
    },

    /// An occupancy image could not be decoded or is unusable.
    #[error("{path}: {message}")]
    MapImage {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// A structure would need more memory than the configured budget allows.
    #[error(
        "{what} would need {needed_mb:.1} MB, more than the memory budget of {budget_mb:.1} MB \
         (raise the budget or lower the resolution)"
    )]
    MemoryBudget {
        /// What was being allocated, e.g. "the floorplan large.png (8100 x 7500 cells)".
        what: String,
        /// The estimate, in megabytes (10^6 bytes).
        needed_mb: f64,
        /// The budget, in megabytes (10^6 bytes).
        budget_mb: f64,
    },

    /// A DESDF cache file is corrupt, truncated, of another version or does not
    /// belong to the floorplan and parameters asked for.
    #[error("DESDF cache {path}: {message}")]
    DesdfCache {
        /// The cache file.
        path: PathBuf,
        /// What did not match.
        message: String,
    },

    /// A recorded session is malformed: the file, the frame (when one is at
    /// fault) and what is wrong.
    #[error("{path}{}: {message}", frame.map(|f| format!(", frame {f}")).unwrap_or_default())]
    Recording {
        /// The file concerned (the session's JSON, the frames list or an image).
        path: PathBuf,
        /// The frame index, when one frame is at fault.
        frame: Option<u64>,
        /// What is wrong.
        message: String,
    },

    /// An observation model could not be loaded or run: a missing or invalid
    /// manifest or ONNX file, inputs or outputs other than the manifest
    /// promises, or no ONNX Runtime library.
    #[error("model {path}: {message}")]
    Model {
        /// The manifest or model file (or the runtime library).
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },

    /// An IMDF archive (or a venue description) is malformed: the file, the
    /// feature (its id) when one is at fault, and what is wrong.
    #[error("{path}{}: {message}", feature.as_ref().map(|f| format!(", feature {f}")).unwrap_or_default())]
    Venue {
        /// The file concerned (a `.geojson` of the archive, `venue.yaml`).
        path: PathBuf,
        /// The feature's id, when one feature is at fault.
        feature: Option<String>,
        /// What is wrong.
        message: String,
    },

    /// An argument is out of its documented range (NaN, negative, wrong size, ...).

    #[error("invalid argument `{name}`: {message}")]
    InvalidArgument {
        /// The parameter's name as documented.
        name: &'static str,
        /// What is wrong and what was expected.
        message: String,
    },
}

impl Error {
    /// The argument an [`Error::InvalidArgument`] names (as documented, e.g.
    /// `"imu_gravity"`), `None` for the other errors: what an app or a test
    /// checks to tell which input was refused.
    pub fn argument(&self) -> Option<&'static str> {
        match self {
            Error::InvalidArgument { name, .. } => Some(name),
            _ => None,
        }
    }

    /// An [`Error::Io`] on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// An [`Error::Model`] on `path` (a manifest, a model file or the runtime library).
    pub fn model(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Model {
            path: path.into(),
            message: message.into(),
        }
    }

    /// An [`Error::InvalidArgument`] naming the argument `name` as documented.
    pub fn invalid(name: &'static str, message: impl Into<String>) -> Self {
        Error::InvalidArgument {
            name,
            message: message.into(),
        }
    }
}

/// `Result` with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
