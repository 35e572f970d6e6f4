//! `motion-latent`: the DART latent motion model (Zhao et al., ICLR 2025): 10-frame motion primitives, a
//! transformer VAE over them, a latent denoiser with a 10-step cosine schedule and classifier-free guidance, and
//! autoregressive rollout with re-canonicalisation.
//!
//! Status: not implemented yet (issues 6 and 7). This crate exposes nothing yet.
