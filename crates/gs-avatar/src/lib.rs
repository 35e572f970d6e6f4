//! `gs-avatar`: body models (SMPL / SMPL-H / SMPL-X `.npz` and the shipped CC0 MakeHuman body), Gaussian avatars
//! bound to a skeleton, and linear blend skinning of means and covariances (Σ' = AΣAᵀ with A = Σ w_j R_j), with
//! an optional linear pose-dependent correction.
//!
//! Status: not implemented yet (issue 4). This crate exposes nothing yet.
