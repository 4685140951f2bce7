//! One error type for the whole core, grouped by kind. The binding layer maps each
//! kind to one Python exception type (see `bindings/mod.rs`).

use std::path::PathBuf;

/// Everything the core can refuse or fail at.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An argument is out of its domain (a wrong shape, a non-finite value, a zero vector).
    #[error("{0}")]
    Invalid(String),
    /// A file that does not exist.
    #[error("file not found: {}", .0.display())]
    NotFound(PathBuf),
    /// A file exists but its content is unusable (truncated, corrupt, missing channels).
    #[error("{}: {msg}", path.display())]
    BadFile { path: PathBuf, msg: String },
    /// A valid file or request that this core does not support (e.g. DWAB-compressed EXR).
    #[error("{}: {msg}", path.display())]
    Unsupported { path: PathBuf, msg: String },
    /// A request that would allocate more than the memory guard allows.
    #[error("{0}")]
    TooLarge(String),
    /// Any other I/O failure.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// The core's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for [`Error::Invalid`] built from a format string.
macro_rules! invalid {
    ($($arg:tt)*) => { $crate::error::Error::Invalid(format!($($arg)*)) };
}
pub(crate) use invalid;
