//! `gs-core`: the data every `aha` stage shares.
//!
//! - [`cloud`] ([`GaussianCloud`]): 3D Gaussians as structure of arrays, in the parametrisation 3DGS optimises (log-scales,
//!   logit opacities, unit w,x,y,z quaternions, SH coefficients `[N, K, 3]`), so files convert losslessly.
//! - [`sh`]: the real spherical-harmonic basis of 3DGS (Kerbl et al. 2023, graphdeco-inria `sh_utils.py`) up to
//!   degree 3 and exact per-band rotation of SH coefficients.
//! - [`transform`] ([`Similarity`]): `p' = sRp + t` applied to clouds (covariance `Σ' = s²RΣRᵀ`, SH rotated with `R`).
//! - [`io`]: readers for INRIA PLY (binary/ASCII), SuperSplat compressed PLY, antimatter15 `.splat` and Niantic
//!   SPZ v2-v4, detected from content; writers for INRIA PLY and `.splat`. Layouts follow
//!   `shared/reference/formats_and_rasterizer.md`.
//! - [`artifact`]: the safetensors-based container for every `.bin` artifact (versioned, hashed inputs, atomic
//!   writes) and [`track`], the per-frame Gaussian track format.
//! - [`motion`]: `motion.npz` (AMASS-style skeletal motion); [`bvh`]: BVH motion-capture files and their forward
//!   kinematics; [`npz`]: numpy `.npz` reading and writing.
//! - [`stage`]: stage records (parameters and SHA-256-stamped input and output files) that let `aha run` skip a
//!   stage whose inputs and parameters are unchanged; [`pipeline`]: a pipeline file's per-stage tables turned into
//!   stage command lines, and the runner that runs stages in order, each skipped while its record is current.
//! - [`compose`]: captured objects stood upright, levelled, cleaned of floaters and of the ground they were
//!   captured on, scaled and placed into another scene (`aha scene --place FILE@X,Y,Z`).
//! - [`procedural`]: the home of procedural scenes (rooms, benchmark fields, the demo floor) with their ground truth.
//! - [`cpu`]: the one CPU-feature dispatch (portable / AVX2 / AVX-512) the hand-vectorised kernels of every crate
//!   share, with its `AHA_KERNEL` override.
//! - [`linalg`]: small dense linear algebra and the seeded `SplitMix64` generator; [`stats`]: scene summaries;
//!   `fsutil` ([`write_atomically`]): the temporary-file-and-rename write every output goes through; its errors
//!   name the file.

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

pub mod artifact;
pub mod bvh;
pub mod cloud;
pub mod compose;
pub mod cpu;
mod fsutil;
pub mod io;
pub mod linalg;
pub mod motion;
pub mod npz;
pub mod pipeline;
pub mod procedural;
pub mod sh;
pub mod stage;
pub mod stats;
pub mod track;
pub mod transform;

pub use artifact::{Artifact, ArtifactError, ArtifactMeta, ArtifactWriter};
pub use cloud::GaussianCloud;
pub use fsutil::{link_or_copy_atomically, write_atomically, write_text_atomically, write_text_if_changed};
pub use io::{LoadedScene, ReadOptions, SceneError, SceneFormat, WriteFormat, read_scene, write_scene};
pub use track::{Track, TrackFrame, TrackWriter};
pub use transform::Similarity;
