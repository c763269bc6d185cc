//! The library's error type: every failure names the file, key, viewpoint or step it concerns.

use std::path::{Path, PathBuf};

/// Everything that can go wrong in wayfinder's library code.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file or folder could not be read or written.
    #[error("{}: {err}", path.display())]
    Io { path: PathBuf, err: std::io::Error },
    /// A JSON file did not parse, or did not have the expected shape.
    #[error("{}: invalid JSON: {err}", path.display())]
    Json {
        path: PathBuf,
        err: serde_json::Error,
    },
    /// A file parsed but its content breaks the format (a pose of the wrong length, ...).
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    /// An image could not be decoded or encoded.
    #[error("{}: cannot decode or encode image: {err}", path.display())]
    Image {
        path: PathBuf,
        err: image::ImageError,
    },
    /// A file that the layout requires is not there.
    #[error("{}: missing {what}", path.display())]
    Missing { path: PathBuf, what: String },
    /// A scan id that the scans folder does not hold.
    #[error("unknown scan `{scan}` in {} (known: {known})", dir.display())]
    UnknownScan {
        scan: String,
        dir: PathBuf,
        known: String,
    },
    /// A viewpoint id that the scan does not hold.
    #[error("unknown viewpoint `{viewpoint}` in scan `{scan}`")]
    UnknownViewpoint { scan: String, viewpoint: String },
    /// A setting or argument out of its range.
    #[error("invalid setting: {0}")]
    Invalid(String),
    /// A compute device that cannot be used.
    #[error("device `{device}`: {message}")]
    Device { device: String, message: String },
}

/// The library's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An I/O error about `path`.
    pub fn io(path: impl AsRef<Path>, err: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            err,
        }
    }

    /// A format error about `path`.
    pub fn format(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }
}

/// Adds the path to an `std::io::Result`.
pub trait IoContext<T> {
    /// Maps the I/O error into [`Error::Io`] naming `path`.
    fn at(self, path: impl AsRef<Path>) -> Result<T>;
}

impl<T> IoContext<T> for std::io::Result<T> {
    fn at(self, path: impl AsRef<Path>) -> Result<T> {
        self.map_err(|err| Error::io(path, err))
    }
}
