//! The runtime's error type: every variant names the file, JSON path or kernel at fault.

use std::fmt;
use std::path::{Path, PathBuf};

/// Result with the runtime's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// What went wrong, and where.
#[derive(Debug)]
pub enum Error {
    /// A file could not be read or written.
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The pipeline JSON is malformed or inconsistent.
    Pipeline {
        /// The pipeline file.
        file: PathBuf,
        /// JSON path of the offending value (empty for the whole document).
        at: String,
        /// The problem.
        message: String,
    },
    /// A plugin library could not be loaded or was refused.
    Plugin {
        /// The library (or the name searched for).
        file: PathBuf,
        /// The problem.
        message: String,
    },
    /// A kernel failed in one of its entry points.
    Kernel {
        /// The kernel's name in the pipeline.
        kernel: String,
        /// The entry point and task, e.g. "execute of task 12".
        during: String,
        /// The kernel's message.
        message: String,
    },
    /// The static data (manifest or a chunk) is missing, corrupt or inconsistent.
    StaticData {
        /// The manifest or chunk file.
        file: PathBuf,
        /// The problem.
        message: String,
    },
}

impl Error {
    pub(crate) fn io(path: &Path, message: impl Into<String>) -> Self {
        Error::Io {
            path: path.to_owned(),
            message: message.into(),
        }
    }
    pub(crate) fn pipeline(file: &Path, at: &str, message: impl Into<String>) -> Self {
        Error::Pipeline {
            file: file.to_owned(),
            at: at.to_owned(),
            message: message.into(),
        }
    }
    pub(crate) fn plugin(file: &Path, message: impl Into<String>) -> Self {
        Error::Plugin {
            file: file.to_owned(),
            message: message.into(),
        }
    }
    pub(crate) fn static_data(file: &Path, message: impl Into<String>) -> Self {
        Error::StaticData {
            file: file.to_owned(),
            message: message.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Io { path, message } => write!(f, "{}: {message}", path.display()),
            Error::Pipeline { file, at, message } if at.is_empty() => {
                write!(f, "{}: {message}", file.display())
            }
            Error::Pipeline { file, at, message } => {
                write!(f, "{}: {at}: {message}", file.display())
            }
            Error::Plugin { file, message } => write!(f, "plugin {}: {message}", file.display()),
            Error::Kernel {
                kernel,
                during,
                message,
            } => {
                write!(f, "kernel {kernel:?} failed in {during}: {message}")
            }
            Error::StaticData { file, message } => write!(f, "{}: {message}", file.display()),
        }
    }
}

impl std::error::Error for Error {}
