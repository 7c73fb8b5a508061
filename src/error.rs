//! The library's error type. Every error that concerns a file names it.
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused: missing file, permission, disk full.
    /// (The OS error is part of the message, not a `source`, so that chained
    /// reports such as anyhow's `{:#}` do not print it twice.)
    #[error("{}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    /// The file exists but its content is not what we can read.
    #[error("{}: {reason}", path.display())]
    Format { path: PathBuf, reason: String },
    /// Inputs that are individually fine but cannot be used together.
    #[error("{0}")]
    Invalid(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            error: source,
        }
    }

    pub fn format(path: impl AsRef<Path>, reason: impl Into<String>) -> Self {
        Error::Format {
            path: path.as_ref().to_path_buf(),
            reason: reason.into(),
        }
    }
}
