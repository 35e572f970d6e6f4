use std::fmt;
use std::path::{Path, PathBuf};

/// What is wrong with a scene file. Always reported together with the file's path ([`SceneError`]).
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("the file is empty")]
    Empty,
    #[error("unrecognised format: {0}")]
    Unrecognised(String),
    #[error("truncated: {what} needs {needed} bytes but only {available} remain")]
    Truncated { what: String, needed: u64, available: u64 },
    #[error("bad header: {0}")]
    Header(String),
    #[error("header claims {claimed} {what}, more than the file can hold ({limit} at most)")]
    CountTooLarge { what: String, claimed: u64, limit: u64 },
    #[error("{count} Gaussians have non-finite or degenerate values (first: {first}); ask to drop them to load the rest")]
    NonFinite { count: usize, first: String },
    #[error("unsupported: {0}")]
    Unsupported(String),
    #[error("cannot decompress: {0}")]
    Decompress(String),
    #[error("{0}")]
    Invalid(String),
}

/// A scene file could not be read or written. The message names the file and the problem.
#[derive(Debug)]
pub struct SceneError {
    pub path: PathBuf,
    pub problem: FormatError,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.problem)
    }
}

// The message already includes the problem, so no `source` is given (error-chain printers would repeat it).
impl std::error::Error for SceneError {}

impl SceneError {
    pub fn new(path: &Path, problem: FormatError) -> Self {
        Self { path: path.to_path_buf(), problem }
    }
}

/// Shorthand for the format-level result used inside the readers.
pub type FResult<T> = Result<T, FormatError>;

pub(crate) fn truncated(what: impl Into<String>, needed: u64, available: u64) -> FormatError {
    FormatError::Truncated { what: what.into(), needed, available }
}
