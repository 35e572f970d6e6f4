//! The one error type of `motion-latent`: every public function that can fail returns [`MotionError`]. Errors about
//! a file name it (checkpoints through [`PtError`], artifacts through [`ArtifactError`], the rest as
//! [`MotionError::File`]).

use std::path::{Path, PathBuf};

use gs_core::ArtifactError;

pub use crate::pt::PtError;

/// Why a motion-model operation failed.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    /// A PyTorch checkpoint or pickle could not be read.
    #[error(transparent)]
    Pt(#[from] PtError),
    /// An artifact (model, checkpoint) could not be read or written.
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
    /// A `motion.npz` could not be read.
    #[error(transparent)]
    Motion(#[from] gs_core::motion::MotionError),
    /// A file is missing, unreadable or malformed; `why` says what is wrong with it.
    #[error("{}: {why}", path.display())]
    File { path: PathBuf, why: String },
    /// An output could not be written (the message names the file, as [`gs_core::write_atomically`]'s do).
    #[error("{0}")]
    Write(#[from] std::io::Error),
    /// Weights are missing or have the wrong shape for the architecture.
    #[error("{0}")]
    Weights(String),
    /// Inputs that do not fit the model: lengths, joint counts, frame counts.
    #[error("{0}")]
    Shape(String),
    /// A parameter or request that is not valid (a prompt the table lacks, a script that does not parse).
    #[error("{0}")]
    Invalid(String),
    /// A computation produced non-finite numbers (a diverging loss, an exploding rollout).
    #[error("{0}")]
    NotFinite(String),
    /// Training data that cannot train (too few primitives, labels that do not match).
    #[error("{0}")]
    Data(String),
}

/// Results of this crate.
pub type Result<T, E = MotionError> = std::result::Result<T, E>;

impl MotionError {
    /// A problem with the file at `path`.
    pub fn file(path: &Path, why: impl std::fmt::Display) -> MotionError {
        MotionError::File { path: path.to_path_buf(), why: why.to_string() }
    }

    /// This error, reported as a problem of the file at `path` (errors that already name a file are kept).
    pub fn in_file(self, path: &Path) -> MotionError {
        match self {
            e @ (MotionError::Pt(_) | MotionError::Artifact(_) | MotionError::Motion(_) | MotionError::File { .. }) => e,
            other => MotionError::file(path, other),
        }
    }
}
