//! `gs-avatar`: body models (SMPL / SMPL-H / SMPL-X `.npz`, exactly as `smplx` poses them) and linear blend skinning
//! of Gaussians: `x' = Σ_j w_j (R_j x + t_j)`, covariance `Σ' = A Σ Aᵀ` with `A = Σ_j w_j R_j` (exact for the blended
//! affine map), re-factored into a rotation and scales by a symmetric eigendecomposition (Animatable Gaussians,
//! 3DGS-Avatar, GART all pose means and frames this way; see `shared/reference/avatars_and_navigation.md`).
//!
//! Also: the shipped CC0 default body ([`makehuman`]: MakeHuman base mesh in SMPL topology), avatars stored as
//! `avatar.bin` with nearest-face / nearest-vertex binding and importers ([`avatar`]), the default avatar, and a
//! linear pose-dependent correction (PCA of `vec(R − I)`, ridge regression to canonical offsets; [`correction`]).

pub mod avatar;
pub mod body;
pub mod correction;
pub mod lbs;
pub mod lbs_lanes;
pub mod makehuman;
pub mod retarget;

pub use body::{BodyKind, BodyModel, BodyPose, PosedBody, axis_angle_to_matrix};
