//! Why a refinement could not run. Every error about an input names its file.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    #[error(transparent)]
    Artifact(#[from] gs_core::ArtifactError),
    #[error(transparent)]
    Scene(#[from] gs_core::SceneError),
    #[error(transparent)]
    Navmap(#[from] navmap::NavError),
    #[error(transparent)]
    Motion(#[from] gs_core::motion::MotionError),
    /// The inputs do not belong together (counts, frames, scenes).
    #[error("{}: {why}", path.display())]
    Mismatch { path: PathBuf, why: String },
    /// A parameter out of range, named as on the command line.
    #[error("invalid parameter: {0}")]
    Parameter(String),
    /// Non-finite numbers in an input or during the solve.
    #[error("{0}")]
    NotFinite(String),
    /// An output could not be written; the message names the file.
    #[error("{0}")]
    Write(#[from] std::io::Error),
}
