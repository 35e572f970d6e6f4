//! `splat-render`: cameras, camera paths and a CPU tile rasteriser implementing the standard 3DGS forward pass
//! (Kerbl et al. 2023) exactly as gsplat's "classic" mode does it (EWA projection with the 1.3·tan(fov) clamp, +0.3
//! low-pass, opacity-aware 3.33σ extent, 16x16 tiles, per-tile depth order, `α = min(0.99, o·exp(-½dᵀΣ⁻¹d))`,
//! skip `α < 1/255`, stop at `T ≤ 1e-4`, pixel centres at +0.5, SH colour +0.5 clamped at 0), plus image, EXR and
//! video output. Any number of Gaussian sets (a scene and track frames) are sorted and blended together.

pub mod camera;
pub mod output;
pub mod paths;
pub mod raster;

pub use camera::{Camera, Intrinsics};
pub use raster::{Frame, GaussianView, RenderOptions, RenderStats, Renderer, render_cloud};

use std::path::PathBuf;

/// Why a render could not be done.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
    #[error("image size {width}x{height} is not allowed (each side must be 1..={})", camera::MAX_SIDE)]
    ImageSize { width: u64, height: u64 },
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    #[error("{}: {why}", path.display())]
    CameraFile { path: PathBuf, why: String },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {why}", path.display())]
    Image { path: PathBuf, why: String },
    #[error("video: {0}")]
    Video(String),
}
