//! `splat-render`: cameras, camera paths and a CPU tile rasteriser implementing the standard 3DGS forward pass
//! (Kerbl et al. 2023; gsplat "classic" conventions: EWA projection with the 1.3·tan(fov) clamp, +0.3 low-pass,
//! 16x16 tiles, per-tile depth order, α = min(0.99, o·exp(-½dᵀΣ⁻¹d)), front-to-back compositing), writing PNG, EXR
//! and video.
//!
//! Status: not implemented yet (issue 3). This crate exposes nothing so that no caller can mistake it for a
//! working renderer.
