//! `gs-avatar`: body models (SMPL / SMPL-H / SMPL-X `.npz`, exactly as `smplx` poses them) and linear blend skinning
//! of Gaussians: `x' = Σ_j w_j (R_j x + t_j)`, covariance `Σ' = A Σ Aᵀ` with `A = Σ_j w_j R_j` (exact for the blended
//! affine map), re-factored into a rotation and scales by a symmetric eigendecomposition (Animatable Gaussians,
//! 3DGS-Avatar, GART all pose means and frames this way; see `shared/reference/avatars_and_navigation.md`).
//!
//! - [`body`]: SMPL-family body models read from their `.npz`, shape blend shapes, forward kinematics and skinning
//!   transforms; [`makehuman`]: the shipped CC0 default body (MakeHuman base mesh in SMPL topology).
//! - [`avatar`]: canonical Gaussians bound to a skeleton (`avatar.bin`), nearest-face / nearest-vertex binding,
//!   the default avatar; [`import`]: Habitat-GS avatars and posed-PLY sequences from other tools.
//! - [`lbs`]: skinning of means and covariances (f64 reference and the parallel driver); [`lbs_lanes`]: the same in
//!   f32 structure-of-arrays lanes (8 Gaussians at a time, compiled for AVX2 + FMA when `gs_core::cpu` allows).
//! - [`pose`]: a motion driving an avatar — joints matched by name ([`pose::JointMap`]) and every frame written as a
//!   Gaussian track ([`pose::pose_motion`]), and fitting the correction from posed frames.
//! - [`parts`]: the contact regions (soles, seat, palms) chosen on the body by rule and lifted to the Gaussians.
//! - [`correction`]: a linear pose-dependent correction (PCA of `vec(R − I)`, ridge regression to canonical offsets).
//! - [`retarget`]: CMU-skeleton BVH motion capture onto the default body (rest-pose correction, leg-length scale,
//!   z-up metres, resampling).

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

pub mod avatar;
pub mod body;
pub mod correction;
pub mod import;
pub mod lbs;
pub mod lbs_lanes;
pub mod makehuman;
pub mod parts;
pub mod pose;
pub mod retarget;

pub use body::{BodyKind, BodyModel, BodyPose, PosedBody, axis_angle_to_matrix};
