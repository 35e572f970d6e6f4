//! `splat-render`: cameras, camera paths and a CPU tile rasteriser implementing the standard 3DGS forward pass
//! (Kerbl et al. 2023) exactly as gsplat's "classic" mode does it (EWA projection with the 1.3·tan(fov) clamp, +0.3
//! low-pass, opacity-aware 3.33σ extent, 16x16 tiles, per-tile depth order, `α = min(0.99, o·exp(-½dᵀΣ⁻¹d))`,
//! skip `α < 1/255`, stop at `T ≤ 1e-4`, pixel centres at +0.5, SH colour +0.5 clamped at 0), plus image, EXR and
//! video output. Any number of Gaussian sets (a scene and track frames) are sorted and blended together.
//!
//! - [`camera`]: pinhole cameras (OpenCV convention, world-to-camera), intrinsics from a field of view;
//!   [`paths`]: orbit and follow paths and camera files (aha JSON, nerfstudio `transforms.json`, COLMAP models).
//! - [`raster`]: the rasteriser's constants (gsplat's, each named), public types and the [`Renderer`], which runs
//!   [`project`] (EWA projection, SH colour; a static scene's camera-independent part, [`Prepared`], once per
//!   path), [`binning`] (depth sort, per-tile lists) and [`blend`] (front-to-back
//!   blending in SIMD pixel groups; AVX-512 / AVX2 / portable kernels chosen by `gs_core::cpu`).
//! - [`output`]: PNG, EXR (RGBA + depth) and video (ffmpeg) output; [`sequence`]: camera paths from a description
//!   and a whole rendered sequence of a scene with tracks (what `aha render` runs); [`compare`]: one frame of two
//!   tracks side by side from a close-up camera (the demo's refinement off | on still).

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

pub mod binning;
pub mod blend;
pub mod camera;
pub mod compare;
pub mod output;
pub mod paths;
pub mod project;
pub mod raster;
pub mod sequence;

pub use camera::{Camera, Intrinsics};
pub use raster::{Frame, GaussianView, Prepared, RenderOptions, RenderStats, Renderer, render_cloud};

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
    /// An output could not be written; the message names the file.
    #[error("{0}")]
    Write(std::io::Error),
    /// A Gaussian track could not be read.
    #[error(transparent)]
    Track(#[from] gs_core::ArtifactError),
    #[error("video: {0}")]
    Video(String),
}
