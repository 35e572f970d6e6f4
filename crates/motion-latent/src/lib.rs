//! `motion-latent`: the DART latent motion model (Zhao et al., "DartControl", ICLR 2025): 10-frame motion
//! primitives (2 history + 8 future frames of 12 + 12J features), a transformer VAE over them, a latent denoiser with
//! a 10-step cosine schedule and classifier-free guidance, and autoregressive rollout with re-canonicalisation.
//! Layouts and maths follow `shared/reference/dart_motion.md`, which cites DART's files line by line.
//!
//! Implemented so far: [`pt`], a reader for PyTorch checkpoints (zip `torch.save` archives and the legacy stream
//! format) that only builds tensors and dicts; [`nn`] and [`model`], the VAE decoder and the denoiser in f32 with
//! PyTorch's exact layer semantics; [`diffusion`], the cosine schedule, DDIM/DDPM samplers and guidance.

pub mod config;
pub mod diff;
pub mod diffusion;
pub mod geometry;
pub mod model;
pub mod nn;
pub mod prompts;
pub mod pt;
pub mod rollout;
pub mod store;
